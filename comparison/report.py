"""Method-comparison report: three-way errors on the common grid, plots, HTML and summary.json."""
from __future__ import annotations

import html
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from comparison import analytic, fields  # noqa: E402
from xcheck import record as records  # noqa: E402

SEVERITY = ("ok", "unstable", "failed", "interrupted")
LABELS = {"sph": "SPH (LAMMPS)", "foam": "OpenFOAM", "overset": "OpenFOAM overset (free)", "analytic": "duct series"}
ROTATION_LABELS = {**LABELS, "foam": "OpenFOAM quasi-static"}


def worst(statuses) -> str:
    return max(statuses, key=SEVERITY.index)


def comparisons(scene, grid, reference, results) -> dict:
    """Errors of each method against the series and of SPH against OpenFOAM, with pass marks."""
    out = {}
    tolerance = {"sph": scene["compare.sph_tolerance"], "foam": scene["compare.foam_tolerance"]}
    for method, (record, field) in results.items():
        if field is not None:
            out[f"{method}_vs_analytic"] = {**fields.errors(field, reference), "tolerance": tolerance[method]}
    if all(results.get(m, (None, None))[1] is not None for m in ("sph", "foam")):
        out["sph_vs_foam"] = {**fields.errors(results["sph"][1], results["foam"][1]),
                              "tolerance": tolerance["sph"]}
    for entry in out.values():
        entry["pass"] = bool(entry["l2"] <= entry["tolerance"])
    return out


def _profiles_plot(path: Path, scene, grid, reference, results) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    iy, iz = (grid.y.size - 1) // 2, (grid.z.size - 1) // 2
    um = 1e6
    for ax, coord, cut, label in ((axes[0], grid.y, lambda f: f[:, iz], "y [um] (at z = H/2)"),
                                  (axes[1], grid.z, lambda f: f[iy, :], "z [um] (at y = W/2)")):
        ax.plot(coord * um, cut(reference), "k-", lw=1.5, label=LABELS["analytic"])
        for method, style in (("foam", "s"), ("sph", "o")):
            field = results.get(method, (None, None))[1]
            if field is not None:
                ax.plot(coord * um, cut(field), style, ms=3.5, mfc="none", label=LABELS[method])
        ax.set_xlabel(label)
        ax.set_ylabel("u [m/s]")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"{scene.name}: velocity profiles through the duct centre")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _error_maps_plot(path: Path, scene, grid, reference, results) -> list[str]:
    pairs = []
    for method in ("sph", "foam"):
        if results.get(method, (None, None))[1] is not None:
            pairs.append((f"{LABELS[method]} - series", results[method][1] - reference))
    if len(pairs) == 2:
        pairs.append(("SPH - OpenFOAM", results["sph"][1] - results["foam"][1]))
    if not pairs:
        return []
    scale = np.max(np.abs(reference))
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.6 * len(pairs), 3.2), squeeze=False)
    extent = [0, grid.y[-1] * 1e6, 0, grid.z[-1] * 1e6]
    for ax, (title, diff) in zip(axes[0], pairs):
        limit = max(np.max(np.abs(diff)) / scale, 1e-6)
        image = ax.imshow(diff.T / scale, origin="lower", extent=extent, cmap="RdBu_r", vmin=-limit, vmax=limit)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("y [um]")
        ax.set_ylabel("z [um]")
        fig.colorbar(image, ax=ax, shrink=0.8, label="/ u_max")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [title for title, _ in pairs]


def _row(cells, tag="td") -> str:
    return "<tr>" + "".join(f"<{tag}>{html.escape(str(c))}</{tag}>" for c in cells) + "</tr>"


def _pct(value) -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.3%}"


def _html(scene, summary: dict, images: list[str]) -> str:
    d = scene.summary()["derived"]
    head = (f"<h1>xcheck: {html.escape(scene.name)}</h1>"
            f"<p>Duct {scene['channel.width'] * 1e6:g} x {scene['channel.height'] * 1e6:g} um, "
            f"target Re = {d['reynolds']:.4g}, body force {d['body_force']:.4g} m/s<sup>2</sup>, "
            f"analytic mean velocity {d['u_mean']:.4g} m/s, centreline {d['u_max']:.4g} m/s. "
            f"Status: <b>{summary['status']}</b>.</p>")
    rows = [_row(["comparison", "L2 error", "max error", "centreline", "tolerance (L2)", "pass"], "th")]
    for name, entry in summary["comparison"].items():
        rows.append(_row([name.replace("_", " "), _pct(entry["l2"]), _pct(entry["max"]),
                          f"{entry['centreline']:+.3%}", _pct(entry["tolerance"]),
                          "yes" if entry["pass"] else "NO"]))
    runs = [_row(["method", "status", "wall time [s]", "ranks", "size", "steps", "Re reached", "notes"], "th")]
    for method, rec in summary["methods"].items():
        diag, counts = rec["diagnostics"], rec["counts"]
        size = (f"{counts.get('atoms', 0)} atoms ({counts.get('fluid_atoms', 0)} fluid)" if method == "sph"
                else f"{counts.get('cells', 0)} cells ({counts.get('cells_y')} x {counts.get('cells_z')})")
        notes = rec["message"]
        if method == "sph" and "density_spread" in diag:
            notes += (f" density spread {diag['density_spread']:.2e}, lost atoms {diag['lost_atoms']}, "
                      f"wall offset {diag['wall_offset_m'] * 1e6:.3f} um, steady {diag['steady']}")
        if method == "foam" and "final_residual" in diag:
            notes += f" final Ux residual {diag['final_residual']:.1e}, steady {diag['steady']}"
        re_reached = diag.get("reynolds_reached")
        runs.append(_row([LABELS[method], rec["status"], f"{rec['wall_time_s']:.1f}", rec["ranks"], size,
                          diag.get("steps", ""), f"{re_reached:.4g}" if re_reached else "", notes.strip()]))
    pictures = "".join(f'<p><img src="{name}" alt="{name}"></p>' for name in images)
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>xcheck {html.escape(scene.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}th{{background:#eee}}</style></head><body>
{head}
<h2>Errors on the common grid ({summary['grid']['points'][0]} x {summary['grid']['points'][1]} points, walls included)</h2>
<p>Relative L2 = ||u - u_ref|| / ||u_ref|| over the grid; max = max|u - u_ref| / max|u_ref|;
centreline = u(centre)/u_ref(centre) - 1. SPH against OpenFOAM uses OpenFOAM as u_ref.</p>
<table>{''.join(rows)}</table>
<h2>Runs</h2><table>{''.join(runs)}</table>
{pictures}
<p>Fields on the common grid: <code>fields.vtr</code> (ParaView). Machine-readable: <code>summary.json</code>.</p>
</body></html>
"""


def write(scene, results: dict, run_dir: Path) -> dict:
    """results: {method: (RunRecord, common-grid field or rotation curve, or None)}.
    Writes report.html and summary.json."""
    if scene.couette:
        return write_rotation(scene, results, run_dir)
    grid = fields.common_grid(scene)
    reference = fields.analytic_field(scene, grid)
    summary = {"command": "compare", "status": worst([r.status for r, _ in results.values()]),
               "scene": scene.summary(), "grid": {"points": list(grid.shape), "step_m": float(grid.y[1] - grid.y[0])},
               "methods": {m: r.to_dict() for m, (r, _) in results.items()},
               "comparison": comparisons(scene, grid, reference, results)}
    summary["pass"] = bool(summary["status"] == "ok" and len(summary["comparison"]) == 3
                           and all(c["pass"] for c in summary["comparison"].values()))
    _profiles_plot(run_dir / "profiles.png", scene, grid, reference, results)
    images = ["profiles.png"]
    if _error_maps_plot(run_dir / "error_maps.png", scene, grid, reference, results):
        images.append("error_maps.png")
    vtk = {"u_analytic": reference}
    vtk.update({f"u_{m}": f for m, (_, f) in results.items() if f is not None})
    fields.write_vtk(run_dir / "fields.vtr", grid, vtk)
    summary["files"] = {"report": "report.html", "fields_vtk": "fields.vtr", "plots": images}
    (run_dir / "report.html").write_text(_html(scene, summary, images))
    records.write_summary(run_dir, summary)
    return summary


def write_rotation(scene, results: dict, run_dir: Path) -> dict:
    """Periods and |dphi/dt|(phi) of each method, aligned on the orientation angle, against Jeffery
    and against the quasi-static mesh reference (a free particle's binned curve interpolated at
    the quasi-static angles)."""
    curves = {m: c for m, (_, c) in results.items() if c is not None}
    comparison = {}
    for method, curve in curves.items():
        comparison[f"{method}_vs_jeffery"] = {"period_s": curve["period_s"], "reference_s": scene.jeffery_period,
                                              "period": curve["period_s"] / scene.jeffery_period - 1}
    for method in ("sph", "overset"):
        if {method, "foam"} <= set(curves):
            free, foam = curves[method], curves["foam"]
            at = np.interp(foam["phi"], free["phi"], free["rate"], period=np.pi)
            comparison[f"{method}_vs_foam"] = {
                "period_s": free["period_s"], "reference_s": foam["period_s"],
                "period": free["period_s"] / foam["period_s"] - 1,
                "rate_l2": float(np.sqrt(np.mean((at - foam["rate"]) ** 2) / np.mean(foam["rate"] ** 2)))}
    summary = {"command": "compare", "status": worst([r.status for r, _ in results.values()]),
               "scene": scene.summary(), "methods": {m: r.to_dict() for m, (r, _) in results.items()},
               "comparison": comparison}
    gamma, lam = scene["flow.shear_rate"], scene.aspect_ratio
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    fine = np.linspace(0, np.pi, 200)
    ax.plot(np.degrees(fine), np.abs(analytic.jeffery_rate(fine, lam, gamma)) / gamma, "k-", label="Jeffery")
    for method, style in (("foam", "s-"), ("sph", "o"), ("overset", "^")):
        if method in curves:
            c = curves[method]
            ax.plot(np.degrees(c["phi"]), c["rate"] / gamma, style, ms=4, mfc="none", label=ROTATION_LABELS[method])
    ax.set_xlabel("phi mod 180 [deg]")
    ax.set_ylabel("|dphi/dt| / shear rate")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"{scene.name}: lambda = {lam:g}", fontsize=10)
    fig.tight_layout()
    fig.savefig(run_dir / "rotation.png", dpi=110)
    plt.close(fig)
    rows = [_row(["comparison", "period [us]", "reference [us]", "difference", "rate L2"], "th")]
    for name, c in comparison.items():
        rows.append(_row([name.replace("_", " "), f"{c['period_s'] * 1e6:.1f}", f"{c['reference_s'] * 1e6:.1f}",
                          f"{c['period']:+.2%}", _pct(c.get("rate_l2"))]))
    runs = [_row(["method", "status", "wall time [s]", "ranks", "size", "notes"], "th")]
    for method, (rec, _) in results.items():
        runs.append(_row([ROTATION_LABELS[method], rec.status, f"{rec.wall_time_s:.1f}", rec.ranks,
                          _rotation_size(method, rec), rec.message]))
    (run_dir / "report.html").write_text(f"""<!doctype html><html><head><meta charset="utf-8">
<title>xcheck {html.escape(scene.name)}</title><style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}</style></head><body>
<h1>xcheck: {html.escape(scene.name)}</h1>
<p>Spheroid lambda = {lam:g} in plane Couette flow, shear rate {gamma:g} 1/s, 2a/H =
{2 * scene['particle.semi_axes'][0] / scene['channel.height']:.3g}, Re_p = {scene.reynolds:.3g}.
Status: <b>{summary['status']}</b>.</p>
<table>{''.join(rows)}</table><h2>Runs</h2><table>{''.join(runs)}</table>
<p><img src="rotation.png" alt="rotation rate against orientation"></p>
<p>Each method's own folder holds its rotation.csv and rotation.png; machine-readable: summary.json.</p>
</body></html>
""")
    summary["files"] = {"report": "report.html", "plot": "rotation.png"}
    records.write_summary(run_dir, summary)
    return summary


def _rotation_size(method: str, rec) -> str:
    if method == "sph":
        return f"{rec.counts.get('atoms')} atoms, body {rec.counts.get('body_atoms')}"
    if method == "overset":
        return (f"{rec.counts.get('cells')} cells ({rec.counts.get('component_cells')} in the component), "
                f"{rec.counts.get('steps')} steps, density ratio {rec.diagnostics.get('density_ratio')}")
    return f"{rec.counts.get('orientations')} orientations, up to {rec.counts.get('cells')} cells"
