"""User policies from the command line: --plugin, the scenario's `plugins`, entry points, batch
workers (local and Ray), and bad plugins as one clean error."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from evsumo.batch.plan import plan_batch
from evsumo.batch.runner import run_batch
from evsumo.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "my_selector.py"
SHORT = ["--hours", "0.5", "--no-plots", "-q"]

TINY = """\
name = "tiny"
duration_h = 0.5
[fleet]
size = 40
[chargers]
count = 4
[demand]
source = "synthetic"
rate_per_min = 2.0
[output]
plots = false
"""


def evsumo(*args: str, cwd: Path = ROOT, pythonpath: tuple[Path, ...] = ()):
    """``python -m evsumo ARGS`` in a fresh process (its policy registries start empty)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(map(str, (ROOT, *pythonpath))))
    return subprocess.run([sys.executable, "-m", "evsumo", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_the_readme_example_runs_through_the_cli(tmp_path):
    """The issue's command: without the plugin the name is unknown, with it the run uses it."""
    args = ["run", "scenarios/quick.toml", "--set", "matching.policy=most_charged_nearby",
            *SHORT, "--out"]
    without = evsumo(*args, str(tmp_path / "no"))
    assert without.returncode == 2
    assert "unknown matching policy 'most_charged_nearby'" in without.stderr
    done = evsumo(*args, str(tmp_path / "run"), "--plugin", "docs/examples/my_selector.py")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""   # -q: nothing but warnings and errors on stderr
    assert "Service level" in done.stdout
    kpis = json.loads((tmp_path / "run" / "kpis.json").read_text())
    assert kpis["requests"] > 0 and kpis["completed"] > 0
    written = (tmp_path / "run" / "scenario.toml").read_text()
    assert 'policy = "most_charged_nearby"' in written and str(EXAMPLE) in written


def test_policies_lists_a_plugin_with_its_description_and_parameters():
    done = evsumo("policies", "--plugin", "docs/examples/my_selector.py")
    assert done.returncode == 0, done.stderr
    line = next(i for i, text in enumerate(done.stdout.splitlines())
                if text.strip().startswith("most_charged_nearby "))
    lines = done.stdout.splitlines()
    assert "The most charged car able to make the trip among the ``matching.d`` nearest." in \
        lines[line] and str(EXAMPLE) in lines[line]
    assert lines[line + 1].strip() == "parameters: matching.d"


HALF = '''\
from evsumo.policies.registry import THRESHOLDS


@THRESHOLDS.register("half")
class Half:
    """C(t) = one half, all day."""

    def __init__(self, cfg, start):
        pass

    def value(self, now_s):
        return 0.5
'''


def test_the_scenario_plugins_key_is_relative_to_the_scenario_file(tmp_path):
    """The file's plugin beside the file, --plugin's in the current folder: both load."""
    folder = tmp_path / "study"
    folder.mkdir()
    shutil.copy(EXAMPLE, folder / "mine.py")
    (tmp_path / "half.py").write_text(HALF)
    (folder / "s.toml").write_text('plugins = ["mine.py"]\n' + TINY.replace(
        "[fleet]", '[matching]\npolicy = "most_charged_nearby"\n[fleet]'))
    done = evsumo("run", str(folder / "s.toml"), "--plugin", "half.py", "--set",
                  "charging.threshold=half", *SHORT, "--out", str(tmp_path / "run"),
                  cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / "run" / "kpis.json").read_text())["completed"] > 0
    (folder / "mine.py").unlink()
    gone = evsumo("run", str(folder / "s.toml"), *SHORT, "--out", "x", cwd=tmp_path)
    assert gone.returncode == 2
    assert gone.stderr.startswith(f"evsumo: error: scenario key plugins: 'mine.py' not found "
                                  f"(looked in: {folder / 'mine.py'}")


def test_an_installed_package_registers_through_its_entry_point(tmp_path):
    site = tmp_path / "site"
    (site / "evsumo_demo_plugin-1.0.dist-info").mkdir(parents=True)
    (site / "evsumo_demo_plugin-1.0.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: evsumo-demo-plugin\nVersion: 1.0\n")
    (site / "evsumo_demo_plugin-1.0.dist-info" / "entry_points.txt").write_text(
        "[evsumo.plugins]\ndemo = demo_policies\n")
    (site / "demo_policies.py").write_text(
        "from evsumo.policies.registry import THRESHOLDS\n\n\n"
        "@THRESHOLDS.register('half')\nclass Half:\n"
        "    '''C(t) = one half, all day.'''\n\n"
        "    def __init__(self, cfg, start):\n        pass\n\n"
        "    def value(self, now_s):\n        return 0.5\n")
    listed = evsumo("policies", pythonpath=(site,))
    assert listed.returncode == 0, listed.stderr
    line = next(text for text in listed.stdout.splitlines() if text.strip().startswith("half "))
    assert line.split() == ["half", "C(t)", "=", "one", "half,", "all", "day.", "[demo_policies]"]
    done = evsumo("run", "scenarios/quick.toml", "--set", "charging.threshold=half", *SHORT,
                  "--out", str(tmp_path / "run"), pythonpath=(site,))
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("body, needle", [
    (None, "not found (looked in: "),
    ("import evsumo_no_such_module\n", "ModuleNotFoundError: No module named "
     "'evsumo_no_such_module'"),
    ("def broken(:\n", "SyntaxError"),
    ("from evsumo.policies.registry import SELECTORS\nSELECTORS.register('closest')(object)\n",
     "matching policy 'closest' is already registered (by evsumo.policies.matching)"),
], ids=["missing", "import_error", "syntax_error", "name_twice"])
def test_a_bad_plugin_is_one_error_naming_it(tmp_path, capsys, monkeypatch, body, needle):
    monkeypatch.chdir(tmp_path)
    name = f"bad_{abs(hash(needle))}.py"
    if body is not None:
        (tmp_path / name).write_text(body)
    code = main(["run", "--plugin", name, *SHORT, "--out", str(tmp_path / "run")])
    out, err = capsys.readouterr()
    assert code == 2 and "Traceback" not in err
    named = (name if body is None else tmp_path / name)  # found files are named absolute
    assert err.startswith(f"evsumo: error: plugin {named}: ") and needle in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_a_missing_plugin_module_is_named(capsys):
    assert main(["policies", "--plugin", "evsumo_no_such_plugin"]) == 2
    assert capsys.readouterr().err.strip() == (
        "evsumo: error: plugin evsumo_no_such_plugin: no module named 'evsumo_no_such_plugin' "
        "(a plugin file needs a name ending in .py)")


def test_batch_workers_load_the_plugin(tmp_path):
    """Local worker processes get the plugin through the scenario they load."""
    (tmp_path / "tiny.toml").write_text(TINY)
    done = evsumo("batch", str(tmp_path / "tiny.toml"), "--plugin", str(EXAMPLE), "--set",
                  "matching.policy='most_charged_nearby'", "-j", "1", "-q",
                  "--out", str(tmp_path / "b"))
    assert done.returncode == 0, done.stdout + done.stderr
    kpis = json.loads((tmp_path / "b" / "tiny" / "kpis.json").read_text())
    assert kpis["completed"] > 0


def test_ray_workers_load_the_plugin(tmp_path):
    ray = pytest.importorskip("ray")
    (tmp_path / "tiny.toml").write_text(TINY)
    runs = plan_batch([tmp_path / "tiny.toml"], (
        f"plugins={json.dumps([str(EXAMPLE)])}", "matching.policy='most_charged_nearby'"))
    temp = tempfile.mkdtemp(prefix="evsumo-ray-")  # short: Ray's socket paths have a length cap
    try:
        ray.init(num_cpus=1, object_store_memory=80 * 2**20, include_dashboard=False,
                 log_to_driver=False, _temp_dir=temp)
        outcomes = run_batch(runs, tmp_path / "ray", jobs=1, executor="ray")
    finally:
        ray.shutdown()
        shutil.rmtree(temp, ignore_errors=True)
    assert [o.status for o in outcomes] == ["ok"], [o.error for o in outcomes]
    assert outcomes[0].kpis["completed"] > 0


def test_declared_parameters_win_over_the_ones_found_in_the_source():
    from evsumo.policies.registry import Registry

    registry = Registry("test policy")

    @registry.register("found")
    class Found:
        """Reads two keys."""

        def __init__(self, cfg):
            self.a, self.b = cfg.alpha, self.cfg_like().beta

        def cfg_like(self):
            return self

    @registry.register("declared", params=["alpha"])
    def declared(cfg):
        return cfg.alpha + cfg.gamma

    assert registry.describe("found").description == "Reads two keys."
    assert {"alpha", "beta"} <= set(registry.describe("found").reads)
    assert "a" not in registry.describe("found").reads        # self.a is not the config's
    assert registry.describe("declared").reads == ("alpha",)
    assert registry.describe("declared").description == ""
