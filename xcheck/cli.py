"""`xcheck` command line: run one method, compare both, bench, calibrate SPH walls.

    xcheck run SCENE.toml --method sph|foam|overset [--set KEY=VALUE]... [--np N] [--out DIR]
    xcheck compare SCENE.toml [--set KEY=VALUE]... [--np N] [--out DIR]
    xcheck bench SCENE.toml [--set KEY=VALUE]... [--np N] [--out DIR]
    xcheck stability SCENE.toml [--set KEY=VALUE]... [--np N] [--out DIR]
    xcheck calibrate-walls [--np N] [--out DIR]
    xcheck schema

Every command validates the scene before any engine starts and writes DIR/summary.json.
A duct scene gives velocity fields against the duct series; a Couette scene (flow.kind =
"couette") gives a spheroid's rotation period against Jeffery's orbit: SPH and overset OpenFOAM
turn the particle freely, foam finds its torque-free rate at fixed orientations (quasi-static).
Exit status: 0 ok, 1 a run failed or was unstable, 2 bad input, 130 interrupted.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import time
from pathlib import Path


from xcheck import record as records
from xcheck import scene as scenes

RESULTS = Path("results")
EXIT = {"ok": 0, "unstable": 1, "failed": 1, "interrupted": 130}


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


ENGINES = {("sph", "duct"): "sph_case.case", ("sph", "couette"): "sph_case.case",
           ("foam", "duct"): "foam_cases.case", ("foam", "couette"): "foam_cases.quasistatic",
           ("overset", "couette"): "foam_cases.overset"}


def check_engines(scene, methods) -> None:
    """Inputs that only a method can judge (the SPH wall calibration range, the overset component's
    room), before any engine starts."""
    for method in methods:
        if (method, scene["flow.kind"]) not in ENGINES:
            raise scenes.InputError(f"--method {method}: not for flow.kind = {scene['flow.kind']!r}, allowed: "
                                    + ", ".join(m for m, kind in ENGINES if kind == scene["flow.kind"]))
    if "sph" in methods:
        from sph_case import case
        case.check(scene)
    if "overset" in methods:
        from foam_cases import overset
        overset.check(scene)


def run_method(scene, method: str, run_dir: Path, np_ranks: int = 1):
    """One engine run, judged against its analytic reference; writes run_dir/summary.json.

    Returns (record, result): the field on the common grid (duct) or the rotation curve
    {"phi", "rate", "period_s"} (Couette); None for a run that did not finish.
    """
    module = importlib.import_module(ENGINES[method, scene["flow.kind"]])
    run_dir.mkdir(parents=True, exist_ok=True)
    judge = _run_rotation if scene.couette else _run_field
    try:
        record, field = judge(scene, method, module, run_dir, np_ranks)
    except FileNotFoundError as error:          # an engine binary, or a file it should have written, missing
        record, field = records.RunRecord(method=method, status="failed", message=str(error)), None
    if record.status != "ok":
        say(f"{method}: {record.status}: {record.message}")
    records.write_summary(run_dir, {"command": "run", "method": method, "status": record.status,
                                    "scene": scene.summary(), "record": record.to_dict()})
    return record, field


def _run_field(scene, method: str, module, run_dir: Path, np_ranks: int):
    """Steady duct flow: the field on the common grid against the duct series."""
    from comparison import fields

    record, samples = module.run(scene, run_dir, np_ranks, say=say)
    if samples is None:
        return record, None
    grid = fields.common_grid(scene)
    reference = fields.analytic_field(scene, grid)
    if method == "sph":
        field = fields.resample_particles(samples["points"], samples["u"], scene.h, scene.spacing, grid)
        record.diagnostics["wall_slip"] = fields.wall_slip(
            samples["points"], samples["u"], scene.h, scene["channel.width"], scene["channel.height"], scene.u_max)
    else:
        field = fields.resample_cells(samples["points"], samples["u"], scene["channel.width"],
                                      scene["channel.height"], grid)
    record.errors = fields.errors(field, reference)
    mean_ratio = fields.section_mean(field) / fields.section_mean(reference)
    record.diagnostics.update({"u_mean_m_s": mean_ratio * scene.u_mean,
                               "reynolds_reached": mean_ratio * scene.reynolds})
    if "velocity_vtk" in scene["outputs.write"]:
        fields.write_vtk(run_dir / "velocity.vtr", grid, {"u": field, "u_analytic": reference,
                                                          "error": field - reference})
        record.files["velocity_vtk"] = "velocity.vtr"
    say(f"{method}: {record.status}, L2 error vs analytic {record.errors['l2']:.3%}, "
        f"max {record.errors['max']:.3%}, wall time {record.wall_time_s:.1f} s")
    return record, field


def _run_rotation(scene, method: str, module, run_dir: Path, np_ranks: int):
    """A particle turning in shear: its period and omega(phi) against Jeffery's orbit."""
    from comparison import rotation

    record, turning = module.run_couette(scene, run_dir, np_ranks, say=say)
    if turning is None:
        return record, None
    from comparison.report import ROTATION_LABELS

    record.errors, found, curve = rotation.judge(scene, turning, run_dir, ROTATION_LABELS[method])
    record.diagnostics.update(found)
    record.files.update(rotation_csv="rotation.csv", rotation_plot="rotation.png")
    if found["period_s"]:
        say(f"{method}: {record.status}, period {found['period_s'] * 1e6:.1f} us against Jeffery "
            f"{found['jeffery_period_s'] * 1e6:.1f} us ({record.errors['period']:+.2%}), "
            f"wall time {record.wall_time_s:.1f} s")
    else:
        say(f"{method}: {record.status}, the axis turned {found['turned_rad']:.2f} rad: no period measured")
    return record, curve


def _scene(args):
    return scenes.load(args.scene, args.set)


def cmd_run(args) -> int:
    scene = _scene(args)
    check_engines(scene, [args.method])
    run_dir = records.new_run_dir(args.out, RESULTS, f"{scene.name}-{args.method}")
    record, _ = run_method(scene, args.method, run_dir, args.np)
    say(f"summary: {run_dir / 'summary.json'}")
    return EXIT[record.status]


def cmd_compare(args) -> int:
    from comparison import report

    scene = _scene(args)
    methods = scene["compare.methods"]
    check_engines(scene, methods)
    run_dir = records.new_run_dir(args.out, RESULTS, f"{scene.name}-compare")
    results = {}
    for method in methods:
        results[method] = run_method(scene, method, run_dir / method, args.np)
        if results[method][0].status == "interrupted":
            break
    summary = report.write(scene, results, run_dir)
    say(f"report: {run_dir / 'report.html'}")
    return max(EXIT[r.status] for r, _ in results.values()) if summary["status"] != "interrupted" else 130


def _study(args, command: str, runs, study) -> int:
    """bench and stability: every run's scene checked before any engine starts, then all run."""
    scene = _scene(args)
    for method, level in runs(scene):
        check_engines(level, [method])
    run_dir = records.new_run_dir(args.out, RESULTS, f"{scene.name}-{command}")
    summary = study(scene, run_dir, args.np, run_method)
    say(f"{command}: {run_dir / f'{command}.html'}")
    return EXIT[summary["status"]]


def cmd_bench(args) -> int:
    from comparison import bench

    return _study(args, "bench", lambda scene: [(m, level) for m, _, level, _ in bench.levels(scene)], bench.run)


def cmd_stability(args) -> int:
    from comparison import bench

    return _study(args, "stability", lambda scene: [(m, level) for m, _, _, level in bench.stability_levels(scene)],
                  bench.stability)


def cmd_calibrate(args) -> int:
    from sph_case import walls

    run_dir = records.new_run_dir(args.out, RESULTS, "wall-calibration")
    start = time.perf_counter()
    table = walls.calibrate(run_dir, args.np, say=say)
    records.write_summary(run_dir, {"command": "calibrate-walls", "status": "ok", "table": table,
                                    "wall_time_s": time.perf_counter() - start})
    say(f"calibration table: {walls.TABLE}")
    return 0


def cmd_schema(args) -> int:
    print(scenes.schema_table())
    return 0


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="xcheck", description=__doc__.split("\n\n")[0])
    sub = top.add_subparsers(dest="command", required=True)

    def scene_command(name, func, help_text):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("scene", help="scene TOML file (SI units)")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scene key, e.g. --set channel.width=30e-6")
        p.add_argument("--np", type=int, default=1, help="MPI ranks per engine (default 1)")
        p.add_argument("--out", help="output folder (must be new or empty)")
        p.set_defaults(func=func)
        return p

    scene_command("run", cmd_run, "run one method").add_argument(
        "--method", choices=("sph", "foam", "overset"), required=True,
        help="foam: steady solves (duct) or quasi-static torque-free rates (couette); overset: a freely "
             "turning particle (couette)")
    scene_command("compare", cmd_compare, "run both methods and write the comparison report")
    scene_command("bench", cmd_bench, "error versus wall time at several resolutions of each method")
    scene_command("stability", cmd_stability, "stability sweep: SPH time step and sound speed (and the "
                  "overset coupling on a couette scene with overset in compare.methods)")
    cal = sub.add_parser("calibrate-walls", help="measure the SPH wall offset (writes sph_case/wall_offset.json)")
    cal.add_argument("--np", type=int, default=1)
    cal.add_argument("--out")
    cal.set_defaults(func=cmd_calibrate)
    sub.add_parser("schema", help="print the scene keys as a Markdown table").set_defaults(func=cmd_schema)
    return top


def _terminate(signum, frame):
    raise KeyboardInterrupt           # a killed run (SIGTERM, e.g. a batch system) is an interrupted one


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    args = parser().parse_args(argv)
    if getattr(args, "np", 1) < 1:
        say(f"--np = {args.np}: allowed: >= 1")
        return 2
    try:
        return args.func(args)
    except (scenes.InputError, records.RunDirError) as error:
        for line in str(error).splitlines():
            say(f"error: {line}")
        return 2
    except KeyboardInterrupt:
        say("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
