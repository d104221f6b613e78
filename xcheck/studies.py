"""Studies: one run, a comparison, a bench, a stability sweep, the SPH wall calibration.

Each asks the scene's scenario (what to judge, how to report) and the engines (what they can
run, their levels and sweeps); none of them knows a scenario kind or an engine by name, except
the wall calibration, which is the SPH engine's own calibration on a problem with an exact
answer. Every run's scene is checked before the first engine starts.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from comparison import bench as tables
from comparison import fields
from core import engine, record as records, scene as scenes
from core.engine import ENGINES


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def labels(scene, methods) -> dict[str, str]:
    return {m: ENGINES[m].label(scene) for m in methods}


def run_method(scene, method: str, run_dir: Path, np_ranks: int = 1, resume: bool = False):
    """One engine run, judged by the scene's scenario; writes run_dir/summary.json.

    Returns (record, result): the scenario's judged result (a common-grid field, a rotation
    curve), or None for a run that did not finish. A scene made of cases (the positions of a
    lift line) runs each in its own folder and returns a combined record and the list of the
    cases' results; with `resume`, a case whose folder already holds a finished run is read back,
    not rerun (a line spread over cluster jobs, then reported by one command).
    """
    run_dir = Path(run_dir).resolve()           # engines run their commands inside their folders
    eng = ENGINES[method]
    if resume and not scene.cases():
        done = finished(run_dir, scene, eng)
        if done:
            say(f"{method}: {run_dir.name} already finished, read back from {run_dir}")
            return done
    run_dir.mkdir(parents=True, exist_ok=True)
    if scene.cases():
        return _run_cases(scene, method, run_dir, np_ranks, resume)
    continuing = resume and eng.resumes(scene, run_dir)
    # the settings a killed run was started with, for a later --resume to check
    records.write_summary(run_dir, {"command": "run", "method": method, "status": "running", "scene": scene.summary()})
    if continuing:
        record, raw = eng.run(scene, run_dir, np_ranks, say=say, resume=True)
    else:
        record, raw = eng.run(scene, run_dir, np_ranks, say=say)
    result = None
    if raw is not None:
        result, line = scene.judge(record, raw, run_dir, eng.label(scene))
        say(f"{method}: {record.status}, {line}, wall time {record.wall_time_s:.1f} s")
    else:
        say(f"{method}: {record.status}: {record.message}")
    summary = {"command": "run", "method": method, "status": record.status, "scene": scene.summary(),
               "record": record.to_dict()}
    if isinstance(result, dict):
        summary["result"] = result              # small judged results (a case's) are read back by resume
    records.write_summary(run_dir, summary)
    return record, result


STUDY_SECTIONS = ("compare", "bench", "stability")     # settings of studies, not of one run


def finished(run_dir: Path, scene, eng):
    """(record, result) of a finished run of this scene in run_dir, or None where there is none.
    A folder run with other settings is refused (resume never mixes scenes), but for a longer
    run.end_time where the engine resumes from a checkpoint: that run goes on. One whose run did
    not finish is left to continue where its engine resumes from a checkpoint, else moved
    aside, logs kept, for the rerun."""
    path = Path(run_dir) / "summary.json"
    if not Path(run_dir).exists():
        return None
    summary = json.loads(path.read_text()) if path.exists() else {}
    done = summary.get("status") == "ok" and "result" in summary
    # only a run that was stopped from outside continues; one that blew up or failed is rerun
    resumable = summary.get("status") in ("interrupted", "running", None) and eng.resumes(scene, run_dir)
    extended = False
    if (done or resumable) and "scene" in summary:
        stored, wanted = summary["scene"]["values"], json.loads(json.dumps(records.clean(scene.values)))
        # another engine's settings do not change this engine's run, nor a key added since at its default
        ignored = set(STUDY_SECTIONS) | {m for m in scenes.METHODS if m != eng.method}
        newer = {k for k in set(wanted) - set(stored) if wanted[k] == scenes.SCHEMA[k].default}
        changed = sorted(k for k in set(stored) | set(wanted) if stored.get(k) != wanted.get(k)
                         and k.split(".")[0] not in ignored and k not in newer)
        # a longer run.end_time goes on from the newest checkpoint (a run extended in place)
        ends = stored.get("run.end_time"), wanted.get("run.end_time")
        extended = (changed == ["run.end_time"] and all(isinstance(v, (int, float)) for v in ends)
                    and ends[1] > ends[0] and eng.resumes(scene, run_dir))
        if changed and not extended:
            raise records.RunDirError(f"--resume: {run_dir} was run with {changed[0]} = {stored.get(changed[0])!r}, "
                                      f"not {wanted.get(changed[0])!r}: choose another --out")
    if extended:         # its summary is kept beside the run that goes on, as the engines keep their logs
        kept = path.with_name(f"summary.part{1 + len(list(path.parent.glob('summary.part*.json')))}.json")
        path.rename(kept)
        say(f"resume: {run_dir} was run to run.end_time = {ends[0]:g} s (its summary now {kept.name}); "
            f"continuing from its checkpoint to {ends[1]:g} s")
        return None
    if done:
        return records.RunRecord(**summary["record"]), summary["result"]
    if resumable:
        say(f"resume: {run_dir} did not finish ({summary.get('status', 'no summary')}); continuing from its checkpoint")
        return None
    aside = Path(f"{run_dir}.unfinished-{time.strftime('%Y%m%d-%H%M%S')}")
    Path(run_dir).rename(aside)
    say(f"resume: {run_dir} did not finish ({summary.get('status', 'no summary')}); moved to {aside}, rerunning")
    return None


def _run_cases(scene, method: str, run_dir: Path, np_ranks: int, resume: bool):
    runs = []
    for k, (label, overrides) in enumerate(scene.cases()):
        folder, case = run_dir / label, scene.with_values(overrides)
        say(f"{method}: case {label} ({k + 1}/{len(scene.cases())})")
        runs.append(run_method(case, method, folder, np_ranks, resume))
        if runs[-1][0].status == "interrupted":
            break
    rec = records.RunRecord(method=method, ranks=np_ranks, status=records.worst([r.status for r, _ in runs]),
                            wall_time_s=sum(r.wall_time_s for r, _ in runs),
                            message="; ".join(f"{label}: {r.message}" for (label, _), (r, _) in zip(scene.cases(), runs)
                                              if r.message))
    sizes = [r.counts for r, _ in runs]
    rec.counts = {"cases": len(runs), **{k: max(c.get(k, 0) for c in sizes) for k in ("atoms", "fluid_atoms",
                                                                                     "body_atoms", "cells") if
                                         any(k in c for c in sizes)}}
    rec.diagnostics = {"wall_time_per_case_s": [r.wall_time_s for r, _ in runs]}
    results = [result for _, result in runs if result is not None]
    records.write_summary(run_dir, {"command": "run", "method": method, "status": rec.status, "scene": scene.summary(),
                                    "record": rec.to_dict(), "cases": [label for label, _ in scene.cases()],
                                    "results": results})
    return rec, results


def compare(scene, run_dir: Path, np_ranks: int = 1, resume: bool = False) -> dict:
    methods = scene["compare.methods"]
    results = {}
    for method in methods:
        results[method] = run_method(scene, method, run_dir / method, np_ranks, resume)
        if results[method][0].status == "interrupted":
            break
    return scene.report(results, labels(scene, results), run_dir)


def bench_runs(scene) -> list[tuple[str, str, object, float]]:
    """(method, run label, scene of that run, resolution length [m]) of every bench run: each level
    of each method, and each case of a bench scene made of cases (a lift line's positions)."""
    base = scene.bench_scene()
    cases = base.cases() or [("", {})]
    return [(method, label + (f"-{case}" if case else ""), base.with_values({**overrides, **values}), length)
            for method in scene["compare.methods"]
            for label, overrides, length in ENGINES[method].bench_levels(base)
            for case, values in cases]


def bench(scene, run_dir: Path, np_ranks: int = 1) -> dict:
    """Error against wall time at every level of every method of compare.methods."""
    rows = []
    for method, label, level, length in bench_runs(scene):
        record, _ = run_method(level, method, run_dir / f"{method}-{label}", np_ranks)
        rows.append({"method": method, "level": label, "resolution_m": length, "status": record.status,
                     **scene.bench_row(record), "wall_time_s": record.wall_time_s,
                     "size": record.counts.get("atoms", record.counts.get("cells"))})
        if record.status == "interrupted":
            break
    return tables.write_bench(scene, rows, labels(scene, scene["compare.methods"]), run_dir)


def stability_runs(scene) -> list[tuple[str, dict, float, float, object]]:
    """(method, sweep, column value, row value, scene) of every run of the methods' sweeps."""
    base = scene.bench_scene()
    base = base.with_values(base.cases()[0][1]) if base.cases() else base      # a lift line: its first bench position
    runs = []
    for method in scene["compare.methods"]:
        sweep = ENGINES[method].stability_sweep(base)
        if sweep:
            (column, xs), (row, ys) = sweep["column"], sweep["row"]
            runs += [(method, sweep, x, y, base.with_values({column: x, row: y, **sweep["fixed"]}))
                     for y in ys for x in xs]
    return runs


def stability(scene, run_dir: Path, np_ranks: int = 1) -> dict:
    """Every setting of each method's sweep, marked stable or by its detected symptom."""
    rows, notes = [], {}
    for method, sweep, x, y, level in stability_runs(scene):
        (column, _), (row, _) = sweep["column"], sweep["row"]
        notes[method] = sweep["note"]
        folder = f"{method}-{column.split('.')[1]}{x:g}-{row.split('.')[1]}{y:g}"
        record, _ = run_method(level, method, run_dir / folder, np_ranks)
        d = record.diagnostics
        error = record.errors.get(scene.stability_error)
        rows.append({"method": method, "column": column, "x": x, "row": row, "y": y, "dt_s": d.get("dt_s"),
                     "status": record.status, "symptom": record.message if record.status != "ok" else "",
                     "steps": d.get("steps", record.counts.get("steps")), "density_spread": d.get("density_spread"),
                     "lost_atoms": d.get("lost_atoms"), "spin_noise": d.get("spin_noise"),
                     "error": error if error == error else None, "wall_time_s": record.wall_time_s})
        if record.status == "interrupted":
            break
    return tables.write_stability(scene, rows, labels(scene, notes), notes, run_dir)


def check_all(scenes_and_methods) -> None:
    """Each scene, or each of its cases where it has them (a campaign's releases can differ in what
    an engine allows: on a symmetry line or off it)."""
    for scene, methods in scenes_and_methods:
        for one in [scene.with_values(overrides) for _, overrides in scene.cases()] or [scene]:
            engine.check(one, methods)


def throughput(scenes_, run_dir: Path, ranks=(1, 2), steps: int = 500) -> list[dict]:
    """SPH atom-steps per second of each scene on each rank count, and the neighbour skin's cost."""
    from sph_case import case as sph

    rows = []
    for scene in scenes_:
        for np_ranks in ranks:
            folder = run_dir / f"{scene.name}-np{np_ranks}"
            folder.mkdir(parents=True)
            row = sph.throughput(scene, folder, np_ranks, steps)
            rows.append(row)
            say(f"throughput {scene.name}, {np_ranks} rank(s): {row['atoms']} atoms, "
                f"{row['atom_steps_per_s'] / 1e6:.2f} M atom-steps/s, {row['inside_fraction']:.1%} of listed pairs "
                "inside the kernel")
    tables.write_csv(run_dir / "throughput.csv", rows)
    records.write_summary(run_dir, {"command": "throughput", "status": "ok", "rows": rows})
    return rows


# --- the SPH wall calibration: plane Poiseuille flow between stock walls ------------------------
CALIBRATION_RATIOS = (2.0, 3.0, 4.0)    # h/dx
CALIBRATION_H = 2e-6
SCALING_CHECK_H = 1.5e-6                # second h at h/dx = 3
GAP_IN_H = 5.0                          # plate gap in kernel cutoffs
CENTRE_VELOCITY = 1.0                   # m/s of the calibration flow


def calibration_scene(h: float, h_over_dx: float, density_filter: str = "none"):
    """Plates 5 h apart as a duct of aspect 100 (its series is plane Poiseuille there), stock walls;
    `density_filter` shows what a filter does to the walls (the shipped calibration is unfiltered)."""
    from core.scene import build

    gap, nu = GAP_IN_H * h, 1e-6
    return build({
        "channel.width": 100 * gap, "channel.height": gap, "channel.length": 3 * h,
        "flow.body_force": 8 * nu * CENTRE_VELOCITY / gap**2,
        "sph.smoothing_length": h, "sph.spacing": h / h_over_dx, "sph.density_filter": density_filter,
        "sph.wall_treatment": "none", "sph.viscosity_treatment": "none", "run.steady_tolerance": 2e-4,
    }, f"plates-h{h * 1e6:g}-r{h_over_dx:g}" + ("" if density_filter == "none" else f"-{density_filter}"))


def fit_offset(scene, samples) -> dict:
    """Effective wall offset (in m and in h) and viscosity ratio from the plates' velocities."""
    fit = fields.plane_poiseuille_fit(samples["points"][:, 1], samples["u"], scene["channel.height"],
                                      scene.body_force, scene.nu)
    return {**fit, "offset_over_h": fit["offset_m"] / scene["sph.smoothing_length"]}


def calibrate_walls(run_dir: Path, np_ranks: int = 1, density_filter: str = "none") -> dict:
    """Run the plate calibration at every ratio (and the h-scaling check); store the table. Under a
    density filter, the table goes to run_dir only, each point next to the shipped table's."""
    from sph_case import field, walls

    start = time.perf_counter()
    shipped = None if density_filter == "none" else {
        (p["h_m"], p["h_over_dx"]): p for p in json.loads(walls.TABLE.read_text())["points"]}
    points = []
    for h, ratio in [(CALIBRATION_H, r) for r in CALIBRATION_RATIOS] + [(SCALING_CHECK_H, 3.0)]:
        scene = calibration_scene(h, ratio, density_filter)
        folder = run_dir / scene.name
        folder.mkdir(parents=True)
        record, samples = field.run(scene, folder, np_ranks, say=say, plates=True)
        if record.status != "ok":
            raise walls.CalibrationError(f"calibration run {scene.name} {record.status}: {record.message}")
        fit = fit_offset(scene, samples)
        points.append({"h_m": h, "dx_over_h": 1 / ratio, "h_over_dx": ratio, **fit,
                       "wall_time_s": record.wall_time_s, "atoms": record.counts["atoms"],
                       "steps": record.diagnostics["steps"]})
        against = ""
        if shipped is not None:
            base = shipped[(h, ratio)]
            points[-1]["offset_change_over_h"] = fit["offset_over_h"] - base["offset_over_h"]
            points[-1]["viscosity_ratio_change"] = fit["viscosity_ratio"] / base["viscosity_ratio"] - 1
            against = (f" (unfiltered: {points[-1]['offset_change_over_h']:+.4f} h, "
                       f"{points[-1]['viscosity_ratio_change']:+.3%})")
        say(f"calibration h = {h * 1e6:g} um, h/dx = {ratio:g}: offset {fit['offset_m'] * 1e6:.4f} um "
            f"= {fit['offset_over_h']:.4f} h, viscosity ratio {fit['viscosity_ratio']:.4f}{against}")
    table = {"what": "effective no-slip plane of stock LAMMPS fixed-particle walls, outside the "
                     "mid-plane between fluid and wall layers (plane Poiseuille, parabola fit)",
             "command": "make calibrate  (xcheck calibrate-walls)",
             "date": time.strftime("%Y-%m-%d"), "gap_in_h": GAP_IN_H,
             "centre_velocity_m_s": CENTRE_VELOCITY, "points": points}
    return _store_calibration(run_dir, "calibrate-walls", table, walls.TABLE, density_filter, start)


def _store_calibration(run_dir: Path, command: str, table: dict, shipped: Path, density_filter: str,
                       start: float) -> dict:
    """The shipped table (unfiltered), or under a density filter a table in run_dir only."""
    from sph_case import walls

    if density_filter == "none":
        path = shipped
        walls.write_table(table, copy_to=run_dir / shipped.name, path=path)
    else:
        table.update(density_filter=density_filter, command=f"xcheck {command} --density-filter {density_filter}")
        path = run_dir / f"{shipped.stem}.{density_filter}.json"
        walls.write_table(table, path=path)
    records.write_summary(run_dir, {"command": command, "status": "ok", "table": table,
                                    "wall_time_s": time.perf_counter() - start})
    say(f"calibration table: {path}")
    return table


# --- the SPH body calibration: Stokes drag on a held lattice sphere in a periodic cube -----------
BODY_CALIBRATION_H = 2e-6
BODY_RATIOS = (3.0, 4.0)                            # h/dx (at 2 a small body leaks: no steady drag)
BODY_SIZES = (0.75, 1.0, 1.5, 2.0)    # radius / h (a 0.5 h sphere of 8 particles never settles)


def calibrate_bodies(run_dir: Path, np_ranks: int = 1, density_filter: str = "none") -> dict:
    """Effective radius of lattice spheres at every h/dx and radius/h; store the table. Under a
    density filter, the table goes to run_dir only, each point next to the shipped table's (a point
    whose drag does not settle is kept with its status)."""
    from sph_case import bodies, walls

    start = time.perf_counter()
    shipped = None if density_filter == "none" else {
        (p["h_over_dx"], p["radius_over_h"]): p for p in json.loads(walls.BODY_TABLE.read_text())["points"]}
    points = []
    for ratio in BODY_RATIOS:
        for size in BODY_SIZES:
            h, radius = BODY_CALIBRATION_H, size * BODY_CALIBRATION_H
            folder = run_dir / f"sphere-r{ratio:g}-a{size:g}h"
            folder.mkdir(parents=True)
            record, result = bodies.run_sphere_drag(folder, h, h / ratio, radius, np_ranks, say=lambda s: None,
                                                    density_filter=density_filter)
            records.write_summary(folder, {"command": "calibrate-bodies", "status": record.status,
                                           "record": record.to_dict(), "result": result})
            if record.status != "ok":
                if shipped is None:
                    raise walls.CalibrationError(f"body calibration {folder.name} {record.status}: {record.message}")
                points.append({"h_over_dx": ratio, "radius_over_h": size, "status": record.status,
                               "message": record.message})
                say(f"body calibration h/dx = {ratio:g}, a = {size:g} h: {record.status}: {record.message}")
                continue
            offset = result["effective_radius_m"] - radius
            points.append({"h_over_dx": ratio, "radius_over_h": size, "offset_over_h": offset / h,
                           "lattice_offset_over_h": (result["effective_radius_m"] - result["lattice_radius_m"]) / h,
                           **result, "wall_time_s": record.wall_time_s, "atoms": record.counts["atoms"],
                           "body_atoms": record.counts["body_atoms"], "steps": record.diagnostics["steps"]})
            against = ""
            if shipped is not None:
                change = result["effective_radius_m"] / shipped[(ratio, size)]["effective_radius_m"] - 1
                points[-1]["effective_radius_change"] = change
                against = f", {change:+.2%} against unfiltered"
            say(f"body calibration h/dx = {ratio:g}, a = {size:g} h: effective radius "
                f"{result['effective_radius_m'] / radius:.4f} a (offset {offset / h:+.4f} h; lattice "
                f"{result['lattice_radius_m'] / radius:.4f} a, offset from it "
                f"{points[-1]['lattice_offset_over_h']:+.4f} h{against}), drag balance {result['drag_balance']:.4f}, "
                f"{record.wall_time_s:.1f} s")
    table = {"what": "effective radius of a held sphere of lattice particles (sites within the nominal "
                     "radius): the radius of the simple cubic array of spheres with the same Stokes drag "
                     "(Sangani & Acrivos 1982), cell side max(4 a, 3 h)",
             "command": "make calibrate  (xcheck calibrate-bodies)", "date": time.strftime("%Y-%m-%d"),
             "h_m": BODY_CALIBRATION_H, "points": points}
    return _store_calibration(run_dir, "calibrate-bodies", table, walls.BODY_TABLE, density_filter, start)
