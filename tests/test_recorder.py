"""The recorder keeps its tables readable when a run is cut short."""

import numpy as np

from evsumo.output.recorder import Recorder


def test_event_cut_between_its_two_halves_is_dropped():
    rec = Recorder(n_trips=1)
    rec.event(time_s=1.0, kind="car", state="idle", car=0, soc=0.9)
    rec.event(time_s=2.0, kind="car", state="to_charger", car=0, soc=0.8)
    # What a Ctrl-C between event()'s two extends leaves: the float half of a third row only.
    rec._event_floats.extend((3.0, 0.7, np.nan, np.nan))
    table = rec.event_table()
    assert table["time_s"].tolist() == [1.0, 2.0]
    assert table["state"].tolist() == ["idle", "to_charger"]
