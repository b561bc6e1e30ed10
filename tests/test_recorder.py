"""The recorder keeps its tables readable when a run is cut short."""

from pathlib import Path

import numpy as np
import pandas as pd

import evsumo
from evsumo.output.recorder import Recorder

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"


def test_event_cut_between_its_two_halves_is_dropped():
    rec = Recorder(n_trips=1)
    rec.event(time_s=1.0, kind="car", state="idle", car=0, soc=0.9)
    rec.event(time_s=2.0, kind="car", state="to_charger", car=0, soc=0.8)
    # What a Ctrl-C between event()'s two extends leaves: the float half of a third row only.
    rec._event_floats.extend((3.0, 0.7, np.nan, np.nan))
    table = rec.event_table()
    assert table["time_s"].tolist() == [1.0, 2.0]
    assert table["state"].tolist() == ["idle", "to_charger"]


def _read_back(table: pd.DataFrame, path: Path) -> pd.DataFrame:
    table.to_parquet(path, index=False)
    return pd.read_parquet(path)


def _types(table: pd.DataFrame) -> dict[str, str]:
    """Column -> dtype name ("category" whatever the categories)."""
    return {col: str(dtype) for col, dtype in table.dtypes.items()}


def _tables(rec: Recorder) -> dict[str, pd.DataFrame]:
    return {"events": rec.event_table(), "legs": rec.leg_table(),
            "charging_sessions": rec.session_table(), "timeseries": rec.sample_table()}


def test_tables_without_rows_keep_their_column_types_through_parquet(tmp_path):
    full = Recorder(n_trips=1)
    full.event(time_s=1.0, kind="car", state="idle", car=0, soc=0.9)
    full.leg(car=0, trip=0, charger=-1, kind="trip", start_s=1.0, end_s=2.0, distance_mi=0.5,
             estimate_mi=0.4, estimate_s=60.0, outcome="done")
    full.session(car=0, charger=1, arrive_s=2.0, plug_s=np.nan, end_s=3.0, kwh=0.0,
                 outcome="left")
    full.sample(time_s=0.0, cars_per_state=[1, 0, 0, 0, 0, 0], avg_soc=0.9, busy_chargers=0,
                queued_cars=0)
    with_rows = {name: _read_back(t, tmp_path / f"full_{name}.parquet")
                 for name, t in _tables(full).items()}
    for name, table in _tables(Recorder(n_trips=0)).items():
        empty = _read_back(table, tmp_path / f"{name}.parquet")
        assert len(empty) == 0 and len(with_rows[name]) == 1
        assert _types(empty) == _types(with_rows[name]), name
    sessions = pd.read_parquet(tmp_path / "charging_sessions.parquet")
    assert sessions["kwh"].dtype == np.float64 and sessions["car"].dtype == np.int64
    assert isinstance(sessions["outcome"].dtype, pd.CategoricalDtype)
    assert np.isfinite(sessions["kwh"]).all()


def test_a_run_without_charge_sessions_writes_a_typed_sessions_table(tmp_path):
    """C(t) = 0: no car ever goes to charge in this short run."""
    evsumo.run(QUICK, out=tmp_path / "run",
               overrides={"duration_h": 0.25, "fleet.size": 5, "demand.rate_per_min": 0.5,
                          "charging.always_value": 0.0, "output.plots": False,
                          "output.progress": False})
    sessions = pd.read_parquet(tmp_path / "run" / "charging_sessions.parquet")
    legs = pd.read_parquet(tmp_path / "run" / "legs.parquet")
    assert len(sessions) == 0 and len(legs) > 0
    for col in ("arrive_s", "plug_s", "end_s", "kwh"):
        assert sessions[col].dtype == np.float64, col
        assert np.isfinite(sessions[col]).all()
    assert sessions["car"].dtype == sessions["charger"].dtype == np.int64
    assert isinstance(sessions["outcome"].dtype, pd.CategoricalDtype)
    assert dict(sessions.dtypes[["car", "charger"]]) == dict(legs.dtypes[["car", "charger"]])
