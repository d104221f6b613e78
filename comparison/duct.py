"""Scenario `duct`: steady body-force-driven flow through a straight rectangular duct.

Walls at y = 0, W and z = 0, H, periodic in x. The reference is the rectangular-duct series;
an engine returns the steady velocity field on its own points (SPH particles or cell centres),
which is resampled onto one common cross-section grid and judged by its relative L2 error.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from comparison import fields, report
from core import analytic, record as records
from core.scene import OPTIONAL, Scene, fraction, key

LAMINAR_RE_MAX = 2000.0     # duct flow stays laminar below about this Re_Dh
END_DECAY_TIMES = 40        # automatic run.end_time


class Duct(Scene, kind="duct"):
    doc = "body-force-driven duct, walls at y and z, periodic in x, no particle"
    observable = "field"
    walls = ("y", "z")
    keys = {
        "flow.reynolds": key("float", OPTIONAL, "duct: target Re = U_mean D_h / nu (give this or flow.body_force)",
                             (lambda v: 0 < v <= LAMINAR_RE_MAX, f"in (0, {LAMINAR_RE_MAX:g}] (laminar duct flow)")),
        "flow.body_force": key("float", OPTIONAL, "duct: driving acceleration g along x [m/s^2]", (lambda v: v > 0, "> 0")),
        "run.steady_tolerance": key("float", 1e-3, "duct: steady when the mean velocity changes by less than this "
                                    "fraction over one slowest viscous decay time", (lambda v: 0 < v <= 0.1, "in (0, 0.1]")),
        "compare.points_across": key("int", 40, "duct: common-grid points across the smaller side",
                                     (lambda v: v >= 5, ">= 5")),
        "compare.sph_tolerance": key("float", 0.02, "duct: pass mark, relative L2 error of SPH", fraction),
        "compare.foam_tolerance": key("float", 0.01, "duct: pass mark, relative L2 error of OpenFOAM (and of "
                                      "any other method)", fraction),
    }

    # --- rules and derived scales ----------------------------------------------------------
    def rules(self) -> list[str]:
        particle = sorted(k for k in self.given if k.startswith("particle."))
        if particle:
            return [f"{particle[0]} = {self.values.get(particle[0])!r}: the duct scene has no particle, allowed: "
                    "no particle.* keys with flow.kind = 'duct' (flow.kind = 'lift' holds a particle in duct flow)"]
        return self.flow_rules() or super().rules()

    def flow_rules(self) -> list[str]:
        v = self.values
        if ("flow.reynolds" in v) == ("flow.body_force" in v):
            return ["flow: give exactly one of flow.reynolds or flow.body_force"]
        if "flow.body_force" in v and self.reynolds > LAMINAR_RE_MAX:
            return [f"flow.body_force = {v['flow.body_force']!r}: gives Re = {self.reynolds:.4g}, "
                    f"allowed: Re <= {LAMINAR_RE_MAX:g} (laminar duct flow)"]
        return []

    @property
    def body_force(self) -> float:
        if "flow.body_force" in self.values:
            return self["flow.body_force"]
        return analytic.body_force_for_reynolds(self["flow.reynolds"], self["channel.width"],
                                                self["channel.height"], self.nu)

    @property
    def u_mean(self) -> float:
        return analytic.duct_mean_velocity(self["channel.width"], self["channel.height"], self.body_force, self.nu)

    @property
    def u_max(self) -> float:
        return float(analytic.duct_velocity(0.0, 0.0, self["channel.width"], self["channel.height"],
                                            self.body_force, self.nu))

    @property
    def reynolds(self) -> float:
        """Re = U_mean D_h / nu."""
        return analytic.reynolds(self.u_mean, self["channel.width"], self["channel.height"], self.nu)

    @property
    def decay_time(self) -> float:
        return analytic.slowest_decay_time(self["channel.width"], self["channel.height"], self.nu)

    def auto_end_time(self) -> float:
        return END_DECAY_TIMES * self.decay_time

    @property
    def steady_tolerance(self) -> float:
        return self["run.steady_tolerance"]

    def derived(self) -> dict:
        return {**super().derived(), "u_mean": self.u_mean}

    def flow_at(self, centres) -> tuple[np.ndarray, np.ndarray]:
        """The undisturbed velocity (N,) and its gradient (N, 2) [du/dy, du/dz] at points (N, 3)
        measured from the channel corner (central differences over 1e-3 of the short side)."""
        w, hgt = self["channel.width"], self["channel.height"]
        c = np.atleast_2d(np.asarray(centres, float))
        y, z, d = c[:, 1] - w / 2, c[:, 2] - hgt / 2, 1e-3 * min(w, hgt)

        def u(dy=0.0, dz=0.0):
            return analytic.duct_velocity(y + dy, z + dz, w, hgt, self.body_force, self.nu)

        return u(), np.column_stack([(u(dy=d) - u(dy=-d)) / (2 * d), (u(dz=d) - u(dz=-d)) / (2 * d)])

    def tolerance(self, method: str) -> float:
        return self.get(f"compare.{method}_tolerance", self["compare.foam_tolerance"])

    # --- judging one run -------------------------------------------------------------------
    def reference(self, grid: fields.Grid) -> np.ndarray:
        return fields.analytic_field(self, grid)

    def judge(self, record, raw: dict, run_dir: Path, label: str):
        """The field on the common grid against the series; writes velocity.vtr if asked."""
        grid = fields.common_grid(self)
        reference = self.reference(grid)
        if raw["samples"] == "particles":
            field = fields.resample_particles(raw["points"], raw["u"], raw["kernel"], raw["spacing"], grid)
            record.diagnostics["wall_slip"] = fields.wall_slip(raw["points"], raw["u"], raw["kernel"],
                                                               self["channel.width"], self["channel.height"], self.u_max)
        else:
            field = fields.resample_cells(raw["points"], raw["u"], self["channel.width"], self["channel.height"], grid)
        record.errors = fields.errors(field, reference)
        mean_ratio = fields.section_mean(field) / fields.section_mean(reference)
        record.diagnostics.update({"u_mean_m_s": mean_ratio * self.u_mean,
                                   "reynolds_reached": mean_ratio * self.reynolds})
        if "velocity_vtk" in self["outputs.write"]:
            fields.write_vtk(run_dir / "velocity.vtr", grid, {"u": field, "u_analytic": reference,
                                                              "error": field - reference})
            record.files["velocity_vtk"] = "velocity.vtr"
        return field, (f"L2 error vs analytic {record.errors['l2']:.3%}, max {record.errors['max']:.3%}")

    # --- bench and stability ---------------------------------------------------------------
    error_name = "relative L2 error vs duct series"
    stability_error = "l2"

    def bench_row(self, record) -> dict:
        return {"error": record.errors.get("l2"), "max_error": record.errors.get("max")}

    def bench_convergence(self, rows: list[dict]) -> dict:
        """Observed order of each method's L2 error against its resolution length."""
        from comparison.bench import observed_order

        methods = dict.fromkeys(r["method"] for r in rows)
        return {"observed_order": {m: observed_order([r["resolution_m"] for r in rows if r["method"] == m],
                                                     [r["error"] for r in rows if r["method"] == m])
                                   for m in methods}}

    def bench_text(self, convergence: dict, labels: dict) -> str:
        orders = ", ".join(f"{labels[m]} {o:.2f}" for m, o in convergence["observed_order"].items() if o == o)
        return f"<p>Error: {self.error_name}." + (f" Observed order: {orders}." if orders else "") + "</p>"

    # --- the comparison report ---------------------------------------------------------------
    def report(self, results: dict, labels: dict, run_dir: Path) -> dict:
        """results: {method: (RunRecord, common-grid field or None)}. Writes report.html,
        profiles.png, error_maps.png, fields.vtr; returns the summary."""
        grid = fields.common_grid(self)
        reference = self.reference(grid)
        done = {m: f for m, (_, f) in results.items() if f is not None}
        comparison = {f"{m}_vs_analytic": {**fields.errors(f, reference), "tolerance": self.tolerance(m)}
                      for m, f in done.items()}
        methods = list(done)
        for i, a in enumerate(methods):
            for b in methods[i + 1:]:
                # the less accurate method against the more accurate one, at the looser pass mark
                loose, tight = sorted((a, b), key=self.tolerance, reverse=True)
                comparison[f"{loose}_vs_{tight}"] = {**fields.errors(done[loose], done[tight]),
                                                     "tolerance": self.tolerance(loose)}
        for entry in comparison.values():
            entry["pass"] = bool(entry["l2"] <= entry["tolerance"])
        expected = len(results) * (len(results) + 1) // 2
        summary = {"command": "compare", "status": records.worst([r.status for r, _ in results.values()]),
                   "scene": self.summary(), "grid": {"points": list(grid.shape), "step_m": float(grid.y[1] - grid.y[0])},
                   "methods": {m: r.to_dict() for m, (r, _) in results.items()}, "comparison": comparison}
        summary["pass"] = bool(summary["status"] == "ok" and len(comparison) == expected
                               and all(c["pass"] for c in comparison.values()))
        images = [_profiles_plot(run_dir / "profiles.png", self, grid, reference, done, labels)]
        images += _error_maps_plot(run_dir / "error_maps.png", grid, reference, done, labels)
        fields.write_vtk(run_dir / "fields.vtr", grid, {"u_analytic": reference, **{f"u_{m}": f for m, f in done.items()}})
        summary["files"] = {"report": "report.html", "fields_vtk": "fields.vtr", "plots": images}
        (run_dir / "report.html").write_text(self._html(summary, images, labels))
        records.write_summary(run_dir, summary)
        return summary

    def _html(self, summary: dict, images: list[str], labels: dict) -> str:
        head = (f"<p>Duct {self['channel.width'] * 1e6:g} x {self['channel.height'] * 1e6:g} um, "
                f"target Re = {self.reynolds:.4g}, body force {self.body_force:.4g} m/s<sup>2</sup>, "
                f"analytic mean velocity {self.u_mean:.4g} m/s, centreline {self.u_max:.4g} m/s. "
                f"Status: <b>{summary['status']}</b>.</p>")
        rows = [report.row(["comparison", "L2 error", "max error", "centreline", "tolerance (L2)", "pass"], "th")]
        for name, entry in summary["comparison"].items():
            rows.append(report.row([name.replace("_", " "), report.pct(entry["l2"]), report.pct(entry["max"]),
                                    f"{entry['centreline']:+.3%}", report.pct(entry["tolerance"]),
                                    "yes" if entry["pass"] else "NO"]))
        runs = [report.row(["method", "status", "wall time [s]", "ranks", "size", "steps", "Re reached", "notes"], "th")]
        for method, rec in summary["methods"].items():
            diag = rec["diagnostics"]
            re_reached = diag.get("reynolds_reached")
            runs.append(report.row([labels[method], rec["status"], f"{rec['wall_time_s']:.1f}", rec["ranks"],
                                    report.size(rec), diag.get("steps", ""), f"{re_reached:.4g}" if re_reached else "",
                                    report.notes(rec)]))
        points = summary["grid"]["points"]
        body = (f"{head}<h2>Errors on the common grid ({points[0]} x {points[1]} points)</h2>"
                "<p>Relative L2 = ||u - u_ref|| / ||u_ref|| over the grid; max = max|u - u_ref| / max|u_ref|; "
                "centreline = u(centre)/u_ref(centre) - 1. A method against another uses the second as u_ref.</p>"
                f"<table>{''.join(rows)}</table><h2>Runs</h2><table>{''.join(runs)}</table>"
                + "".join(f'<p><img src="{name}" alt="{name}"></p>' for name in images)
                + "<p>Fields on the common grid: <code>fields.vtr</code> (ParaView). Machine-readable: "
                  "<code>summary.json</code>.</p>")
        return report.page(f"xcheck: {self.name}", body)


def _profiles_plot(path: Path, scene, grid, reference, done: dict, labels: dict) -> str:
    plt = report.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    iy, iz = (grid.y.size - 1) // 2, (grid.z.size - 1) // 2
    for ax, coord, cut, label in ((axes[0], grid.y, lambda f: f[:, iz], "y [um] (at z = H/2)"),
                                  (axes[1], grid.z, lambda f: f[iy, :], "z [um] (at y = W/2)")):
        ax.plot(coord * 1e6, cut(reference), "k-", lw=1.5, label="duct series")
        for (method, field), style in zip(done.items(), "so^dv"):
            ax.plot(coord * 1e6, cut(field), style, ms=3.5, mfc="none", label=labels[method])
        ax.set_xlabel(label)
        ax.set_ylabel("u [m/s]")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"{scene.name}: velocity profiles through the duct centre")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _error_maps_plot(path: Path, grid, reference, done: dict, labels: dict) -> list[str]:
    pairs = [(f"{labels[m]} - series", f - reference) for m, f in done.items()]
    methods = list(done)
    pairs += [(f"{labels[a]} - {labels[b]}", done[a] - done[b])
              for i, a in enumerate(methods) for b in methods[i + 1:]]
    if not pairs:
        return []
    plt = report.pyplot()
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
    return [path.name]
