"""Scenario `lift`: a rigid particle held at a cross-section position in body-force-driven duct flow.

The duct of `duct` (walls at y and z, periodic in x, the same body force) with a sphere or a
prolate held at one position, free along the flow and in rotation so that its streamwise force
and its torque vanish; what is left across the flow is the inertial lift. A prolate logrolls
(its axis along the line's vorticity) or tumbles (its axis at right angles to it: the mesh holds
it at orientations over its quasi-steady orbit and averages the lift by dwell time; SPH refuses
it, its held average would need whole orbits).
Positions lie on one symmetry line of the section (`lift.line` z: the vertical line through the
lateral centre, between the long walls of a wide duct; y: the horizontal line through the
vertical centre), as fractions of that half-side from the centre, positive towards the upper
wall. Each position is its own run (a case), so a line can be spread over cluster jobs.

Reported as C_L = F_L / (rho U_max^2 a^4 / H^2) along the line, positive away from the centre
(for fraction > 0): a the equal-volume radius, H the short side, U_max the undisturbed
centreline velocity (the convention of Hood, Lee & Roper, JFM 2015, whose small-Re sphere
coefficients for aspect ratio 2 are the sphere's reference). Equilibria are the zero crossings
along the line, stable where C_L falls through zero outward.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from comparison import report
from comparison.duct import Duct
from core import record as records
from core.scene import key, particle_extents, positive

HOOD_AR2 = Path(__file__).parent / "references" / "hood2015_ar2.csv"
VORTICITY_AXIS = {"z": [0.0, 1.0, 0.0], "y": [0.0, 0.0, 1.0]}      # at the line's points, by symmetry
# measured (docs/lift.md): past about five decay times the SPH fluid's density spread near the
# body passes 3% and its lift drifts down, so a longer average buys bias, not precision
AVERAGING_DECAYS = 5
CENTRE = 1e-3                       # crossings closer to the centre than this are the centre's
EQUILIBRIUM_AGREEMENT = 0.10        # of the half-side: the two methods' equilibria "agree" within this


def _positions_rule(v) -> bool:
    return len(v) >= 1 and all(-1 < p < 1 for p in v) and len(set(v)) == len(v)


class Lift(Duct, kind="lift"):
    doc = "the duct with a particle held at positions along a line: its inertial lift"
    observable = "force"
    walls = ("y", "z")
    keys = {
        "flow.reynolds": Duct.keys["flow.reynolds"],
        "flow.body_force": Duct.keys["flow.body_force"],
        "lift.line": key("str", "z", "lift: the line of positions, z: vertical through the lateral centre, y: "
                         "horizontal through the vertical centre", choices=("z", "y")),
        "lift.positions": key("vector", [0.0, 0.1, 0.2, 0.3, 0.4], "lift: particle centres along the line, as "
                              "fractions of the half-side from the centre (each its own run)",
                              (_positions_rule, "distinct values in (-1, 1)")),
        "lift.transient": key("float", 1.0, "lift: SPH time discarded before averaging, in slowest viscous decay "
                              "times of the duct", positive),
        "lift.standard_error": key("float", 0.05, "lift: SPH stops when the standard error of C_L (block averages) "
                                   "is below this, or at run.end_time", positive),
        "lift.force_tolerance": key("float", 0.01, "lift, migration (the lift map): mesh iterations stop when the "
                                    "streamwise force and the torque / a are below this x rho U_max^2 a^4 / H^2",
                                    positive),
        "bench.lift_positions": key("vector", [0.2], "bench, lift: the positions the bench refines (two or more "
                                    "that bracket an equilibrium: also its grid convergence)",
                                    (_positions_rule, "distinct values in (-1, 1)")),
    }

    def __init__(self, values, name, given):
        super().__init__(values, name, given)
        if "particle.semi_axes" in values and "particle.center" not in given:
            values["particle.center"] = self.centre(values["lift.positions"][0])

    # --- geometry of the line --------------------------------------------------------------
    @property
    def line_axis(self) -> int:
        return "xyz".index(self["lift.line"])

    @property
    def spin_axis(self) -> int:
        """The axis of the vorticity on the line: the held particle's one free spin component."""
        return int(np.argmax(VORTICITY_AXIS[self["lift.line"]]))

    @property
    def half_side(self) -> float:
        return self.sizes[self.line_axis] / 2

    def centre(self, fraction: float) -> list[float]:
        c = [s / 2 for s in self.sizes]
        c[self.line_axis] += fraction * self.half_side
        return c

    @property
    def tumbles(self) -> bool:
        """A prolate with its axis in the plane of the flow and the line: it turns through the line."""
        a, b, _ = self["particle.semi_axes"]
        return a > b and abs(self["particle.axis"][self.spin_axis]) <= 1e-9 * np.linalg.norm(self["particle.axis"])

    def reach(self) -> float:
        """The particle's half-extent along the line (a tumbling one's semi-major axis)."""
        if self.tumbles:
            return self["particle.semi_axes"][0]
        return particle_extents(self["particle.semi_axes"], self["particle.axis"])[self.line_axis]

    def wall_gap(self, fraction: float) -> float:
        """Fluid gap between the particle and the nearer wall along the line [m]."""
        return self.half_side * (1 - abs(fraction)) - self.reach()

    def refuse_closer_than(self, distance: float, why: str) -> list[str]:
        """One line for the positions whose wall gap is below `distance` (`why` names that limit)."""
        bad = [p for p in self["lift.positions"] if self.wall_gap(p) < distance or self.wall_gap(p) <= 0]
        if not bad:
            return []
        most = 1 - (distance + self.reach()) / self.half_side
        return [f"lift.positions = {self['lift.positions']!r}: at {bad[0]:g} the particle's gap to the wall "
                f"({self.wall_gap(bad[0]) * 1e6:.3g} um) is below {why}, allowed: |position| "
                f"{'<' if distance <= 0 else '<='} {most:.3f}"]

    def particle_gaps(self) -> list[float]:
        worst = max(self["lift.positions"], key=abs)
        gaps = super().particle_gaps()
        if gaps:
            i = 2 * (self.line_axis - 1) + 1     # the gaps of the line's axis: (lower, upper)
            gaps[i:i + 2] = [self.wall_gap(worst)] * 2
        return gaps

    def rules(self) -> list[str]:
        errors = self.flow_rules()
        if errors:
            return errors
        if "particle.semi_axes" not in self.values:
            return ["particle.semi_axes: missing, a lift scene holds a particle in the duct"]
        if "particle.center" in self.given:
            return [f"particle.center = {self['particle.center']!r}: set by lift.positions along lift.line for "
                    "flow.kind = 'lift', allowed: leave it out"]
        a, b, _ = self["particle.semi_axes"]
        axis = np.asarray(self["particle.axis"]) / np.linalg.norm(self["particle.axis"])
        if a > b and not (np.allclose(np.abs(axis), VORTICITY_AXIS[self["lift.line"]]) or self.tumbles):
            return [f"particle.axis = {self['particle.axis']!r}: a prolate on lift.line = {self['lift.line']!r} is "
                    f"held logrolling or tumbling, allowed: {VORTICITY_AXIS[self['lift.line']]!r} (the vorticity "
                    "axis) or an axis at right angles to it (a kayaking orbit is not built)"]
        touching = self.refuse_closer_than(0.0, "zero (the particle would cut the wall)")
        return touching or super(Duct, self).rules()

    # --- scales ----------------------------------------------------------------------------
    @property
    def radius(self) -> float:
        """Equal-volume radius (a b^2)^(1/3)."""
        a, b, _ = self["particle.semi_axes"]
        return (a * b * b) ** (1 / 3)

    @property
    def short_side(self) -> float:
        return min(self["channel.width"], self["channel.height"])

    @property
    def lift_scale(self) -> float:
        """rho U_max^2 a^4 / H^2 [N]."""
        return self["fluid.density"] * self.u_max**2 * self.radius**4 / self.short_side**2

    @property
    def particle_reynolds(self) -> float:
        """U_max a^2 / (nu H)."""
        return self.u_max * self.radius**2 / (self.nu * self.short_side)

    def auto_end_time(self) -> float:
        """The SPH averaging limit: the transient and AVERAGING_DECAYS decay times."""
        return (self["lift.transient"] + AVERAGING_DECAYS) * self.decay_time

    def undisturbed(self, centre) -> tuple[float, np.ndarray]:
        """The undisturbed velocity at a centre (with Faxen's a^2/6 Laplacian, exact for a sphere in
        Stokes flow) and half its vorticity: the first guess of the free particle's motion."""
        u, (du_dy, du_dz) = (v[0] for v in self.flow_at([centre]))
        velocity = float(u) - self.radius**2 / 6 * self.body_force / self.nu           # nabla^2 u = -g / nu
        spin = 0.5 * np.array([0.0, du_dz, -du_dy])
        return velocity, spin

    def cases(self) -> list[tuple[str, dict]]:
        """One run per position (a single position is one run)."""
        positions = self["lift.positions"]
        return [(case_label(self["lift.line"], p), {"lift.positions": [p]}) for p in positions] if len(positions) > 1 else []

    def derived(self) -> dict:
        a, b, _ = self["particle.semi_axes"]
        return {**super().derived(), "equal_volume_radius": self.radius, "semi_major_axis": a,
                "lift_scale_N": self.lift_scale, "particle_reynolds": self.particle_reynolds,
                "confinement": 2 * a / self.short_side, "half_side": self.half_side}

    # --- judging one position ----------------------------------------------------------------
    def judge(self, record, raw: dict, run_dir: Path, label: str):
        position = self["lift.positions"][0]
        c_l = raw["force"][self.line_axis] / self.lift_scale
        error = raw["force_error"] / self.lift_scale
        record.errors = {}
        record.diagnostics.update({"position": position, "lift_coefficient": c_l, "lift_coefficient_error": error,
                                   "lift_N": raw["force"][self.line_axis], "wall_gap_m": self.wall_gap(position)})
        drift = record.diagnostics.get("running_mean_drift", {}).get("largest_in_standard_errors")
        result = {"position": position, "c_l": c_l, "error": error, "wall_distance_m": self.half_side * (1 - abs(position)),
                  "uncertainty": raw["uncertainty"],
                  "running_mean_drift": drift if drift is not None and math.isfinite(drift) else None}
        return result, f"position {position:+.3f}: C_L = {c_l:+.4f} +- {error:.4f} ({raw['uncertainty']})"

    # --- the comparison of a line ------------------------------------------------------------
    def reference(self):
        """Hood, Lee & Roper's two-term sphere curve on this line, where it applies (a sphere in a
        duct of aspect ratio 2), else None: (positions, c4, c4 + (a/H) c5)."""
        a, b, _ = self["particle.semi_axes"]
        w, hgt = self["channel.width"], self["channel.height"]
        if a != b or abs(max(w, hgt) / min(w, hgt) - 2) > 1e-3:
            return None
        line = self["lift.line"] if w > hgt else {"z": "y", "y": "z"}[self["lift.line"]]
        with open(HOOD_AR2) as f:
            rows = [r for r in csv.DictReader(text for text in f if not text.startswith("#")) if r["line"] == line]
        p, c4, c5 = (np.array([float(r[k]) for r in rows]) for k in ("position", "c4", "c5"))
        return p, c4, c4 + self.radius / self.short_side * c5

    def reference_at(self, positions) -> np.ndarray | None:
        ref = self.reference()
        if ref is None:
            return None
        p, _, two_term = ref
        return np.sign(positions) * np.interp(np.abs(positions), p, two_term, right=np.nan)

    def report(self, results: dict, labels: dict, run_dir: Path) -> dict:
        """The lift curve of each method with its uncertainty, the reference where one applies,
        each method's equilibria and the difference of the stable ones against the combined
        uncertainty."""
        curves = {m: _curve(r if isinstance(r, list) else [r]) for m, (_, r) in results.items() if r}
        equilibria = {m: equilibria_of(c) for m, c in curves.items()}
        comparison = {}
        ref = self.reference()
        if ref is not None:
            ref_curve = {"position": ref[0], "c_l": ref[2], "error": np.zeros_like(ref[0])}
            equilibria["reference"] = equilibria_of(ref_curve)
            for method, c in curves.items():
                at = self.reference_at(c["position"])
                off = np.abs(c["position"]) >= CENTRE           # the centre's zero has no sign
                comparison[f"{method}_vs_reference"] = {
                    "position": c["position"].tolist(), "c_l_difference": (c["c_l"] - at).tolist(),
                    "sign_agreement": float(np.mean(np.sign(c["c_l"][off]) == np.sign(at[off])))}
        stable = {m: [e for e in eq if e["stable"]] for m, eq in equilibria.items()}
        methods = [m for m in curves if stable.get(m)]
        for i, first in enumerate(methods):
            for second in methods[i + 1:] + (["reference"] if stable.get("reference") else []):
                e1, e2 = stable[first][0], stable[second][0]
                combined = math.hypot(e1["error"], e2["error"])
                comparison[f"{first}_vs_{second}_equilibrium"] = {
                    "difference": e1["position"] - e2["position"], "combined_uncertainty": combined,
                    "within_uncertainty": abs(e1["position"] - e2["position"]) <= 2 * combined,
                    "within_10_percent": abs(e1["position"] - e2["position"]) <= EQUILIBRIUM_AGREEMENT}
        summary = {"command": "compare", "status": records.worst([r.status for r, _ in results.values()]),
                   "scene": self.summary(), "methods": {m: r.to_dict() for m, (r, _) in results.items()},
                   "curves": {m: {k: np.asarray(v).tolist() for k, v in c.items()} for m, c in curves.items()},
                   "equilibria": equilibria, "comparison": comparison}
        self._plot(run_dir / "lift.png", curves, equilibria, labels)
        body = self._html(summary, curves, equilibria, labels, results)
        (run_dir / "report.html").write_text(report.page(f"xcheck: {self.name}", body))
        summary["files"] = {"report": "report.html", "plot": "lift.png"}
        records.write_summary(run_dir, summary)
        return summary

    def _html(self, summary, curves, equilibria, labels, results) -> str:
        a, b, _ = self["particle.semi_axes"]
        shape = f"sphere a = {a * 1e6:.3g} um" if a == b else (
            f"prolate a = {a * 1e6:.3g} um, b = {b * 1e6:.3g} um (lambda = {a / b:.3g}), "
            f"{'tumbling (the lift averaged over its orbit)' if self.tumbles else 'logrolling'}, equal-volume "
            f"radius {self.radius * 1e6:.3g} um")
        positions = sorted({p for c in curves.values() for p in c["position"]})
        head = ["position", "centre to wall [um]"] + [labels[m] for m in curves]
        ref = self.reference_at(np.array(positions)) if self.reference() is not None else None
        if ref is not None:
            head.append("Hood et al. c4 + (a/H) c5")
        rows = [report.row(head, "th")]
        for k, p in enumerate(positions):
            cells = [f"{p:+.3f}", f"{self.half_side * (1 - abs(p)) * 1e6:.2f}"]
            for c in curves.values():
                i = np.flatnonzero(np.isclose(c["position"], p))
                drift = f" (drift {c['drift'][i[0]]:.1f})" if i.size and math.isfinite(c["drift"][i[0]]) else ""
                cells.append(f"{c['c_l'][i[0]]:+.3f} +- {c['error'][i[0]]:.3f}{drift}" if i.size else "")
            if ref is not None:
                cells.append(f"{ref[k]:+.3f}")
            rows.append(report.row(cells))
        eq_rows = [report.row(["", "equilibrium (fraction of half-side)", "stable", "uncertainty"], "th")]
        for m, found in equilibria.items():
            for e in found:
                eq_rows.append(report.row([labels.get(m, "Hood et al. (reference)"), f"{e['position']:+.3f}",
                                           "yes" if e["stable"] else "no", f"{e['error']:.3f}"]))
        cmp_rows = [report.row(["comparison", "difference", "combined uncertainty", "within 10% of half-side"], "th")]
        for name, c in summary["comparison"].items():
            if "difference" in c:
                cmp_rows.append(report.row([name.replace("_", " "), f"{c['difference']:+.3f}",
                                            f"{c['combined_uncertainty']:.3f}", "yes" if c["within_10_percent"] else "no"]))
        for name, c in summary["comparison"].items():
            if "sign_agreement" in c:
                cmp_rows.append(report.row([name.replace("_", " "), f"sign agreement {c['sign_agreement']:.0%} off "
                                            "the centre", "", ""]))
        runs = [report.row(["method", "status", "wall time [s]", "ranks", "size", "notes"], "th")]
        for method, (rec, _) in results.items():
            d = rec.to_dict()
            runs.append(report.row([labels[method], rec.status, f"{rec.wall_time_s:.1f}", rec.ranks,
                                    report.size(d), report.notes(d)]))
        return (f"<p>{shape} held on line {self['lift.line']} of a {self['channel.width'] * 1e6:g} x "
                f"{self['channel.height'] * 1e6:g} um duct (periodic length {self['channel.length'] * 1e6:g} um), "
                f"Re = {self.reynolds:.3g} (U_mean D_h / nu), U_max = {self.u_max:.4g} m/s, Re_p = U_max a^2/(nu H) = "
                f"{self.particle_reynolds:.3g}. C_L = F_L / (rho U_max^2 a^4 / H^2), a the equal-volume radius, H the "
                f"short side ({self.lift_scale * 1e9:.4g} nN); positive away from the centre. Status: "
                f"<b>{summary['status']}</b>.</p><table>{''.join(rows)}</table>"
                '<p><img src="lift.png" alt="lift coefficient along the line"></p>'
                f"<h2>Equilibria</h2><table>{''.join(eq_rows)}</table><table>{''.join(cmp_rows)}</table>"
                "<p>Uncertainty: SPH, the standard error of the time average (block averages); mesh, the change "
                "from a mesh with 3/4 of the background cells, a lower bound within a diameter of a wall, where "
                "the lift converges slowly (docs/lift.md). An equilibrium's uncertainty follows from those of "
                "the two positions around its crossing. Drift (SPH): how far the running mean of C_L, from two decay "
                "times of averaging on, strays from its final value, in standard errors: a lift that holds stays "
                "within a few, one that falls during the run strays by many (docs/lift.md).</p>"
                f"<h2>Runs</h2><table>{''.join(runs)}</table>"
                "<p>Each position is its own run folder under each method's; machine-readable: summary.json.</p>")

    def _plot(self, path: Path, curves: dict, equilibria: dict, labels: dict) -> None:
        plt = report.pyplot()
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        ref = self.reference()
        if ref is not None:
            ax.plot(ref[0], ref[2], "k-", label="Hood et al. 2015, c4 + (a/H) c5")
            ax.plot(ref[0], ref[1], "k:", lw=1, label="Hood et al. 2015, c4")
        for (method, c), style in zip(curves.items(), ("o-", "s-", "^-", "d-")):
            ax.errorbar(c["position"], c["c_l"], yerr=c["error"], fmt=style, ms=4, mfc="none", capsize=3,
                        label=labels[method])
        ax.axhline(0, color="grey", lw=0.8)
        touching = 1 - self.reach() / self.half_side           # where the particle would reach the wall
        ax.set_xlim(min(0, *(min(c["position"]) for c in curves.values())) - 0.02, touching)
        if curves:
            ends = [v for c in curves.values() for v in (*(c["c_l"] + c["error"]), *(c["c_l"] - c["error"]))]
            span = max(ends) - min(ends) or 1.0
            ax.set_ylim(min(ends) - 0.5 * span, max(ends) + 0.5 * span)
        ax.set_xlabel(f"position along {self['lift.line']} / half-side (1 = wall)")
        ax.set_ylabel("C_L = F_L H^2 / (rho U_max^2 a^4)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{self.name}: Re = {self.reynolds:.3g}, a/H = {self.radius / self.short_side:.3g}", fontsize=10)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)

    # --- bench: the lift at its positions against wall time -------------------------------------
    error_name = "|C_L - C_L on the finest level| at a bench position"

    def bench_scene(self):
        return self.with_values({"lift.positions": self["bench.lift_positions"]})

    def bench_row(self, record) -> dict:
        return {"position": record.diagnostics.get("position"), "c_l": record.diagnostics.get("lift_coefficient"),
                "error": None}

    def bench_convergence(self, rows: list[dict]) -> dict:
        """Each method's GCI of C_L at each position (the error of a level its distance from the
        finest level's) and, where the positions bracket a stable equilibrium, the GCI of its
        position (each level's crossing of C_L through zero)."""
        from comparison.bench import grid_convergence

        lift, equilibrium = {}, {}
        for method in dict.fromkeys(r["method"] for r in rows):
            mine = [r for r in rows if r["method"] == method and r.get("c_l") is not None]
            for position in sorted({r["position"] for r in mine}):
                level = sorted((r for r in mine if r["position"] == position), key=lambda r: r["resolution_m"])
                for r in level:
                    r["error"] = abs(r["c_l"] - level[0]["c_l"]) or None
                if len(level) >= 2:
                    lift.setdefault(method, {})[f"{position:+.3f}"] = grid_convergence(
                        [r["resolution_m"] for r in level], [r["c_l"] for r in level])
            crossings, lengths = {}, sorted({r["resolution_m"] for r in mine})
            # the positions every level has: each level's crossing from the same bracket
            common = set.intersection(*({r["position"] for r in mine if r["resolution_m"] == h} for h in lengths)) \
                if lengths else set()
            for length in lengths:
                curve = [r for r in mine if r["resolution_m"] == length and r["position"] in common]
                stable = [e for e in equilibria_of(_curve([{**r, "error": 0.0} for r in curve])) if e["stable"]]
                if stable:
                    crossings[length] = stable[0]["position"]
            if len(crossings) >= 2:
                equilibrium[method] = {**grid_convergence(list(crossings), list(crossings.values())),
                                       "levels_m": list(crossings), "positions": list(crossings.values())}
        return {"lift_convergence": lift, "equilibrium_convergence": equilibrium}

    def bench_text(self, convergence: dict, labels: dict) -> str:
        text = f"<p>Error: {self.error_name} (positions {', '.join(f'{p:+.3f}' for p in self['bench.lift_positions'])}).</p>"
        for method, by_position in convergence["lift_convergence"].items():
            for position, gci in by_position.items():
                text += (f"<p>{labels[method]} C_L at {position}: order {gci['order']:.2f}, GCI {gci['gci']:.2%}, "
                         f"extrapolated {gci['extrapolated']:+.4f}</p>" if gci["monotone"]
                         else f"<p>{labels[method]} C_L at {position}: not converging monotonically over the levels ({gci.get('why', 'oscillating')}), no GCI.</p>")
        for method, gci in convergence["equilibrium_convergence"].items():
            found = ", ".join(f"{p:.4f}" for p in gci["positions"])
            text += (f"<p>{labels[method]} stable equilibrium (finest level first: {found}): order {gci['order']:.2f}, "
                     f"GCI {gci['gci']:.2%}, extrapolated {gci['extrapolated']:.4f} of the half-side</p>"
                     if gci["monotone"] else f"<p>{labels[method]} stable equilibrium ({found}): not converging "
                     f"monotonically over the levels ({gci.get('why', 'oscillating')}), no GCI.</p>")
        return text


def case_label(line: str, position: float) -> str:
    """The folder of one position's run: a cluster job writes there, `compare --resume` reads it."""
    return f"{line}{position:+.3f}"


def _curve(results: list[dict]) -> dict:
    ordered = sorted(results, key=lambda r: r["position"])
    curve = {k: np.array([r[k] for r in ordered]) for k in ("position", "c_l", "error")}
    curve["drift"] = np.array([r.get("running_mean_drift") or math.nan for r in ordered], float)
    return curve


def equilibria_of(curve: dict) -> list[dict]:
    """Zero crossings of C_L between neighbouring positions above the centre (linear
    interpolation), stable where C_L falls through zero outward; the uncertainty of a crossing
    from those of its two neighbours. The centre itself, an equilibrium by symmetry, is left out."""
    found = []
    p, c, e = (np.asarray(curve[k], float) for k in ("position", "c_l", "error"))
    keep = p >= 0
    p, c, e = p[keep], c[keep], e[keep]
    for i in range(len(p) - 1):
        if c[i] == 0 and p[i] > 0:
            found.append({"position": float(p[i]), "stable": bool(c[i + 1] < 0), "error": float(e[i])})
        elif c[i] * c[i + 1] < 0:
            span = p[i + 1] - p[i]
            at = p[i] + c[i] * span / (c[i] - c[i + 1])
            if at < CENTRE:
                continue
            d1, d2 = -span * c[i + 1] / (c[i] - c[i + 1]) ** 2, span * c[i] / (c[i] - c[i + 1]) ** 2
            found.append({"position": float(at), "stable": bool(c[i] > 0),
                          "error": float(math.hypot(d1 * e[i], d2 * e[i + 1]))})
    return found
