"""Bench and stability tables: error against wall time over resolution levels of each method
(observed order, grid-convergence index), and the stability sweep's verdicts; CSV, plot, HTML.

The studies that run the levels live in xcheck.studies; the scenario says what the error is
(`error_name`, `bench_row`) and how convergence is judged (`bench_convergence`).
"""
from __future__ import annotations

import csv
import html
from pathlib import Path

import numpy as np

from comparison.report import page, pyplot
from core import record as records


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
    factor 1.25; NaN where they do not converge monotonically (`why`: oscillating, or the change
    grew on refinement). Two resolutions: the formal order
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
    # not converging monotonically: the changes alternate in sign, or the finer one is not smaller
    # (Celik's |ln|e32/e21|| would still give a positive order for a sequence moving away)
    if e21 == 0 or e32 / e21 <= 0 or abs(e21) >= abs(e32):
        return {"order": float("nan"), "gci": float("nan"), "extrapolated": float("nan"), "monotone": False,
                "levels": 3, "why": "oscillating" if e21 == 0 or e32 / e21 <= 0 else "the change grew on refinement"}
    p = 1.0
    for _ in range(100):        # fixed point of p = |ln|e32/e21| + ln((r21^p - 1)/(r32^p - 1))| / ln r21
        p = abs(np.log(abs(e32 / e21)) + np.log((r21**p - 1) / (r32**p - 1))) / np.log(r21)
    extrapolated = (r21**p * f1 - f2) / (r21**p - 1)
    return {"order": float(p), "gci": float(1.25 * abs(e21 / f1) / (r21**p - 1)),
            "extrapolated": float(extrapolated), "monotone": True, "levels": 3}


def write_bench(scene, rows: list[dict], labels: dict, run_dir: Path) -> dict:
    """bench.csv, bench.png (error against wall time, log-log), bench.html; returns the summary."""
    convergence = scene.bench_convergence([r for r in rows if r["status"] == "ok"])   # may fill in errors
    ok = [r for r in rows if r["status"] == "ok" and r["error"] is not None]
    write_csv(run_dir / "bench.csv", rows)
    _plot(run_dir / "bench.png", scene, ok, labels, convergence.get("observed_order", {}))
    summary = {"command": "bench", "status": records.worst([r["status"] for r in rows]), "scene": scene.summary(),
               "rows": rows, **convergence, "files": {"table": "bench.csv", "plot": "bench.png", "report": "bench.html"}}
    header = "".join(f"<th>{k}</th>" for k in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in r.values()) + "</tr>" for r in rows)
    (run_dir / "bench.html").write_text(page(f"xcheck bench: {scene.name}", scene.bench_text(convergence, labels)
                                             + f"<table><tr>{header}</tr>{body}</table>"
                                             '<p><img src="bench.png" alt="error versus wall time"></p>'))
    records.write_summary(run_dir, summary)
    return summary


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        writer.writeheader()
        writer.writerows(rows)


def _plot(path: Path, scene, ok: list[dict], labels: dict, orders: dict) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for method, marker in zip(dict.fromkeys(r["method"] for r in ok), ("o-", "s-", "^-", "d-", "v-")):
        mine = [r for r in ok if r["method"] == method and r["error"]]
        order = f" (order {orders[method]:.2f})" if method in orders else ""
        ax.loglog([r["wall_time_s"] for r in mine], [r["error"] for r in mine], marker, label=f"{labels[method]}{order}")
        for r in mine:
            ax.annotate(r["level"], (r["wall_time_s"], r["error"]), fontsize=7, textcoords="offset points", xytext=(4, 4))
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel(scene.error_name)
    ax.set_title(f"{scene.name}: error versus run time")
    ax.grid(True, which="both", alpha=0.3)
    if ok:
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def write_stability(scene, rows: list[dict], labels: dict, notes: dict, run_dir: Path) -> dict:
    """stability.csv and stability.html (one table per method: its two swept settings)."""
    write_csv(run_dir / "stability.csv", rows)
    tables = "".join(f"<h2>{html.escape(labels[m])}</h2><p>{notes.get(m, '')}</p>"
                     + _stability_table([r for r in rows if r["method"] == m])
                     for m in dict.fromkeys(r["method"] for r in rows))
    (run_dir / "stability.html").write_text(page(f"xcheck stability: {scene.name}", tables))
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
