"""tools/short_legs.py: on a grid of two-way streets every target has another side, and it
shortens the shortest legs."""

from __future__ import annotations

import pytest
from tool_module import load_tool

pytestmark = pytest.mark.sumo


def test_the_far_side_of_a_two_way_grid_shortens_short_legs(grid, monkeypatch, capsys):
    monkeypatch.delenv("EVSUMO_DATA", raising=False)  # a network file needs no data
    assert load_tool("short_legs").main(["--net", str(grid), "--pairs", "300"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()
            if line.lstrip()[:1].isdigit() and "-" in line.split()[0]]
    assert len(rows) == 3  # the three bands of the estimate
    for _band, legs, snapped, best, one_way, _shorter in rows:
        assert int(legs) > 0 and one_way == "0%"  # netgenerate's grid is two-way throughout
        assert float(best) <= float(snapped)
    _, _, snapped, best, _, shorter = rows[0]
    assert float(best) < 0.8 * float(snapped) and shorter != "0%"  # the round-the-block loops


def test_an_unknown_network_is_a_clear_error(tmp_path, capsys):
    assert load_tool("short_legs").main(["--net", str(tmp_path / "none.net.xml")]) == 2
    assert "not found" in capsys.readouterr().err
