"""Bench: error against the duct series versus wall time, several resolutions of each method;
and the SPH stability sweep over time step and sound speed.

The levels are data (`levels()`): SPH refines spacing and kernel cutoff together (h/dx fixed,
so the same wall calibration applies); OpenFOAM refines the cells across. One invocation runs
them all, then writes bench.csv, bench.png (log-log) and bench.html with the observed order of
convergence of each method (least-squares slope of log error against log resolution length).
"""
from __future__ import annotations

import csv
import html
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from comparison.report import LABELS, ROTATION_LABELS, worst  # noqa: E402
from xcheck import record as records  # noqa: E402


def levels(scene) -> list[tuple[str, str, object, float]]:
    """(method, label, scene of that level, resolution length [m]) for every bench run.

    Couette scenes refine each mesh method at the particle (snappyHexMesh surface level; the
    resolution length is the surface cell) and SPH as for a duct."""
    out = []
    for factor in scene["bench.sph_refinements"]:
        level = scene.with_values({"sph.spacing": scene.spacing * factor,
                                   "sph.smoothing_length": scene.h * factor})
        out.append(("sph", f"dx{level.spacing * 1e6:.3g}um", level, level.spacing))
    if scene.couette:
        for method in ("foam", "overset"):
            cell = scene["channel.height"] / scene[f"{method}.cells_across"]
            for surface in scene[f"bench.{method}_surface_levels"]:
                level = scene.with_values({f"{method}.surface_level": int(surface)})
                out.append((method, f"level{int(surface)}", level, cell / 2 ** int(surface)))
    else:
        for cells in scene["bench.foam_cells_across"]:
            level = scene.with_values({"foam.cells_across": int(cells)})
            out.append(("foam", f"n{int(cells)}", level,
                        min(scene["channel.width"], scene["channel.height"]) / cells))
    return [entry for entry in out if entry[0] in scene["compare.methods"]]


def observed_order(lengths, errors) -> float:
    """Slope of log(error) against log(resolution length); NaN with fewer than two points."""
    good = [(l, e) for l, e in zip(lengths, errors) if e and e > 0]
    if len(good) < 2:
        return float("nan")
    x, y = np.log([g[0] for g in good]), np.log([g[1] for g in good])
    return float(np.polyfit(x, y, 1)[0])


def grid_convergence(lengths, values, formal_order: float = 2.0) -> dict:
    """Observed order and fine-level grid-convergence index of a quantity (Celik et al. 2008).

    Three or more resolutions (the three finest are used, any ratios): the observed order, safety
    factor 1.25; NaN where they do not converge monotonically. Two resolutions: the formal order
    is assumed and Roache's safety factor 3 applies."""
    pairs = sorted(zip(lengths, values))
    if len(pairs) == 2:
        (h1, f1), (h2, f2) = pairs
        r = h2 / h1
        return {"order": formal_order, "gci": float(3.0 * abs((f2 - f1) / f1) / (r**formal_order - 1)),
                "extrapolated": float((r**formal_order * f1 - f2) / (r**formal_order - 1)), "monotone": True,
                "levels": 2}
    (h1, f1), (h2, f2), (h3, f3) = pairs[:3]
    r21, r32 = h2 / h1, h3 / h2
    e21, e32 = f2 - f1, f3 - f2
    if e21 == 0 or e32 / e21 <= 0:
        return {"order": float("nan"), "gci": float("nan"), "extrapolated": float("nan"), "monotone": False,
                "levels": 3}
    p = 1.0
    for _ in range(100):        # fixed point of p = |ln|e32/e21| + ln((r21^p - 1)/(r32^p - 1))| / ln r21
        p = abs(np.log(abs(e32 / e21)) + np.log((r21**p - 1) / (r32**p - 1))) / np.log(r21)
    extrapolated = (r21**p * f1 - f2) / (r21**p - 1)
    return {"order": float(p), "gci": float(1.25 * abs(e21 / f1) / (r21**p - 1)),
            "extrapolated": float(extrapolated), "monotone": True, "levels": 3}


def run(scene, run_dir: Path, np_ranks: int, run_method) -> dict:
    """Duct: L2 error against the series; Couette: the period error against Jeffery."""
    rows = []
    for method, label, level, length in levels(scene):
        record, _ = run_method(level, method, run_dir / f"{method}-{label}", np_ranks)
        row = {"method": method, "level": label, "resolution_m": length, "status": record.status}
        if scene.couette:
            period_error = record.errors.get("period")
            row.update(period_s=record.diagnostics.get("period_s"),
                       error=abs(period_error) if period_error is not None else None)
        else:
            row.update(error=record.errors.get("l2"), max_error=record.errors.get("max"))
        row.update(wall_time_s=record.wall_time_s, size=record.counts.get("atoms", record.counts.get("cells")))
        rows.append(row)
        if record.status == "interrupted":
            break
    ok = [r for r in rows if r["status"] == "ok" and r["error"] is not None]
    # Jeffery is not the confined limit, so an order of |period - Jeffery| would mean nothing:
    # a Couette bench judges convergence by the periods themselves (period_convergence below)
    orders = {} if scene.couette else {
        m: observed_order([r["resolution_m"] for r in ok if r["method"] == m],
                          [r["error"] for r in ok if r["method"] == m]) for m in ("sph", "foam")}
    with open(run_dir / "bench.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    _plot(run_dir / "bench.png", scene, rows, orders)
    summary = {"command": "bench", "status": worst([r["status"] for r in rows]), "scene": scene.summary(),
               "rows": rows, "observed_order": orders,
               "files": {"table": "bench.csv", "plot": "bench.png", "report": "bench.html"}}
    summary["period_convergence"] = {}
    for method in ("sph", "foam", "overset"):
        periods = [(r["resolution_m"], r["period_s"]) for r in ok if r["method"] == method and r.get("period_s")]
        if len(periods) >= 2:
            summary["period_convergence"][method] = grid_convergence(*zip(*periods))
    _html(run_dir / "bench.html", scene, summary)
    records.write_summary(run_dir, summary)
    return summary


def _plot(path: Path, scene, rows, orders) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for method, marker in (("sph", "o-"), ("foam", "s-"), ("overset", "^-")):
        ok = [r for r in rows if r["method"] == method and r["status"] == "ok" and r["error"]]
        if ok:
            order = f" (order {orders[method]:.2f})" if method in orders else ""
            ax.loglog([r["wall_time_s"] for r in ok], [r["error"] for r in ok], marker,
                      label=f"{(ROTATION_LABELS if scene.couette else LABELS)[method]}{order}")
            for r in ok:
                ax.annotate(r["level"], (r["wall_time_s"], r["error"]), fontsize=7,
                            textcoords="offset points", xytext=(4, 4))
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("|period / Jeffery - 1|" if scene.couette else "relative L2 error vs duct series")
    ax.set_title(f"{scene.name}: error versus run time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _html(path: Path, scene, summary) -> None:
    rows = summary["rows"]
    header = "".join(f"<th>{k}</th>" for k in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in r.values()) + "</tr>" for r in rows)
    measure = "|period / Jeffery - 1|" if scene.couette else "relative L2 error against the duct series"
    order_text = ", ".join(f"{LABELS[m]} {o:.2f}" for m, o in summary["observed_order"].items() if o == o)
    text = f"<p>Error: {measure}." + (f" Observed order of that error: {order_text}." if order_text else "") + "</p>"
    for method, gci in summary.get("period_convergence", {}).items():
        name = ROTATION_LABELS[method]
        how = "observed" if gci["levels"] == 3 else "assumed (two levels, safety factor 3)"
        text += (f"<p>{name} period: order {gci['order']:.2f} {how}, grid-convergence index {gci['gci']:.2%} "
                 f"on the finest level, extrapolated period {gci['extrapolated'] * 1e6:.1f} us (Jeffery "
                 f"{scene.jeffery_period * 1e6:.1f} us)</p>" if gci["monotone"]
                 else f"<p>{name} period: not monotone over the levels, no GCI.</p>")
    path.write_text(f"""<!doctype html><html><head><meta charset="utf-8"><title>xcheck bench</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:3px 8px}}</style></head><body>
<h1>xcheck bench: {html.escape(scene.name)}</h1>{text}
<table><tr>{header}</tr>{body}</table><p><img src="bench.png" alt="error versus wall time"></p></body></html>
""")


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


SWEEPS = {  # method: (column key, its list in the scene), (row key, its list)
    "sph": (("sph.dt_factor", "stability.dt_factors"), ("sph.sound_speed_factor", "stability.sound_speed_factors")),
    "overset": (("overset.relaxation", "stability.overset_relaxations"),
                ("overset.density_ratio", "stability.overset_density_ratios")),
}


def stability_levels(scene) -> list[tuple[str, float, float, object]]:
    """(method, column value, row value, scene) for every run of the stability sweep: SPH over
    time step and sound speed; on a Couette scene whose compare.methods has overset, also the
    overset body over acceleration relaxation and density ratio (a short stretch of the orbit)."""
    fixed = {"sph": {"sph.stress_test": True, "run.end_time": scene["stability.decay_times"] * scene.decay_time}}
    methods = ["sph"]
    if scene.couette and "overset" in scene["compare.methods"]:
        fixed["overset"] = {"run.end_time": scene["stability.overset_orbit_fraction"] * scene.jeffery_period}
        methods.append("overset")
    out = []
    for method in methods:
        (column, columns), (row, rows) = SWEEPS[method]
        out += [(method, x, y, scene.with_values({column: x, row: y, **fixed[method]}))
                for y in scene[rows] for x in scene[columns]]
    return out


def stability(scene, run_dir: Path, np_ranks: int, run_method) -> dict:
    """Run every setting of the sweep; mark each stable or unstable by its detected symptom."""
    rows = []
    for method, x, y, level in stability_levels(scene):
        (column, _), (row, _) = SWEEPS[method]
        record, _ = run_method(level, method, run_dir / f"{method}-{column.split('.')[1]}{x:g}-{row.split('.')[1]}{y:g}",
                               np_ranks)
        d = record.diagnostics
        error = record.errors.get("period" if scene.couette else "l2")
        rows.append({"method": method, "column": column, "x": x, "row": row, "y": y,
                     "dt_s": level.dt if method == "sph" else d.get("dt_s"),
                     "status": record.status, "symptom": record.message if record.status != "ok" else "",
                     "steps": d.get("steps", record.counts.get("steps")), "density_spread": d.get("density_spread"),
                     "lost_atoms": d.get("lost_atoms"), "spin_noise": d.get("spin_noise"),
                     "error": error if error == error else None, "wall_time_s": record.wall_time_s})
        if record.status == "interrupted":
            break
    with open(run_dir / "stability.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    _stability_html(run_dir / "stability.html", scene, rows)
    status = "interrupted" if rows[-1]["status"] == "interrupted" else \
        "failed" if any(r["status"] == "failed" for r in rows) else "ok"
    summary = {"command": "stability", "status": status, "scene": scene.summary(), "rows": rows,
               "files": {"table": "stability.csv", "report": "stability.html"}}
    records.write_summary(run_dir, summary)
    return summary


def _stability_table(rows) -> str:
    """One method's runs as a table: columns and rows are its two swept settings."""
    xs, ys = sorted({r["x"] for r in rows}), sorted({r["y"] for r in rows})
    cell = {(r["x"], r["y"]): r for r in rows}
    column, row = rows[0]["column"], rows[0]["row"]

    def text(r):
        if r is None:
            return "", "#fff"
        if r["status"] == "ok":
            measures = []
            if r["density_spread"] is not None:
                measures.append(f"spread {r['density_spread']:.2%}")
            if r["spin_noise"] is not None:
                measures.append(f"spin noise {r['spin_noise']:.3f} x shear rate")
            if r["error"] is not None:
                measures.append(f"error {r['error']:+.2%}")
            return f"stable ({', '.join(measures)})", "#dfd"
        return f"{r['status']}: {r['symptom']}", "#fdd"

    head = "".join(f"<th>{column} = {x:g}</th>" for x in xs)
    body = ""
    for y in ys:
        cells = "".join('<td style="background:{1}">{0}</td>'.format(*map(html.escape, text(cell.get((x, y)))))
                        for x in xs)
        body += f"<tr><th>{row} = {y:g}</th>{cells}</tr>"
    return f"<table><tr><th></th>{head}</tr>{body}</table>"


def _stability_html(path: Path, scene, rows) -> None:
    tables = ""
    if any(r["method"] == "sph" for r in rows):
        tables += f"""<h2>SPH: time step and sound speed</h2>
<p>Each run: {scene['stability.decay_times']:g} slowest decay times; a blow-up is detected by the deck's
fix halt (fluid density spread past 10% or a lost atom) or NaN in the thermo output. The time step is
a multiple of the stability limit min(0.125 h/c0, 2.5 nu/c0^2, 0.031 h^2/nu, 0.18 sqrt(h/g)); the sound
speed a multiple of the scene's largest velocity.</p>{_stability_table([r for r in rows if r['method'] == 'sph'])}"""
    if any(r["method"] == "overset" for r in rows):
        tables += f"""<h2>OpenFOAM overset: six-DoF coupling</h2>
<p>Each run: {scene['stability.overset_orbit_fraction']:g} Jeffery periods of a free body; divergence is
detected as a body spin above 10 x the shear rate, NaN, or a floating-point exception of the solver.
Spin noise: rms step-to-step scatter of the body's spin (white-noise estimate from second differences).</p>
{_stability_table([r for r in rows if r['method'] == 'overset'])}"""
    path.write_text(f"""<!doctype html><html><head><meta charset="utf-8"><title>xcheck stability</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:4px 8px;font-size:90%}}</style></head><body>
<h1>xcheck stability: {html.escape(scene.name)}</h1>{tables}</body></html>
""")
