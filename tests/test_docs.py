"""The documentation stays true: every scenario key documented, CI runs the README's command."""

from __future__ import annotations

import re
from pathlib import Path

from evsumo.scenario.load import fields_table

ROOT = Path(__file__).resolve().parents[1]


def test_every_scenario_key_is_in_the_reference():
    text = (ROOT / "docs" / "scenario.md").read_text()
    missing = [key for key, _, _ in fields_table() if f"`{key}`" not in text]
    assert not missing, f"docs/scenario.md lacks {missing}: regenerate it from fields_table()"


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text().splitlines()
    commands = [line for line in readme[:6] if line.startswith("python3.11 -m venv")]
    assert len(commands) == 2, "the README must start with the two set-up commands"
    test_command = commands[1].split("&& ", 2)[2]          # after venv creation and activation
    assert test_command in (ROOT / ".ci" / "run").read_text()


def test_docs_name_no_path_of_any_machine():
    """Docs write `$EVSUMO_DATA/...` or relative paths, never a folder of one machine."""
    machine_path = re.compile(r"(?<![\w$.~-])/(?:work|tmp|home|root|Users|mnt|opt)/")
    found = [f"{path.name}:{n}" for path in [ROOT / "README.md", *sorted(ROOT.glob("docs/*.md"))]
             for n, line in enumerate(path.read_text().splitlines(), 1)
             if machine_path.search(line)]
    assert not found, f"absolute machine paths in {found}"


def test_readme_test_command_lists_skip_reasons():
    readme = (ROOT / "README.md").read_text()
    assert "pytest -q -rs " in readme.splitlines()[4]
    for name in ("test_oracle.py", "test_tlc.py", "test_zones.py", "test_view.py"):
        assert name in readme  # which tests need EVSUMO_DATA (and Chromium) is said
