"""The shape of the code: data flows one way, no module outside a scenario tests the flow kind,
a new scenario and a new engine are each one registration, and an installed wheel carries every
deck and case template."""
import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import xcheck  # noqa: F401  (registers the kinds and engines)
from core import engine as engines, scene as scenes
from core.record import RunRecord, outcome, write_summary
from xcheck.cli import main
from tests.conftest import ROOT

LAYERS = {"core": 0, "sph_case": 1, "foam_cases": 1, "meshes": 1, "comparison": 2, "xcheck": 3}
ENGINE_PACKAGES = ("sph_case", "foam_cases")
SCENARIO_MODULES = {"comparison/duct.py", "comparison/couette.py", "comparison/lift.py", "comparison/migration.py"}


def project_imports():
    """(importing file, imported top-level project package) for every import in the project."""
    for package in LAYERS:
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else []
                for name in names:
                    if name.split(".")[0] in LAYERS:
                        yield path.relative_to(ROOT), name.split(".")[0]


def test_imports_flow_down_the_layers_and_engines_stay_apart():
    upward = [(str(f), to) for f, to in project_imports()
              if LAYERS[to] > LAYERS[f.parts[0]] or (to in ENGINE_PACKAGES + ("meshes",) and LAYERS[f.parts[0]] == 1
                                                       and to != f.parts[0] and to != "meshes")]
    assert upward == []


def test_nothing_outside_the_scenario_modules_tests_the_flow_kind():
    kinds = set(scenes.KINDS)
    found = []
    for package in LAYERS:
        for path in (ROOT / package).rglob("*.py"):
            if str(path.relative_to(ROOT)) in SCENARIO_MODULES:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                compared = isinstance(node, ast.Compare) and any(
                    isinstance(c, ast.Constant) and c.value in kinds for c in [node.left, *node.comparators])
                subscripted = isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) \
                    and node.slice.value == "flow.kind" and getattr(node.value, "id", "") != "SCHEMA"
                attribute = isinstance(node, ast.Attribute) and node.attr in kinds
                if compared or subscripted or attribute:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert found == []


# --- a stub scenario and a stub engine, each registered by its class alone -----------------------------
@pytest.fixture
def stub():
    """A scenario whose answer is a number and an engine that converges to it at second order;
    neither touches any other module. Unregistered afterwards."""
    before = (dict(scenes.SCHEMA), dict(scenes.KINDS), list(scenes.METHODS), dict(engines.ENGINES))

    class Target(scenes.Scene, kind="target"):
        doc = "a number to hit (test stub)"
        observable = "number"
        walls = ("z",)
        keys = {"flow.target": scenes.key("float", None, "target: the exact answer", scenes.positive),
                "flow.more_targets": scenes.key("vector", [], "target: further answers, each its own case")}
        u_max = decay_time = reynolds = 1.0
        error_name, stability_error = "relative error", "relative"

        def auto_end_time(self):
            return 1.0

        def cases(self):
            more = self["flow.more_targets"]
            return [(f"t{v:g}", {"flow.target": v, "flow.more_targets": []}) for v in [self["flow.target"], *more]] \
                if more else []

        def judge(self, record, raw, run_dir, label):
            record.errors["relative"] = abs(raw["value"] / self["flow.target"] - 1)
            return {"value": raw["value"]}, f"value {raw['value']:.6g}"

        def bench_row(self, record):
            return {"error": record.errors.get("relative")}

        def bench_convergence(self, rows):
            from comparison.bench import observed_order
            return {"observed_order": {"counter": observed_order([r["resolution_m"] for r in rows],
                                                                 [r["error"] for r in rows])}}

        def bench_text(self, convergence, labels):
            return f"<p>order {convergence['observed_order']['counter']:.2f}</p>"

        def report(self, results, labels, run_dir):
            summary = {"command": "compare", "status": "ok", "values": {m: v for m, (_, v) in results.items()}}
            (run_dir / "report.html").write_text("<p>stub</p>")
            write_summary(run_dir, summary)
            return summary

    class Counter(engines.Engine, method="counter"):
        labels = {"number": "a counter"}
        keys = {"counter.cells": scenes.key("int", 8, "counter: resolution", (lambda v: v >= 2, ">= 2")),
                "bench.counter_cells": scenes.key("vector", [4, 8, 16], "bench: counter resolutions")}

        runs = []

        def run(self, scene, run_dir, np_ranks=1, say=print, resume=False):
            self.runs.append(("resumed to", scene.end_time) if resume else scene["flow.target"])
            record = RunRecord(method="counter", counts={"cells": scene["counter.cells"]})
            with outcome(record):
                value = scene["flow.target"] * (1 + 1 / scene["counter.cells"] ** 2)
            return record, {"value": value}

        def resumes(self, scene, run_dir):
            return (Path(run_dir) / "checkpoint").exists()

        def bench_levels(self, scene):
            return [(f"n{int(n)}", {"counter.cells": int(n)}, 1 / n) for n in scene["bench.counter_cells"]]

    yield Counter
    scenes.SCHEMA.clear(), scenes.SCHEMA.update(before[0])
    scenes.KINDS.clear(), scenes.KINDS.update(before[1])
    scenes.METHODS[:] = before[2]
    engines.ENGINES.clear(), engines.ENGINES.update(before[3])


def test_a_new_scenario_and_engine_run_through_run_compare_and_bench(stub, tmp_path):
    scene_file = tmp_path / "target.toml"
    scene_file.write_text('[channel]\nwidth = 1e-5\nheight = 1e-5\nlength = 1e-5\n[flow]\nkind = "target"\n'
                          'target = 2.0\n[compare]\nmethods = ["counter"]\n')
    assert main(["run", str(scene_file), "--method", "counter", "--out", str(tmp_path / "run")]) == 0
    record = json.loads((tmp_path / "run/summary.json").read_text())["record"]
    assert record["errors"]["relative"] == pytest.approx(1 / 64)
    assert main(["compare", str(scene_file), "--out", str(tmp_path / "compare")]) == 0
    assert json.loads((tmp_path / "compare/summary.json").read_text())["values"]["counter"]["value"] == \
        pytest.approx(2 / 64 + 2)
    assert main(["bench", str(scene_file), "--out", str(tmp_path / "bench")]) == 0
    bench = json.loads((tmp_path / "bench/summary.json").read_text())
    assert bench["observed_order"]["counter"] == pytest.approx(2.0, rel=1e-6)
    assert [r["level"] for r in bench["rows"]] == ["n4", "n8", "n16"]
    # the engines that do not support the new kind are refused by name
    assert main(["run", str(scene_file), "--method", "sph"]) == 2


def test_a_scene_of_cases_runs_one_case_alone_and_resumes_the_rest(stub, tmp_path, capsys):
    """What a cluster array job does: each task runs one case into the shared folder; then one
    `compare --resume` reads the finished cases back, runs the missing ones, and reports."""
    scene_file = tmp_path / "targets.toml"
    scene_file.write_text('[channel]\nwidth = 1e-5\nheight = 1e-5\nlength = 1e-5\n[flow]\nkind = "target"\n'
                          'target = 2.0\nmore_targets = [3.0, 5.0]\n[compare]\nmethods = ["counter"]\n')
    out = tmp_path / "line"
    assert main(["run", str(scene_file), "--method", "counter", "--case", "1", "--out", str(out)]) == 0
    assert stub.runs == [3.0] and (out / "counter/t3/summary.json").exists()
    assert main(["run", str(scene_file), "--method", "counter", "--case", "1", "--out", str(out)]) == 2  # no overwrite
    assert main(["run", str(scene_file), "--method", "counter", "--case", "3", "--out", str(out)]) == 2
    assert "--case 3: the scene has 3 cases, allowed: 0..2" in capsys.readouterr().err
    assert main(["compare", str(scene_file), "--out", str(out), "--resume"]) == 0
    assert stub.runs == [3.0, 2.0, 5.0]                       # t3 was read back, not rerun
    values = json.loads((out / "summary.json").read_text())["values"]["counter"]
    assert [v["value"] for v in values] == pytest.approx([2 + 2 / 64, 3 + 3 / 64, 5 + 5 / 64])
    assert "t3 already finished, read back" in capsys.readouterr().err
    # a case killed before its summary is moved aside (logs kept) and rerun; other settings are refused
    (out / "counter/t5/summary.json").unlink()
    assert main(["compare", str(scene_file), "--out", str(out), "--resume"]) == 0
    assert stub.runs[-1] == 5.0 and len(list((out / "counter").glob("t5.unfinished-*"))) == 1
    assert main(["compare", str(scene_file), "--out", str(out), "--resume", "--set", "counter.cells=16"]) == 2
    assert "was run with counter.cells = 8, not 16: choose another --out" in capsys.readouterr().err
    # another engine's settings leave this engine's runs as they are: read back, not refused or rerun
    runs = list(stub.runs)
    assert main(["compare", str(scene_file), "--out", str(out), "--resume", "--set", "foam.cells_across=30"]) == 0
    assert stub.runs == runs
    # a run made before a key existed (here: fluid.density taken out of its record) is read back at the default
    stored = json.loads((out / "counter/t3/summary.json").read_text())
    del stored["scene"]["values"]["fluid.density"]
    (out / "counter/t3/summary.json").write_text(json.dumps(stored))
    assert main(["compare", str(scene_file), "--out", str(out), "--resume"]) == 0 and stub.runs == runs
    assert main(["compare", str(scene_file), "--out", str(out), "--resume", "--set", "fluid.density=998"]) == 2


def test_a_finished_run_resumed_with_a_longer_end_time_goes_on_from_its_checkpoint(stub, tmp_path, capsys):
    scene_file = tmp_path / "target.toml"
    scene_file.write_text('[channel]\nwidth = 1e-5\nheight = 1e-5\nlength = 1e-5\n[flow]\nkind = "target"\n'
                          'target = 2.0\n[run]\nend_time = 1e-3\n[compare]\nmethods = ["counter"]\n')
    out = str(tmp_path / "run")
    again = lambda *more: main(["run", str(scene_file), "--method", "counter", "--out", out, "--resume", *more])
    assert main(["run", str(scene_file), "--method", "counter", "--out", out]) == 0 and stub.runs == [2.0]
    assert again("--set", "run.end_time=2e-3") == 2                    # no checkpoint to go on from
    assert "was run with run.end_time = 0.001, not 0.002" in capsys.readouterr().err
    (Path(out) / "checkpoint").write_text("")
    assert again() == 0 and stub.runs == [2.0]                          # the same end: read back
    assert again("--set", "run.end_time=2e-3") == 0 and stub.runs[-1] == ("resumed to", 2e-3)
    assert "continuing from its checkpoint to 0.002 s" in capsys.readouterr().err
    kept = json.loads((Path(out) / "summary.part1.json").read_text())          # the first run's, not overwritten
    assert kept["status"] == "ok" and kept["scene"]["values"]["run.end_time"] == 1e-3
    assert again("--set", "run.end_time=1e-3") == 2                    # never shortened
    assert again("--set", "run.end_time=3e-3", "--set", "counter.cells=16") == 2    # nor anything else changed


def test_bench_and_stability_on_a_stub_engine_refuse_before_running(stub, tmp_path, capsys):
    scene_file = tmp_path / "target.toml"
    scene_file.write_text('[channel]\nwidth = 1e-5\nheight = 1e-5\nlength = 1e-5\n[flow]\nkind = "target"\n'
                          'target = 2.0\n[compare]\nmethods = ["counter"]\n[bench]\ncounter_cells = [4, 1, 16]\n')
    assert main(["bench", str(scene_file), "--out", str(tmp_path / "bench")]) == 2
    assert "counter.cells = 1: allowed: >= 2" in capsys.readouterr().err
    assert not (tmp_path / "bench").exists()


# --- packaging ----------------------------------------------------------------------------------------
def test_a_wheel_carries_every_deck_case_template_and_reference_table(tmp_path):
    """Built from a copy of the source, installed into a scratch folder, run from elsewhere: each
    engine finds every template file that the source tree has."""
    source = tmp_path / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".venv", "results", ".git", "build", "*.egg-info",
                                                                "__pycache__", ".pytest_cache", "tests"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path / "wheel"), str(source)],
                   check=True, capture_output=True)
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(tmp_path / "site"),
                    *map(str, (tmp_path / "wheel").glob("*.whl"))], check=True, capture_output=True)
    expected = sorted(str(p.relative_to(ROOT)) for package in ("sph_case", "foam_cases", "comparison")
                      for p in (ROOT / package).rglob("*") if p.is_file() and p.suffix not in (".py", ".pyc"))
    probe = ("import sys, pathlib; sys.path.insert(0, sys.argv[1]); import sph_case.case, foam_cases.case; "
             "site = pathlib.Path(sph_case.case.__file__).parents[1]; print(site); "
             "print('\\n'.join(str(p.relative_to(site)) for d in ('sph_case', 'foam_cases', 'comparison') "
             "for p in (site / d).rglob('*') if p.is_file() and p.suffix not in ('.py', '.pyc')))")
    out = subprocess.run([sys.executable, "-c", probe, str(tmp_path / "site")], cwd=tmp_path, check=True,
                         capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ""}).stdout.split("\n")
    assert Path(out[0]) == tmp_path / "site"
    assert sorted(line for line in out[1:] if line) == expected
