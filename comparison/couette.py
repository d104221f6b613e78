"""Scenario `couette`: a rigid prolate spheroid turning in plane Couette flow (Jeffery's orbit).

Plates at z = 0 and H move at -U and +U along x; x and y are periodic. The reference is
Jeffery's orbit (unbounded Stokes shear); an engine returns the particle's rotation, as a time
series of a free body or as torque-free rates at fixed orientations, judged by its period and
its rate curve |dphi/dt|(phi), and the free methods are aligned with the quasi-static mesh on
the orientation angle.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from comparison import report, rotation
from core import analytic, record as records
from core.scene import Scene, key


class Couette(Scene, kind="couette"):
    doc = "plates at z = 0 and H moving at -+U, periodic in x and y, a particle turning in the shear"
    observable = "rotation"
    walls = ("z",)
    # measured: at 10 a jeffery_l3 run drifted past 10% density spread within half an orbit; a
    # turning body needs its own pairs (Morris' viscous term) and its calibrated size (docs/couette.md)
    defaults = {"sph.sound_speed_factor": 20.0, "sph.body_pairs": "interacting", "sph.body_treatment": "calibrated"}
    keys = {
        "flow.shear_rate": key("float", None, "couette: shear rate 2U/H [1/s]", (lambda v: v > 0, "> 0")),
        "run.half_orbits": key("int", 1, "couette: stop after the particle has turned this many half Jeffery "
                               "orbits (one gives the period, by symmetry)", (lambda v: v >= 1, ">= 1")),
    }

    def rules(self) -> list[str]:
        if not self.has_particle:
            return ["particle.semi_axes: missing, a couette scene measures a particle's rotation"]
        errors = super().rules()
        if not errors:
            # it tumbles in the x-z plane, so its reach towards the plates is its semi-major axis
            a, z, height = self["particle.semi_axes"][0], self["particle.center"][2], self["channel.height"]
            if not a < z < height - a:
                errors.append(f"particle.center = {self['particle.center']!r}: the tumbling particle would cut a "
                              f"plate, allowed: {a:.4g} < z < {height - a:.4g} m")
        return errors

    def particle_gaps(self) -> list[float]:
        gaps = super().particle_gaps()
        if gaps:                # z: the gaps to the plates at the semi-major axis (it tumbles)
            a, z = self["particle.semi_axes"][0], self["particle.center"][2]
            gaps[2:4] = [z - a, self["channel.height"] - z - a]
        return gaps

    @property
    def wall_speed(self) -> float:
        return self["flow.shear_rate"] * self["channel.height"] / 2

    @property
    def u_max(self) -> float:
        return self.wall_speed

    @property
    def reynolds(self) -> float:
        """Particle Reynolds number Re_p = shear rate a^2 / nu."""
        return self["flow.shear_rate"] * self["particle.semi_axes"][0] ** 2 / self.nu

    @property
    def decay_time(self) -> float:
        return self["channel.height"] ** 2 / (math.pi**2 * self.nu)

    @property
    def jeffery_period(self) -> float:
        return analytic.jeffery_period(self.aspect_ratio, self["flow.shear_rate"])

    def auto_end_time(self) -> float:
        """Twice the Jeffery time of the half orbits asked."""
        return self["run.half_orbits"] * self.jeffery_period

    @property
    def half_orbits(self) -> int:
        return self["run.half_orbits"]

    @property
    def confinement(self) -> float:
        return 2 * self["particle.semi_axes"][0] / self["channel.height"]

    def derived(self) -> dict:
        return {**super().derived(), "jeffery_period": self.jeffery_period, "confinement": self.confinement}

    # --- judging one run -------------------------------------------------------------------
    def judge(self, record, raw: dict, run_dir: Path, label: str):
        record.errors, found, curve = rotation.judge(self, raw, run_dir, label)
        record.diagnostics.update(found)
        record.files.update(rotation_csv="rotation.csv", rotation_plot="rotation.png")
        if not found["period_s"]:
            return curve, f"the axis turned {found['turned_rad']:.2f} rad: no period measured"
        return curve, (f"period {found['period_s'] * 1e6:.1f} us against Jeffery {found['jeffery_period_s'] * 1e6:.1f}"
                       f" us ({record.errors['period']:+.2%})")

    # --- bench and stability ---------------------------------------------------------------
    # Jeffery is not the confined limit, so an order of |period - Jeffery| would mean nothing:
    # the bench judges convergence by the periods themselves
    error_name = "|period / Jeffery - 1|"
    stability_error = "period"

    def bench_row(self, record) -> dict:
        error = record.errors.get("period")
        return {"period_s": record.diagnostics.get("period_s"), "error": abs(error) if error is not None else None}

    def bench_convergence(self, rows: list[dict]) -> dict:
        """Each method's grid-convergence index of the period."""
        from comparison.bench import grid_convergence

        out = {}
        for method in dict.fromkeys(r["method"] for r in rows):
            periods = [(r["resolution_m"], r["period_s"]) for r in rows if r["method"] == method and r.get("period_s")]
            if len(periods) >= 2:
                out[method] = grid_convergence(*zip(*periods))
        return {"period_convergence": out}

    def bench_text(self, convergence: dict, labels: dict) -> str:
        text = f"<p>Error: {self.error_name}.</p>"
        for method, gci in convergence["period_convergence"].items():
            how = "observed" if gci["levels"] == 3 else "assumed (two levels, safety factor 3)"
            text += (f"<p>{labels[method]} period: order {gci['order']:.2f} {how}, grid-convergence index "
                     f"{gci['gci']:.2%} on the finest level, extrapolated period {gci['extrapolated'] * 1e6:.1f} us "
                     f"(Jeffery {self.jeffery_period * 1e6:.1f} us)</p>" if gci["monotone"]
                     else f"<p>{labels[method]} period: not converging monotonically over the levels ({gci.get('why', 'oscillating')}), no GCI.</p>")
        return text

    # --- the comparison report ---------------------------------------------------------------
    def report(self, results: dict, labels: dict, run_dir: Path) -> dict:
        """Periods and |dphi/dt|(phi) of each method, aligned on the orientation angle, against
        Jeffery and against the fixed-orientation (quasi-static) reference where one ran: a free
        particle's binned curve interpolated at the reference's angles."""
        curves = {m: c for m, (_, c) in results.items() if c is not None}
        comparison = {f"{m}_vs_jeffery": {"period_s": c["period_s"], "reference_s": self.jeffery_period,
                                          "period": _ratio(c["period_s"], self.jeffery_period)}
                      for m, c in curves.items()}
        fixed = [m for m, c in curves.items() if not c["free"]]
        for method, curve in curves.items():
            if curve["free"] and fixed:
                ref = curves[fixed[0]]
                at = np.interp(ref["phi"], curve["phi"], curve["rate"], period=np.pi)
                comparison[f"{method}_vs_{fixed[0]}"] = {
                    "period_s": curve["period_s"], "reference_s": ref["period_s"],
                    "period": _ratio(curve["period_s"], ref["period_s"]),
                    "rate_l2": float(np.sqrt(np.mean((at - ref["rate"]) ** 2) / np.mean(ref["rate"] ** 2)))}
        summary = {"command": "compare", "status": records.worst([r.status for r, _ in results.values()]),
                   "scene": self.summary(), "methods": {m: r.to_dict() for m, (r, _) in results.items()},
                   "comparison": comparison}
        self._plot(run_dir / "rotation.png", curves, labels)
        rows = [report.row(["comparison", "period [us]", "reference [us]", "difference", "rate L2"], "th")]
        for name, c in comparison.items():
            rows.append(report.row([name.replace("_", " "), _us(c["period_s"]), _us(c["reference_s"]),
                                    f"{c['period']:+.2%}" if c["period"] == c["period"] else "n/a",
                                    report.pct(c.get("rate_l2"))]))
        runs = [report.row(["method", "status", "wall time [s]", "ranks", "size", "notes"], "th")]
        for method, (rec, _) in results.items():
            d = rec.to_dict()
            runs.append(report.row([labels[method], rec.status, f"{rec.wall_time_s:.1f}", rec.ranks,
                                    report.size(d), report.notes(d)]))
        geometry = [report.row(["body", "semi-axes a, b [um]", "lambda", "Jeffery period [us]"], "th"),
                    self._geometry_row("nominal (the mesh methods' body-fitted surface)", self["particle.semi_axes"][:2])]
        for method, (rec, _) in results.items():
            d = rec.to_dict()["diagnostics"]
            for name, what in (("body_semi_axes_lattice_m", "lattice sites (from the inertia)"),
                               ("body_semi_axes_effective_m", "effective (calibrated Stokes drag)")):
                if name in d:
                    geometry.append(self._geometry_row(f"{labels[method]}: {what}", d[name]))
        body = (f"<p>Spheroid lambda = {self.aspect_ratio:g} in plane Couette flow, shear rate "
                f"{self['flow.shear_rate']:g} 1/s, 2a/H = {self.confinement:.3g}, Re_p = {self.reynolds:.3g}. "
                f"Status: <b>{summary['status']}</b>.</p><table>{''.join(rows)}</table>"
                f"<h2>Runs</h2><table>{''.join(runs)}</table>"
                f"<h2>Body geometry</h2><table>{''.join(geometry)}</table>"
                "<p>The SPH body is the lattice sites inside the nominal surface (sph.body_treatment = lattice) "
                "or inside one grown until its effective size is nominal (calibrated); its effective surface "
                "lies the calibrated offset inside the lattice body's (sph_case/body_offset.json, `xcheck "
                "calibrate-bodies`). Jeffery periods are unbounded ones, for the shape only.</p>"
                '<p><img src="rotation.png" alt="rotation rate against orientation"></p>'
                "<p>Each method's own folder holds its rotation.csv and rotation.png; machine-readable: "
                "summary.json.</p>")
        (run_dir / "report.html").write_text(report.page(f"xcheck: {self.name}", body))
        summary["files"] = {"report": "report.html", "plot": "rotation.png"}
        records.write_summary(run_dir, summary)
        return summary

    def _geometry_row(self, what: str, semi_axes) -> str:
        a, b = semi_axes[0], semi_axes[1]
        return report.row([what, f"{a * 1e6:.3f}, {b * 1e6:.3f}", f"{a / b:.3f}",
                           _us(analytic.jeffery_period(a / b, self["flow.shear_rate"]))])

    def _plot(self, path: Path, curves: dict, labels: dict) -> None:
        plt = report.pyplot()
        gamma, lam = self["flow.shear_rate"], self.aspect_ratio
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        fine = np.linspace(0, np.pi, 200)
        ax.plot(np.degrees(fine), np.abs(analytic.jeffery_rate(fine, lam, gamma)) / gamma, "k-", label="Jeffery")
        for (method, c), style in zip(curves.items(), ("s-", "o", "^", "d", "v")):
            ax.plot(np.degrees(c["phi"]), c["rate"] / gamma, style, ms=4, mfc="none", label=labels[method])
        ax.set_xlabel("phi mod 180 [deg]")
        ax.set_ylabel("|dphi/dt| / shear rate")
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title(f"{self.name}: lambda = {lam:g}", fontsize=10)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)


def _ratio(value, reference) -> float:
    return value / reference - 1 if value else float("nan")


def _us(seconds) -> str:
    return f"{seconds * 1e6:.1f}" if seconds else "n/a"
