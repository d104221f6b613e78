"""`xcheck` command line: parse, ask the scenario and the engines (xcheck.studies), write.

    xcheck run SCENE.toml --method METHOD [--set KEY=VALUE]... [--np N] [--out DIR] [--case K] [--resume]
    xcheck compare SCENE.toml [--set KEY=VALUE]... [--np N] [--out DIR] [--resume]
    xcheck bench SCENE.toml [--set KEY=VALUE]... [--np N] [--out DIR]
    xcheck stability SCENE.toml [--set KEY=VALUE]... [--np N] [--out DIR]
    xcheck calibrate-walls [--np N] [--out DIR] [--density-filter F]
    xcheck calibrate-bodies [--np N] [--out DIR] [--density-filter F]
    xcheck throughput SCENE.toml... [--ranks 1 2] [--steps N] [--out DIR]
    xcheck schema

Every command validates the scene and checks every run's engine before any engine starts,
and writes DIR/summary.json. A duct scene gives velocity fields against the duct series; a
Couette scene (flow.kind = "couette") gives a spheroid's rotation against Jeffery's orbit; a
lift scene (flow.kind = "lift") a held particle's lift along a line of positions; a migration
scene (flow.kind = "migration") a free particle's trajectory, rotation and focusing.
Exit status: 0 ok, 1 a run failed or was unstable, 2 bad input, 130 interrupted.
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

import xcheck
from core import record as records
from core import scene as scenes
from xcheck import studies

RESULTS = Path("results")
EXIT = records.EXIT_CODES


def cmd_run(args) -> int:
    scene = xcheck.load(args.scene, args.set)
    label = None
    if args.case is not None:           # one case of a multi-case scene, where `compare --resume` finds it
        cases = scene.cases()
        if not 0 <= args.case < len(cases):
            raise scenes.InputError(f"--case {args.case}: the scene has {len(cases)} cases, allowed: 0..{len(cases) - 1}"
                                    if cases else f"--case {args.case}: the scene is a single run, allowed: no --case")
        label, overrides = cases[args.case]
        scene = scene.with_values(overrides)
    studies.check_all([(scene, [args.method])])          # (of a scene of cases: every case)
    if args.plan:
        plan = xcheck.ENGINES[args.method].plan(scene) or {}
        cost = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in plan.items())
        studies.say(f"{scene.name}{f' case {args.case} ({label})' if label else ''}: valid; "
                    f"{cost or 'no cost estimate from ' + args.method}")
        return 0
    if args.resume and not (args.out or label):
        raise scenes.InputError("--resume: needs --out, the folder of the run to continue")
    if label is not None:
        folder = Path(args.out or RESULTS / f"{scene.name}-compare") / args.method / label
        run_dir = folder if args.resume else records.new_run_dir(folder, RESULTS, "")
    else:
        run_dir = Path(args.out) if args.resume else records.new_run_dir(args.out, RESULTS, f"{scene.name}-{args.method}")
    record, _ = studies.run_method(scene, args.method, run_dir, args.np, resume=args.resume)
    studies.say(f"summary: {run_dir / 'summary.json'}")
    return EXIT[record.status]


def cmd_compare(args) -> int:
    scene = xcheck.load(args.scene, args.set)
    studies.check_all([(scene, scene["compare.methods"])])
    if args.resume:
        if not args.out:
            raise scenes.InputError("--resume: needs --out, the folder of the comparison to finish")
        run_dir = Path(args.out)
        run_dir.mkdir(parents=True, exist_ok=True)
    else:
        run_dir = records.new_run_dir(args.out, RESULTS, f"{scene.name}-compare")
    summary = studies.compare(scene, run_dir, args.np, resume=args.resume)
    studies.say(f"report: {run_dir / 'report.html'}")
    return EXIT[summary["status"]]


def cmd_bench(args) -> int:
    scene = xcheck.load(args.scene, args.set)
    studies.check_all([(level, [method]) for method, _, level, _ in studies.bench_runs(scene)])
    run_dir = records.new_run_dir(args.out, RESULTS, f"{scene.name}-bench")
    summary = studies.bench(scene, run_dir, args.np)
    studies.say(f"bench: {run_dir / 'bench.html'}")
    return EXIT[summary["status"]]


def cmd_stability(args) -> int:
    scene = xcheck.load(args.scene, args.set)
    studies.check_all([(level, [method]) for method, _, _, _, level in studies.stability_runs(scene)])
    run_dir = records.new_run_dir(args.out, RESULTS, f"{scene.name}-stability")
    summary = studies.stability(scene, run_dir, args.np)
    studies.say(f"stability: {run_dir / 'stability.html'}")
    return EXIT[summary["status"]]


def cmd_calibrate(args) -> int:
    studies.calibrate_walls(records.new_run_dir(args.out, RESULTS, "wall-calibration"), args.np, args.density_filter)
    return 0


def cmd_calibrate_bodies(args) -> int:
    studies.calibrate_bodies(records.new_run_dir(args.out, RESULTS, "body-calibration"), args.np, args.density_filter)
    return 0


def cmd_throughput(args) -> int:
    loaded = [xcheck.load(path, args.set) for path in args.scenes]
    studies.check_all([(scene, ["sph"]) for scene in loaded])
    studies.throughput(loaded, records.new_run_dir(args.out, RESULTS, "throughput"), args.ranks, args.steps)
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

    methods = ", ".join(f"{m} ({'; '.join(sorted(set(e.labels.values())))})" for m, e in xcheck.ENGINES.items())
    run = scene_command("run", cmd_run, "run one method")
    run.add_argument("--method", choices=tuple(xcheck.ENGINES), required=True, help=f"the engine: {methods}")
    run.add_argument("--plan", action="store_true", help="validate the scene (or --case K) and print what the run "
                     "would cost (atoms, steps, core-hours), without running it")
    run.add_argument("--resume", action="store_true", help="with --out: continue the unfinished run found there "
                     "from its checkpoint (a migration run), or read back a finished one")
    run.add_argument("--case", type=int, help="only case K (0-based) of a scene made of cases (a lift line's "
                     "positions), into OUT/METHOD/<case> where `compare --resume --out OUT` reads it")
    scene_command("compare", cmd_compare, "run the scene's compare.methods and write the comparison report").add_argument(
        "--resume", action="store_true", help="with --out: keep the finished cases found there, run the rest, report")
    scene_command("bench", cmd_bench, "error versus wall time at several resolutions of each method")
    scene_command("stability", cmd_stability, "stability sweep of each method that has one (SPH: time step and "
                  "sound speed; overset: the six-DoF coupling)")
    filters = scenes.SCHEMA["sph.density_filter"].options
    for name, func, help_text in (
            ("calibrate-walls", cmd_calibrate, "measure the SPH wall offset (writes sph_case/wall_offset.json)"),
            ("calibrate-bodies", cmd_calibrate_bodies, "measure the SPH body's effective size (Stokes drag of a "
             "held sphere in a periodic cube; writes sph_case/body_offset.json)")):
        cal = sub.add_parser(name, help=help_text)
        cal.add_argument("--np", type=int, default=1)
        cal.add_argument("--out")
        cal.add_argument("--density-filter", choices=filters, default="none",
                         help="measure under this sph.density_filter: the table goes to OUT only, each point "
                              "next to the shipped (unfiltered) one's")
        cal.set_defaults(func=func)
    speed = sub.add_parser("throughput", help="SPH atom-steps per second of each scene on 1 and 2 ranks, and "
                           "the fraction of listed pairs inside the kernel")
    speed.add_argument("scenes", nargs="+")
    speed.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    speed.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    speed.add_argument("--steps", type=int, default=500)
    speed.add_argument("--out")
    speed.set_defaults(func=cmd_throughput)
    sub.add_parser("schema", help="print the scene keys as a Markdown table").set_defaults(func=cmd_schema)
    return top


def _terminate(signum, frame):
    raise KeyboardInterrupt           # a killed run (SIGTERM, e.g. a batch system) is an interrupted one


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    args = parser().parse_args(argv)
    if getattr(args, "np", 1) < 1:
        studies.say(f"--np = {args.np}: allowed: >= 1")
        return 2
    try:
        return args.func(args)
    except (scenes.InputError, records.RunDirError) as error:
        for line in str(error).splitlines():
            studies.say(f"error: {line}")
        return 2
    except KeyboardInterrupt:
        studies.say("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
