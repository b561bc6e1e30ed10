"""SumoTravel against real SUMO (libsumo) on netgenerate grids, driven by a small SimPy harness
(``GridRun``)."""

from __future__ import annotations

import gzip
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import simpy
from sumo_grid import METERS_PER_MILE, GridRun

import evsumo
from evsumo.errors import EvsumoError
from evsumo.geo import uniform_on_sphere
from evsumo.travel.sumo import SumoTravel
from evsumo.travel.sumo_arrivals import LOOK_EVERY_S
from evsumo.travel.sumo_background import BackgroundTraffic
from evsumo.travel.teleport import TeleportTravel

pytestmark = pytest.mark.sumo


def _fleet_run(h: GridRun, cars: int = 15, legs: int = 3, seed: int = 0) -> list[tuple]:
    """Cars doing random legs one after another; returns (car, end, miles, seconds, failed)."""
    points = h.random_points(30, seed)
    rng = np.random.default_rng(seed)
    out = []

    def car(c):
        here = points[c]
        h.travel.place(c, *here)
        for _ in range(legs):
            yield h.env.timeout(float(rng.uniform(0, 60)))
            dest = points[int(rng.integers(0, len(points)))]
            r = yield h.travel.drive(c, "trip", here, dest).done
            out.append((c, h.env.now, round(r.distance_mi, 6), r.duration_s, r.failed))
            here = (r.lat, r.lon)

    for c in range(cars):
        h.env.process(car(c))
    h.env.run(until=3600)
    return out


def test_drives_arrive_with_sane_distance_and_time(grid, grid_run):
    h = grid_run(grid, seed=3)
    a, b = h.point("A0A1", 20.0), h.point("A4A5", 150.0)  # straight north on column A
    h.travel.place(0, *a)
    leg = h.travel.drive(0, "pickup", a, b)
    h.env.run(until=leg.done)
    r = leg.done.value
    assert r.failed is None and (r.lat, r.lon) == b
    roads = h.travel.roads
    lengths = [roads.edge_length[roads.edge_index(f"A{i}A{i + 1}")] for i in range(5)]
    route_m = sum(lengths[:4]) - 20.0 + 150.0  # A0A1 from 20 m, A1..A4, A4A5 up to 150 m
    assert r.distance_mi * 1609.344 == pytest.approx(route_m, abs=0.5)
    speed_limit = 13.89  # netgenerate's default speed
    assert route_m / speed_limit <= r.duration_s <= route_m / speed_limit * 3
    assert r.duration_s % 5.0 == pytest.approx(0.0)  # arrivals on the 5 s meso step grid
    assert h.travel.road_position(0) == ("A4A5", pytest.approx(150.0, abs=0.5))
    assert h.travel.stats()["sumo_legs"] == 1


def test_many_cars_meso_and_leg_table(grid, grid_run, tmp_path):
    h = grid_run(grid, seed=1)
    out = _fleet_run(h)
    assert len(out) == 45 and all(f is None for *_, f in out)
    assert all(d >= 0 and t >= 0 for _, _, d, t, _ in out)
    h.travel.close()
    csv = (tmp_path / "run0" / "sumo_speed_by_hour.csv").read_text().splitlines()
    assert csv[0].startswith("hour,local_hour,network_mean_speed_mph") and len(csv) >= 2


def test_micro_mode(grid, grid_run):
    h = grid_run(grid, mode="micro", step_s=1.0, seed=1)
    out = _fleet_run(h, cars=5, legs=2)
    assert len(out) == 10 and all(f is None for *_, f in out)


def test_interrupted_leg_reroutes_from_its_actual_edge(grid, grid_run):
    h = grid_run(grid, seed=2)
    a, charger, pickup = h.point("A0A1", 10.0), h.point("F4F5", 100.0), h.point("C2D2", 50.0)
    h.travel.place(7, *a)
    leg = h.travel.drive(7, "to_charger", a, charger)
    h.env.run(until=60)
    assert not leg.done.triggered
    r = h.travel.interrupt(leg)
    edge, pos = h.travel.road_position(7)
    assert not hasattr(leg, "__dict__")  # SUMO's leg state is slotted fields, no free dict
    assert edge in leg.edges and edge != "A0A1"
    assert 0.1 < r.distance_mi * 1609.344 < 60 * 14  # drove, but not faster than the limit
    assert r.duration_s == 60.0
    nxt = h.travel.drive(7, "pickup", (r.lat, r.lon), pickup)
    assert nxt.edges[0] == edge and nxt.origin_road == (edge, pos)
    h.env.run(until=600)
    assert not leg.done.triggered  # the interrupted leg never fires
    assert nxt.done.triggered and nxt.done.value.failed is None


def test_unroutable_target_fails_the_leg_cleanly(stub_grid, grid_run):
    h = grid_run(stub_grid, seed=1)
    start = h.point("A1B1", 50.0)
    unreachable = next(e for e in h.travel.roads.edge_ids if e.startswith("left"))
    target = h.point(unreachable, 50.0)
    h.travel.place(0, *start)
    leg = h.travel.drive(0, "pickup", start, target)
    h.env.run(until=10)
    assert leg.done.value.failed == "unroutable"
    assert (leg.done.value.lat, leg.done.value.lon) == start
    assert h.travel.stats()["unroutable_legs"] == 1
    ok = h.travel.drive(0, "pickup", start, h.point("B2C2", 20.0))  # the car still works
    h.env.run(until=600)
    assert ok.done.value.failed is None


def test_vanished_vehicle_is_detected(grid, grid_run):
    h = grid_run(grid, seed=1)
    a, b = h.point("A0A1", 10.0), h.point("E4E5", 10.0)
    h.travel.place(0, *a)
    leg = h.travel.drive(0, "trip", a, b)
    h.env.run(until=30)
    import libsumo

    libsumo.vehicle.remove(leg.vid)  # SUMO drops the car behind our back
    h.env.run(until=30 + LOOK_EVERY_S + 5)
    r = leg.done.value
    assert r.failed == "vanished" and 30 < r.duration_s <= 30 + LOOK_EVERY_S  # at its next look
    assert h.travel.stats()["vanished_vehicles"] == 1


def test_same_seed_same_results(grid, grid_run):
    first = _fleet_run(grid_run(grid, seed=5), seed=4)
    second = _fleet_run(grid_run(grid, seed=5), seed=4)
    assert first == second


def test_off_network_point_is_counted(grid, grid_run):
    h = grid_run(grid)
    lat, lon = h.travel.roads.latlon_at("A0A1", 10.0)
    s = h.travel.snap([lat, lat + 0.1], [lon, lon])
    assert s.ok.tolist() == [True, False]
    assert h.travel.stats()["snap_dropped"] == 1 and h.travel.stats()["snap_points"] == 2


def test_background_traffic_runs_beside_the_fleet(grid, grid_run):
    h = grid_run(grid, seed=1, background=BackgroundTraffic(rate_per_h=3600.0, seed=1))
    out = _fleet_run(h, cars=5, legs=2)
    assert len(out) == 10 and all(f is None for *_, f in out)
    assert h.travel.stats()["background_inserted"] > 500


def test_gui_without_display_is_a_clear_error(grid, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(EvsumoError, match="display"):
        SumoTravel(grid, TeleportTravel(), gui=True)


def test_bad_settings_are_errors(grid, tmp_path):
    with pytest.raises(EvsumoError, match="mode"):
        SumoTravel(grid, TeleportTravel(), mode="nano")
    with pytest.raises(EvsumoError, match="unknown SUMO output"):
        SumoTravel(grid, TeleportTravel(), outputs=("nope",))
    with pytest.raises(EvsumoError, match="background traffic file"):
        BackgroundTraffic(tmp_path / "missing.rou.xml")


def test_outputs_pass_through(grid, grid_run, tmp_path):
    h = grid_run(grid, seed=1, outputs=("tripinfo",))
    _fleet_run(h, cars=3, legs=1)
    h.travel.close()
    written = tmp_path / "run0" / "sumo_tripinfo.xml.gz"
    assert "<tripinfo " in gzip.decompress(written.read_bytes()).decode()  # SUMO gzips .gz


def _block(edge: str, pos: float) -> None:
    """A non-fleet car stopped for good at ``pos`` on ``edge`` (one lane: nothing passes)."""
    import libsumo

    libsumo.route.add("blocker", [edge])
    libsumo.vehicle.add("blocker", "blocker", depart="now", departPos=str(pos - 5.0))
    libsumo.vehicle.setStop("blocker", edge, pos=pos, duration=1e6)


def test_car_removed_by_sumo_inside_a_step_is_a_failed_leg(grid, grid_run):
    # micro, a jam SUMO clears by removing the waiting car inside simulationStep: SUMO lists
    # it among the arrived vehicles, and it must not be logged as an arrival
    h = grid_run(grid, mode="micro", step_s=1.0, seed=1,
                extra_args=("--time-to-teleport", "2", "--time-to-teleport.remove", "true"))
    a, b = h.point("A0A1", 10.0), h.point("A4A5", 150.0)
    _block("A2A3", 100.0)
    h.travel.place(0, *a)
    leg = h.travel.drive(0, "trip", a, b)
    h.env.run(until=600)
    r = leg.done.value
    assert r.failed == "removed"
    edge, pos = h.travel.road_position(0)
    assert edge in ("A1A2", "A2A3") and (r.lat, r.lon) != b  # where it waited, not the target
    roads = h.travel.roads
    behind_blocker = sum(roads.edge_length[roads.edge_index(e)] for e in ("A0A1", "A1A2")) + 100
    assert 100.0 < r.distance_mi * 1609.344 < behind_blocker
    stats = h.travel.stats()
    assert stats["removed_vehicles"] == 1 and stats["sumo_legs"] == 1
    import libsumo

    libsumo.vehicle.remove("blocker")
    again = h.travel.drive(0, "trip", (r.lat, r.lon), h.point("B2C2", 20.0))  # still usable
    h.env.run(until=1200)
    assert again.done.value.failed is None


def test_car_removed_by_a_step_listener_is_a_failed_leg(grid, grid_run):
    import libsumo

    class RemoveAt(libsumo.StepListener):
        def __init__(self, vid: str, t: float):
            super().__init__()
            self.vid, self.t = vid, t

        def step(self, t=0):
            if libsumo.simulation.getTime() == self.t:
                libsumo.vehicle.remove(self.vid)  # inside simulationStep, after SUMO's step
            return True

    h = grid_run(grid, seed=1)  # meso, 5 s steps
    a, b = h.point("A0A1", 10.0), h.point("E4E5", 150.0)
    h.travel.place(0, *a)
    leg = h.travel.drive(0, "pickup", a, b)
    listener = libsumo.addStepListener(RemoveAt(leg.vid, 40.0))
    try:
        h.env.run(until=600)
    finally:
        libsumo.removeStepListener(listener)
    r = leg.done.value
    assert r.failed == "removed" and r.duration_s == 40.0
    assert h.travel.stats()["removed_vehicles"] == 1
    assert 0 < r.distance_mi * 1609.344 < 40 * 14


def test_arrivals_are_not_taken_for_removals(grid, grid_run):
    for mode, step in (("micro", 1.0), ("meso", 5.0)):
        h = grid_run(grid, mode=mode, step_s=step, seed=2)
        out = _fleet_run(h, cars=10, legs=3, seed=2)
        assert len(out) == 30 and all(f is None for *_, f in out)
        assert h.travel.stats()["removed_vehicles"] == 0
        h.travel.close()


@pytest.mark.parametrize("args, option", [
    (("--tripinfo-output", "/tmp/evsumo-elsewhere.xml"), "--tripinfo-output"),
    (("--fcd-output=../fcd.xml",), "--fcd-output"),
    (("--log", "/tmp/evsumo-log.txt"), "--log"),
    (("-l", "../log.txt"), "-l"),
    (("--error-log", "~/errors.txt"), "--error-log"),
    (("--message-log", "/var/tmp/m.txt"), "--message-log"),
    (("--save-state.files", "ok.xml,/tmp/state.xml"), "--save-state.files"),
    (("--device.rerouting.output", "/tmp/w.xml"), "--device.rerouting.output"),
    (("--save-configuration", "/tmp/c.sumocfg"), "--save-configuration"),
    (("--output-prefix", "../"), "--output-prefix"),
    (("--summary-output",), "--summary-output"),
])
def test_extra_args_may_not_write_outside_the_run_folder(grid, args, option):
    with pytest.raises(EvsumoError, match=f"sumo.extra_args: {option} .*outside|{option} .*out "):
        SumoTravel(grid, TeleportTravel(), extra_args=args)


def test_extra_args_outputs_land_in_the_run_folder(grid, grid_run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # SUMO would write a relative path here, beside the run
    h = grid_run(grid, seed=1, extra_args=("--tripinfo-output", "my_trips.xml",
                                          "--statistic-output=s.xml",
                                          "--time-to-teleport", "300", "--fcd-output.geo", "true"))
    _fleet_run(h, cars=2, legs=1)
    h.travel.close()
    assert "<tripinfo " in (tmp_path / "run0" / "my_trips.xml").read_text()
    assert (tmp_path / "run0" / "s.xml").is_file()
    assert not (tmp_path / "my_trips.xml").exists()


def test_temporary_folder_is_removed_when_sumo_fails_to_start(grid, tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    travel = SumoTravel(grid, TeleportTravel(), extra_args=("--no-such-option", "1"))
    with pytest.raises(EvsumoError, match="SUMO did not start"):
        travel.start(simpy.Environment(), tmp_path / "run")
    assert list(tmp_path.glob("evsumo-sumo-*")) == []


def _default_sigint() -> None:
    # pytest started as `pytest &` from a non-interactive shell has SIGINT ignored, and a child
    # inherits that: it would ignore the SIGINT below and finish its run with exit 0.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_temporary_folder_is_removed_after_ctrl_c(grid, tmp_path):
    """SIGINT to `evsumo run` in SUMO mode, while it runs: no evsumo-sumo-* folder is left."""
    from evsumo.scenario import scenario_from_dict
    from evsumo.scenario.load import write_scenario

    scn = scenario_from_dict({
        "name": "ctrl_c", "duration_h": 24.0, "fleet": {"size": 20},
        "chargers": {"count": 2, "posts": 2}, "travel": {"model": "sumo"},
        "sumo": {"net": str(grid), "mode": "micro", "step_s": 1.0},
        "demand": {"source": "synthetic", "rate_per_min": 2.0,
                   "bounds": [40.7505, 40.7540, -73.9885, -73.9800]},
        "output": {"plots": False, "progress": True}})
    write_scenario(scn, tmp_path / "ctrl_c.toml")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONPATH": str(Path(evsumo.__file__).parents[1])}
    proc = subprocess.Popen([sys.executable, "-m", "evsumo", "run", str(tmp_path / "ctrl_c.toml"),
                             "--out", str(tmp_path / "run")], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    try:
        deadline = time.monotonic() + 60
        # the run is staged in a hidden folder beside --out until it ends
        while not list(tmp_path.glob(".run.evsumo-tmp-*/sumo_log.txt")) and proc.poll() is None:
            assert time.monotonic() < deadline, "SUMO did not start within 60 s"
            time.sleep(0.2)
        time.sleep(2.0)  # well into the run
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode != 0
    assert list(tmp.glob("evsumo-sumo-*")) == []


def test_car_removed_after_a_collision_fails_with_collision(grid, grid_run):
    import libsumo

    h = grid_run(grid, mode="micro", step_s=1.0, seed=1,
                extra_args=("--collision.action", "remove", "--collision.check-junctions", "true"))
    a, b = h.point("A0A1", 10.0), h.point("A4A5", 150.0)
    _block("A1A2", 100.0)
    h.travel.place(0, *a)
    leg = h.travel.drive(0, "trip", a, b)
    h.env.run(until=3)
    vid = leg.vid
    libsumo.vehicle.setSpeedMode(vid, 0)  # ignore safe gaps: drive into the stopped car
    libsumo.vehicle.setSpeed(vid, 13.0)
    h.env.run(until=600)
    assert leg.done.value.failed == "collision"
    stats = h.travel.stats()
    assert stats["removed_vehicles"] == 1 and stats["sumo_fleet_collisions"] == 1


def test_random_points_lie_on_the_network_and_keep_the_uniform_draws_that_do(grid):
    travel = SumoTravel(grid, TeleportTravel(), snap_max_m=30.0)  # needs no running SUMO
    ends = np.array([travel.roads.latlon_at(e, 0.0) for e in travel.roads.edge_ids])
    box = (ends[:, 0].min() - 0.005, ends[:, 0].max() + 0.005,
           ends[:, 1].min() - 0.005, ends[:, 1].max() + 0.005)  # a margin without roads
    lat, lon = travel.random_points(300, box, np.random.default_rng(1))
    assert travel.roads.snap(lat, lon, 30.0).result.ok.all()
    first = uniform_on_sphere(300, box, np.random.default_rng(1))
    on_road = travel.roads.snap(*first, 30.0).result.ok
    assert 0 < on_road.sum() < 300   # some of the first draws were off the network
    assert (lat[on_road] == first[0][on_road]).all() and (lon[on_road] == first[1][on_road]).all()
    with pytest.raises(EvsumoError, match="snap_max_m"):
        travel.random_points(5, (41.0, 41.01, -73.5, -73.49), np.random.default_rng(1))


def test_meso_vehicle_within_a_step_of_its_target_is_looked_at_every_30_s(grid, grid_run):
    # any later removal of such a vehicle counts as its arrival, so a look after each step
    # would only find what the check already knows; it is looked at for vanishing alone
    h = grid_run(grid, seed=1)  # meso, 5 s steps
    a, b = h.point("A0A1", 10.0), h.point("E4E5", 150.0)
    h.travel.place(0, *a)
    leg = h.travel.drive(0, "trip", a, b)
    check = h.travel._check
    near = set()  # (seen at, next look at) of the looks within one step's reach
    while leg.vid in check._watched:
        w = check._watched[leg.vid]
        if check._remaining_m(w) < w.step_m + 5.0:
            near.add((w.seen_t, w.look_t))
        h.env.run(until=h.env.now + 1.0)
    assert near and all(look - seen == LOOK_EVERY_S for seen, look in near)
    assert leg.done.value.failed is None


def test_legs_carry_the_estimate_of_their_ends(grid, grid_run):
    # the estimates of a step's legs are computed in one call: the same bits as one by one
    h = grid_run(grid, seed=3)
    out = _fleet_run(h, cars=8, legs=2, seed=3)
    assert len(out) == 16
    legs = [leg for leg in h.travel._car_leg.values()]
    assert legs
    for leg in legs:
        mi, s = h.travel.estimator.estimate(*leg.origin, *leg.dest)
        assert (leg.estimate_mi, leg.estimate_s) == (float(mi), float(s))


def test_positions_of_driving_cars_are_read_once_a_step_and_follow_the_step(grid, grid_run):
    h = grid_run(grid, seed=3)
    points = h.random_points(12, seed=5)
    legs = {}
    for car in range(6):
        h.travel.place(car, *points[car])
        legs[car] = h.travel.drive(car, "trip", points[car], points[car + 6])
    cars = np.arange(6)
    for until in (20, 40, 65):
        h.env.run(until=until)
        driving = [c for c in cars.tolist() if not legs[c].done.triggered]
        assert driving
        lat, lon, miles = h.travel.where_many(cars, legs)
        for c in cars.tolist():
            one = h.travel.where(legs[c])
            assert (one.lat, one.lon, one.distance_mi) == (lat[c], lon[c], miles[c])
        # within a step the answer is SUMO's: a fresh read gives the same edge and position,
        # and the road position network ETAs start from is the one read
        for c in driving:
            edge, pos, metres = h.travel._where(legs[c].vid, legs[c])
            assert (lat[c], lon[c]) == h.travel.roads.latlon_at(edge, pos)
            assert miles[c] == max(metres, 0.0) / METERS_PER_MILE
            assert h.travel._car_road(c, *points[c]) == (edge, pos)
        before = lat.copy(), lon.copy(), miles.copy()
        h.env.run(until=until + 10)   # two steps later the cars have moved on
        roads = {c: h.travel._car_road(c, *points[c]) for c in driving}   # before any read
        later = h.travel.where_many(cars, legs)
        moved = [c for c in driving if not legs[c].done.triggered]
        assert any(later[2][c] > before[2][c] for c in moved)
        for c in moved:
            assert roads[c] == h.travel._where(legs[c].vid, legs[c])[:2]
