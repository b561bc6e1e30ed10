"""The run folder keeps what the user had: --overwrite replaces a run only once the new one has
run, removes only the files its manifest lists, and no output is ever left half-written."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from evsumo.cli.main import main
from evsumo.errors import EvsumoError
from evsumo.output.atomic import PART_MARK
from evsumo.output.manifest import MANIFEST, RUN_FILES
from evsumo.output.run_folder import STAGING_MARK, StagedRun

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"


def run_args(out: Path, *extra: str, scenario: Path = QUICK) -> list[str]:
    return ["run", str(scenario), "--hours", "1", "--no-progress", "--no-plots", "--out",
            str(out), *extra]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in sorted(folder.iterdir()) if f.is_file()}


def leftovers(folder: Path) -> list[str]:
    """Staging folders and temporary files anywhere under ``folder``."""
    return [str(p) for p in folder.rglob("*") if STAGING_MARK in p.name or PART_MARK in p.name]


def one_error_line(capsys) -> str:
    out, err = capsys.readouterr()
    assert "Traceback" not in err + out
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("evsumo: error: "), err
    return lines[0]


@pytest.fixture
def good_run(tmp_path, capsys) -> Path:
    """A finished run with adaptive_d (so d_trajectory.csv) and two files of the user's."""
    out = tmp_path / "run"
    assert main(run_args(out, "--matching", "adaptive_d")) == 0
    (out / "notes.txt").write_text("mine")
    (out / "sumo_notes.txt").write_text("mine too")   # the old sumo_* pattern deleted this
    capsys.readouterr()
    return out


def bad_trip_scenario(tmp_path: Path) -> Path:
    (tmp_path / "trips.csv").write_text("request_time_s,pickup_lat\n10,40.75\n")
    scenario = tmp_path / "bad.toml"
    scenario.write_text('[demand]\nsource = "file"\nfile = "trips.csv"\n')
    return scenario


def test_overwrite_with_a_failing_run_keeps_the_earlier_run(good_run, tmp_path, capsys):
    before = snapshot(good_run)
    code = main(run_args(good_run, "--overwrite", scenario=bad_trip_scenario(tmp_path)))
    assert code == 2 and "trips.csv" in one_error_line(capsys)
    assert snapshot(good_run) == before                   # the earlier run, byte for byte
    assert (good_run / "sumo_notes.txt").read_text() == "mine too"
    assert leftovers(tmp_path) == []


def test_overwrite_replaces_only_the_files_the_manifest_lists(good_run, capsys):
    listed = json.loads((good_run / MANIFEST).read_text())["files"]
    assert "d_trajectory.csv" in listed and "notes.txt" not in listed
    assert main(run_args(good_run)) == 2
    assert "already holds run files" in one_error_line(capsys)
    assert main(run_args(good_run, "--overwrite", "--matching", "closest")) == 0
    assert not (good_run / "d_trajectory.csv").exists()       # the earlier run's own file
    assert (good_run / "notes.txt").read_text() == "mine"
    assert (good_run / "sumo_notes.txt").read_text() == "mine too"
    files = json.loads((good_run / MANIFEST).read_text())["files"]
    assert sorted(files + [MANIFEST, "notes.txt", "sumo_notes.txt"]) == sorted(
        f.name for f in good_run.iterdir())
    assert leftovers(good_run.parent) == []


def test_a_folder_from_before_manifests(good_run, capsys):
    """No manifest: still refused without --overwrite; with it, only RUN_FILES names go."""
    (good_run / MANIFEST).unlink()
    (good_run / "sumo_log.txt").write_text("an old SUMO log")
    assert main(run_args(good_run)) == 2
    assert "already holds run files" in one_error_line(capsys)
    assert main(run_args(good_run, "--overwrite", "--matching", "closest")) == 0
    assert not (good_run / "sumo_log.txt").exists() and not (good_run / "d_trajectory.csv").exists()
    assert (good_run / "sumo_notes.txt").read_text() == "mine too"
    assert (good_run / MANIFEST).is_file()


def test_a_run_file_name_the_manifest_does_not_list_is_never_replaced(good_run, capsys):
    """A user's file under a run-file name (not the earlier run's) is refused, not deleted."""
    mine = good_run / "d_trajectory.csv"
    manifest = json.loads((good_run / MANIFEST).read_text())
    manifest["files"].remove(mine.name)
    (good_run / MANIFEST).write_text(json.dumps(manifest))
    assert main(run_args(good_run, "--overwrite")) == 2
    assert "d_trajectory.csv is not a file of an earlier evsumo run" in one_error_line(capsys)
    assert mine.is_file()


def test_disk_full_while_writing_is_a_clear_error_and_no_file_is_half_written(
        tmp_path, capsys, monkeypatch):
    """The 4th Parquet table (trips) runs out of space after writing half of it."""
    real = pd.DataFrame.to_parquet
    calls = []

    def full_disk(self, path, *args, **kwargs):
        calls.append(Path(path).name)
        if len(calls) == 4:
            real(self, path, *args, **kwargs)
            data = Path(path).read_bytes()
            Path(path).write_bytes(data[: len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, path, *args, **kwargs)

    monkeypatch.setattr(pd.DataFrame, "to_parquet", full_disk)
    out = tmp_path / "run"
    code = main(run_args(out))
    line = one_error_line(capsys)
    assert code == 2
    assert "No space left on device" in line and str(out / "trips.parquet") in line, line
    assert "results so far in" in line
    assert not (out / "trips.parquet").exists()
    assert not (out / "kpis.json").exists()          # written last: its absence says "incomplete"
    for name in ("events.parquet", "legs.parquet", "charging_sessions.parquet"):
        assert len(pd.read_parquet(out / name)) > 0, name
    assert json.loads((out / MANIFEST).read_text())["files"] == sorted(
        f.name for f in out.iterdir() if f.name != MANIFEST)
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("case", ["out_is_a_file", "out_under_a_file", "output_dir_is_a_file",
                                  "cannot_create", "compare_out_is_a_file",
                                  "batch_out_under_a_file", "data_out_under_a_file"])
def test_unusable_output_folders_are_refused_before_the_run(tmp_path, capsys, case):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    argv = {
        "out_is_a_file": run_args(blocker),
        "out_under_a_file": run_args(blocker / "run"),
        "output_dir_is_a_file": ["run", str(QUICK), "--hours", "1", "--no-progress",
                                 "--set", f"output.dir={str(blocker / 'runs')!r}"],
        # /proc takes no new folders, not even from root (chmod would not stop root)
        "cannot_create": run_args(Path("/proc") / "evsumo-run"),
        "compare_out_is_a_file": ["compare", str(QUICK), "--hours", "1", "--out", str(blocker)],
        "batch_out_under_a_file": ["batch", str(QUICK), "--out", str(blocker / "batch")],
        "data_out_under_a_file": ["data", "tlc", str(QUICK), "--out",
                                  str(blocker / "trips.parquet")],
    }[case]
    if case == "cannot_create" and not sys.platform.startswith("linux"):
        pytest.skip("needs Linux's /proc")
    assert main(argv) == 2
    line = one_error_line(capsys)
    assert ("a_file" in line or "/proc" in line), line
    assert blocker.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.parametrize("command", [["scenario", "fields"], ["policies"],
                                     ["run", str(QUICK), "--hours", "0.5", "--no-progress",
                                      "--no-plots"]], ids=["fields", "policies", "run"])
def test_a_closed_stdout_ends_quietly(tmp_path, command):
    """``evsumo ... | head -1``: exit 141 (128 + SIGPIPE), no traceback on stderr.

    The pipe's reader is gone before evsumo writes (as after ``head -1`` read its line), so
    every write fails, whatever the timing.
    """
    if command[0] == "run":
        command = [*command, "--out", str(tmp_path / "run")]
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run([sys.executable, "-m", "evsumo", *command], stdout=write_end,
                              stderr=subprocess.PIPE, cwd=tmp_path, timeout=300)
    finally:
        os.close(write_end)
    err = proc.stderr.decode()
    assert proc.returncode == 141 and err == "", err
    if command[0] == "run":
        assert (tmp_path / "run" / "kpis.json").is_file()   # the run finished and is kept


def test_every_file_name_the_writer_uses_is_a_run_file():
    """The help text and the manifest module name the same files the writer writes."""
    from evsumo.cli.run import RUN_EPILOG
    from evsumo.output.manifest import help_text

    text = RUN_EPILOG.format(files=help_text())
    for name in RUN_FILES:
        if not name.startswith("sumo_"):
            assert name in text.replace("\n", " "), name
    assert MANIFEST in text


def test_two_runs_into_one_folder_at_once_never_delete_each_other(tmp_path):
    """Both checked the folder while it was free; the second to finish must not remove the
    first (a default folder name moves on to -2; a given --out is refused, files kept)."""
    for fresh in (True, False):
        target = tmp_path / f"runs-{fresh}"
        first, second = StagedRun(target, fresh=fresh), StagedRun(target, fresh=fresh)
        (first.path / "kpis.json").write_text('{"run": 1}')
        (second.path / "kpis.json").write_text('{"run": 2}')
        assert first.commit() == target
        if fresh:
            assert second.commit() == tmp_path / f"runs-{fresh}-2"
        else:
            with pytest.raises(EvsumoError, match="got another run's files"):
                second.commit()
            assert (second.path / "kpis.json").read_text() == '{"run": 2}'
            second.discard()
        assert (target / "kpis.json").read_text() == '{"run": 1}'
    assert leftovers(tmp_path) == []
