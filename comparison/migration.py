"""Scenario `migration`: a free rigid particle carried down the duct, migrating across it.

The duct of `duct` (walls at y and z, periodic in x, the same body force) with one free,
neutrally buoyant sphere or prolate spheroid released at `particle.center` with its major axis
along `particle.axis`, the fluid started on the analytic duct profile and the particle either
moving as the undisturbed flow would carry it (`migration.release = "undisturbed"`: Faxen's
velocity, half the local vorticity) or at rest. An engine returns the trajectory observable;
everything derived from it (modes, orbits, focusing; comparison/trajectory.py) is computed here,
the same way for every engine. The run stops once the focusing criterion holds
(`migration.stop = "focused"`) or at run.end_time.

A scene may be a campaign: `migration.particles` ([length 2a, aspect ratio] rows) times
`migration.releases` ([y, z] rows), one case each, run by `--case K` or a Slurm array
(cluster/migration_array.sbatch) and collected by `xcheck compare --resume` into one table.
"""
from __future__ import annotations

import csv
import html
import itertools
import json
import math
from pathlib import Path

import numpy as np

from comparison import liftline, report, trajectory
from comparison.duct import Duct
from comparison.lift import Lift
from core import record as records
from core.scene import AUTO, OPTIONAL, fraction, key, particle_extents, positive

FOCUS_DECAYS = 10           # auto focus window: this many slowest decay times of the duct, or two orbits
END_DECAYS = 200            # auto run.end_time: an upper bound; the focusing stop ends a run sooner
ORBIT_SAMPLES = 100         # auto sample interval: this many samples per Jeffery period (or 10 per decay time)


def _rows_of(width: int):
    return (lambda v: len(v) >= 1 and all(len(r) == width for r in v), f"rows of {width} numbers")


class Migration(Duct, kind="migration"):
    doc = "the duct with a free particle released at particle.center: its trajectory, rotation and focusing"
    observable = "trajectory"
    walls = ("y", "z")
    # the Couette scenes' body settings: a free body turns, so it needs its own pairs and its calibrated size
    defaults = {"outputs.write": ["trajectory_vtk"], "sph.body_pairs": "interacting", "sph.body_treatment": "calibrated"}
    keys = {
        "flow.reynolds": Duct.keys["flow.reynolds"],
        "flow.body_force": Duct.keys["flow.body_force"],
        "migration.release": key("str", "undisturbed", "migration: the particle starts moving as the undisturbed "
                                 "flow would carry it (Faxen's velocity, half the local vorticity) or at rest",
                                 choices=("undisturbed", "rest")),
        "migration.stop": key("str", "focused", "migration: stop once the focusing criterion holds, or only at "
                              "run.end_time", choices=("focused", "end_time")),
        "migration.focus_window": key("float", AUTO, "migration: the focusing criterion's window [s] (auto: "
                                      f"{FOCUS_DECAYS} slowest decay times of the duct, or two Jeffery periods at the "
                                      "mean shear rate U_max / (H/2) if longer)", positive),
        "migration.focus_tolerance": key("float", 0.01, "migration: focused once the window's mean position moved "
                                         "less than this x the short half-side from the window before's, along y "
                                         "and z",
                                         fraction),
        "migration.focus_band": key("float", 0.05, "migration: the focusing time is when the position (averaged "
                                    "over half a window) enters this x the short half-side of the final one for good",
                                    fraction),
        "migration.sample_interval": key("float", AUTO, "migration: trajectory sample interval [s] (auto: "
                                         f"{ORBIT_SAMPLES} per Jeffery period at U_max / (H/2), at most a tenth of "
                                         "a decay time)", positive),
        "migration.checkpoint_interval": key("float", AUTO, "migration: simulated time between checkpoints of "
                                             "engines that write them [s] (auto: the focus window)", positive),
        "compare.lift_line": key("path", OPTIONAL, "migration: summary.json of a lift line of the same duct and "
                                 "particle (`xcheck compare` of flow.kind = 'lift'), and where its first curve is "
                                 "SPH's the same SPH body (sph.spacing, sph.smoothing_length, sph.body_treatment, "
                                 "sph.body_pairs): the report sets its C_L over the wall-corrected Stokes drag "
                                 "against the migration's lateral velocity"),
        "lift.force_tolerance": Lift.keys["lift.force_tolerance"],      # the mesh lift map's held solves
        "migration.particles": key("vectors", OPTIONAL, "migration campaign: particles as [length 2a, aspect ratio "
                                   "a/b] rows [m, -], one case per particle and release", _rows_of(2)),
        "migration.releases": key("vectors", OPTIONAL, "migration campaign: release points as [y, z] rows from the "
                                  "channel corner [m], at x = channel.length / 2", _rows_of(2)),
    }

    def __init__(self, values, name, given):
        super().__init__(values, name, given)
        if self.campaign:
            (length, ratio), (y, z) = values["migration.particles"][0], values["migration.releases"][0]
            values["particle.semi_axes"], values["particle.center"] = self._particle(length, ratio, y, z)

    # --- the particle and its cases ------------------------------------------------------------
    @property
    def campaign(self) -> bool:
        return "migration.particles" in self.given and "migration.releases" in self.given

    def _particle(self, length, ratio, y, z):
        a = length / 2
        return [a, a / ratio, a / ratio], [self["channel.length"] / 2, y, z]

    def releases(self) -> list[tuple[list[float], list[float]]]:
        """(semi-axes, centre) of every case (the scene's own particle if it is no campaign)."""
        if not self.campaign:
            return [(self["particle.semi_axes"], self["particle.center"])]
        return [self._particle(length, ratio, y, z) for (length, ratio), (y, z)
                in itertools.product(self["migration.particles"], self["migration.releases"])]

    def cases(self) -> list[tuple[str, dict]]:
        if not self.campaign or len(self.releases()) == 1:
            return []
        return [(case_label(length, ratio, y, z), {"migration.particles": [[length, ratio]],
                                                    "migration.releases": [[y, z]]})
                for (length, ratio), (y, z) in itertools.product(self["migration.particles"], self["migration.releases"])]

    @property
    def short_side(self) -> float:
        return min(self["channel.width"], self["channel.height"])

    @property
    def focus_scale(self) -> tuple[float, float]:
        """The length the focusing tolerance and band multiply, along y and z: the short half-side on
        both (the slow migration along the long side must meet the same drift per window)."""
        return self.short_side / 2, self.short_side / 2

    def wall_gaps(self, semi_axes, centre, axis=None) -> list[float]:
        """Gaps between the particle (its axis the released one's if None) and the four walls (y low,
        y high, z low, z high) [m]."""
        ext = particle_extents(semi_axes, self["particle.axis"] if axis is None else axis)
        return [centre[1] - ext[1], self["channel.width"] - centre[1] - ext[1],
                centre[2] - ext[2], self["channel.height"] - centre[2] - ext[2]]

    def refuse_closer_than(self, distance: float, why: str) -> list[str]:
        """One line for the first release whose wall gap is below `distance` (`why` names the limit)."""
        name = "migration.releases" if self.campaign else "particle.center"
        for semi_axes, centre in self.releases():
            gap = min(self.wall_gaps(semi_axes, centre))
            if gap < distance or gap <= 0:
                return [f"{name} = {self[name]!r}: the particle released at (y, z) = ({centre[1] * 1e6:.4g}, "
                        f"{centre[2] * 1e6:.4g}) um with semi-axes {[round(v * 1e6, 4) for v in semi_axes]} um is "
                        f"{gap * 1e6:.3g} um from a wall, below {why}, allowed: a gap {'>=' if distance > 0 else '>'} "
                        f"{max(distance, 0) * 1e6:.3g} um"]
        return []

    def rules(self) -> list[str]:
        errors = self.flow_rules()
        if errors:
            return errors
        given = self.given
        half = [k for k in ("migration.particles", "migration.releases") if k in given]
        if len(half) == 1:
            other = {"migration.particles": "migration.releases", "migration.releases": "migration.particles"}[half[0]]
            return [f"{half[0]} = {self[half[0]]!r}: a campaign needs {other} too"]
        if half:
            explicit = [k for k in ("particle.semi_axes", "particle.center") if k in given]
            if explicit:
                return [f"{explicit[0]} = {self[explicit[0]]!r}: set by migration.particles and migration.releases, "
                        "allowed: leave it out of a campaign"]
            bad = [r for r in self["migration.particles"] if r[0] <= 0 or r[1] < 1]
            if bad:
                return [f"migration.particles = {self['migration.particles']!r}: {bad[0]!r}, allowed: [length > 0, "
                        "aspect ratio >= 1]"]
        elif not {"particle.semi_axes", "particle.center"} <= set(self.values):
            return ["particle.center: missing, a migration scene releases a particle (give particle.semi_axes and "
                    "particle.center, or migration.particles and migration.releases)"]
        name = "migration.particles" if half else "particle.semi_axes"
        for semi_axes, centre in self.releases():
            confinement = 2 * semi_axes[0] / self.short_side
            if confinement > 1:
                return [f"{name} = {self[name]!r}: a particle 2a = {2 * semi_axes[0] * 1e6:.4g} um long is longer than "
                        f"the short side ({self.short_side * 1e6:.4g} um; confinement {confinement:.3g}), allowed: "
                        "2a <= the short side"]
        touching = self.refuse_closer_than(0.0, "zero (the particle would cut the wall)")
        if touching:
            return touching
        errors = super(Duct, self).rules()
        if errors:
            return errors
        if "compare.lift_line" in self.values:
            errors = self._lift_line_rules()
            if errors:
                return errors
        if self["migration.focus_band"] <= self["migration.focus_tolerance"]:
            return [f"migration.focus_band = {self['migration.focus_band']!r}: allowed: > migration.focus_tolerance "
                    f"({self['migration.focus_tolerance']!r}), the stop's drift per window"]
        if self.sample_interval * 10 > self.focus_window:
            return [f"migration.sample_interval = {self['migration.sample_interval']!r}: allowed: <= a tenth of the "
                    f"focus window ({self.focus_window:.4g} s)"]
        if self["migration.stop"] == "focused" and self.end_time < 2 * self.focus_window:
            return [f"run.end_time = {self['run.end_time']!r}: shorter than the two focus windows the criterion "
                    f"compares, allowed: >= {2 * self.focus_window:.4g} s (or migration.stop = 'end_time')"]
        return []

    def _lift_line_rules(self) -> list[str]:
        path = self["compare.lift_line"]
        try:
            written = json.loads(Path(path).read_text())
            kind = written["scene"]["kind"]
        except (ValueError, KeyError):
            return [f"compare.lift_line = {path!r}: not the summary.json of an xcheck run, allowed: a lift line's"]
        if kind != "lift" or "curves" not in written:
            return [f"compare.lift_line = {path!r}: holds flow.kind = {kind!r}, allowed: the summary.json of "
                    "`xcheck compare` on a lift scene"]
        return liftline.rules(self, path, written)

    def lift_line_velocity(self) -> dict | None:
        """The lateral velocity the lift line predicts along its line (comparison/liftline.py)."""
        return liftline.velocity(self)

    def lift_line_check(self, t, centre) -> list[dict]:
        """The migration's lateral velocity through each position of the lift line against the line's."""
        return liftline.check(self, t, centre)

    # --- scales ----------------------------------------------------------------------------------
    @property
    def mean_shear_rate(self) -> float:
        """U_max / (H/2): the shear rate a particle between the centre and a long wall sees."""
        return self.u_max / (self.short_side / 2)

    @property
    def jeffery_period(self) -> float | None:
        """At the mean shear rate; None for a sphere."""
        if self.aspect_ratio <= 1:
            return None
        return trajectory.jeffery_extremes(self.aspect_ratio, self.mean_shear_rate)["period_s"]

    @property
    def focus_window(self) -> float:
        if self["migration.focus_window"] != AUTO:
            return self["migration.focus_window"]
        return max(FOCUS_DECAYS * self.decay_time, 2 * (self.jeffery_period or 0.0))

    @property
    def sample_interval(self) -> float:
        if self["migration.sample_interval"] != AUTO:
            return self["migration.sample_interval"]
        return min(self.decay_time / 10, (self.jeffery_period or math.inf) / ORBIT_SAMPLES)

    @property
    def checkpoint_interval(self) -> float:
        value = self["migration.checkpoint_interval"]
        return self.focus_window if value == AUTO else value

    @property
    def radius(self) -> float:
        """Equal-volume radius (a b^2)^(1/3)."""
        a, b, _ = self["particle.semi_axes"]
        return (a * b * b) ** (1 / 3)

    @property
    def lift_scale(self) -> float:
        """rho U_max^2 a^4 / H^2 (comparison/lift.py's convention): the held solves' force scale."""
        return self["fluid.density"] * self.u_max**2 * self.radius**4 / self.short_side**2

    def auto_end_time(self) -> float:
        return END_DECAYS * self.decay_time

    def undisturbed(self, centre) -> tuple[float, np.ndarray]:
        """Velocity (with Faxen's a^2/6 Laplacian) and half the vorticity of the undisturbed flow at a
        centre: the released particle's motion (`migration.release = "undisturbed"`)."""
        u, (du_dy, du_dz) = (v[0] for v in self.flow_at([centre]))
        return float(u) - self.radius**2 / 6 * self.body_force / self.nu, 0.5 * np.array([0.0, du_dz, -du_dy])

    def focused(self, t, centre) -> bool:
        """The stop (comparison/trajectory.py), on the samples so far: t (N,), centre (N, 3) [s, m]."""
        if self["migration.stop"] != "focused":
            return False
        return trajectory.focused(np.asarray(t), np.asarray(centre)[:, 1:3], self.focus_window,
                                  self["migration.focus_tolerance"], self.focus_scale)

    def derived(self) -> dict:
        a = self["particle.semi_axes"][0]
        return {**super().derived(), "confinement": 2 * a / self.short_side, "aspect_ratio": self.aspect_ratio,
                "equal_volume_radius": self.radius, "mean_shear_rate": self.mean_shear_rate,
                "jeffery_period_at_mean_shear": self.jeffery_period, "focus_window": self.focus_window,
                "sample_interval": self.sample_interval, "checkpoint_interval": self.checkpoint_interval,
                "particle_reynolds": self.mean_shear_rate * a**2 / self.nu}

    # --- judging one run ---------------------------------------------------------------------------
    def judge(self, record, raw: dict, run_dir: Path, label: str):
        """Derived quantities of one trajectory; writes trajectory.csv, migration.png and, if asked,
        trajectory.vtp (ParaView)."""
        u, gradient = self.flow_at(raw["centre"])
        found = trajectory.analyse(raw, gradient, self.aspect_ratio, self.focus_window,
                                   self["migration.focus_band"], self.focus_scale)
        e = found["orbit_parameter"] if found["orbit_parameter"] is not None else np.full(len(u), np.nan)
        table = np.column_stack([raw["t"], raw["centre"], raw["velocity"], raw["axis"], raw["omega"], u,
                                 gradient[:, 1], -gradient[:, 0], e])
        with open(run_dir / "trajectory.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(trajectory.CSV_COLUMNS)
            writer.writerows(table.tolist())
        record.files["trajectory_csv"] = "trajectory.csv"
        if "trajectory_vtk" in self["outputs.write"]:
            record.files["trajectory_vtk"] = trajectory.write_vtk(run_dir / "trajectory.vtp", table)
        result = self._result(raw, found)
        record.diagnostics.update({"focused": result["focused_by_criterion"], "final_mode": result["final_mode"]})
        trajectory.plot(run_dir / "migration.png", self, {label: (raw, found)})
        record.files["plot"] = "migration.png"
        return result, trajectory.summary_line(result)

    def _result(self, raw: dict, found: dict) -> dict:
        """The small, JSON-able part: what the report's table and `compare --resume` read back."""
        t, centre = np.asarray(raw["t"]), np.asarray(raw["centre"])
        focus = found["focusing"]
        semi_axes = self["particle.semi_axes"]
        gaps = [min(self.wall_gaps(semi_axes, [0, y, z], axis)) for (y, z), axis in zip(centre[:, 1:3], raw["axis"])]
        out = {"release_m": centre[0].tolist(), "final_m": centre[-1].tolist(), "simulated_time_s": float(t[-1] - t[0]),
               "downstream_m": float(centre[-1, 0] - centre[0, 0]), "focusing_position_m": focus["position_m"],
               "amplitude_m": focus["amplitude_m"], "focusing_time_s": focus["time_s"],
               "focusing_length_m": focus["length_m"],
               "focused_by_criterion": trajectory.focused(t, centre[:, 1:3], self.focus_window,
                                                          self["migration.focus_tolerance"], self.focus_scale),
               "max_lateral_speed_m_s": focus["max_lateral_speed_m_s"], "final_mode": found["final_mode"],
               "modes": found["modes"], "half_orbits": len(found["half_orbits"]),
               "final_orbit": found.get("final_orbit"), "final_orbit_parameter": found.get("final_orbit_parameter"),
               "min_wall_gap_m": float(min(gaps)), "semi_axes_m": semi_axes, "aspect_ratio": self.aspect_ratio}
        if self.campaign:
            (length, ratio), (y, z) = self["migration.particles"][0], self["migration.releases"][0]
            out["case"] = case_label(length, ratio, y, z)
        if not out["focused_by_criterion"]:              # t_f is defined for a focused run only
            out["focusing_time_s"] = out["focusing_length_m"] = None
        last = t >= t[-1] - self.focus_window
        spin, gamma = found["spin_about_vorticity_1_s"][last], found["shear_rate_1_s"][last]
        out["spin_over_half_vorticity_final"] = float(np.median(spin / np.maximum(0.5 * gamma, 1e-300)))
        return out

    # --- the comparison report ---------------------------------------------------------------------
    def report(self, results: dict, labels: dict, run_dir: Path) -> dict:
        """One scene: every method's trajectory in one set of figures and the derived quantities side
        by side with their differences; a campaign: one row per case (campaign.csv)."""
        done = {m: r for m, (_, r) in results.items() if r}
        summary = {"command": "compare", "status": records.worst([r.status for r, _ in results.values()]),
                   "scene": self.summary(), "methods": {m: r.to_dict() for m, (r, _) in results.items()},
                   "results": done}
        if self.cases():
            body = self._campaign_html(done, labels, run_dir)
            summary["files"] = {"report": "report.html", "table": "campaign.csv"}
        else:
            series = {labels[m]: trajectory.read_csv(run_dir / m / "trajectory.csv") for m in done}
            series = {k: v for k, v in series.items() if v is not None}
            trajectory.plot(run_dir / "migration.png", self, {k: (raw, None) for k, raw in series.items()})
            checks = {label: self.lift_line_check(raw["t"], raw["centre"]) for label, raw in series.items()}
            if any(checks.values()):
                summary["lift_line_check"] = checks
            body = self._pair_html(done, labels, checks)
            summary["files"] = {"report": "report.html", "plot": "migration.png"}
        runs = [report.row(["method", "status", "wall time [s]", "ranks", "size", "notes"], "th")]
        for method, (rec, _) in results.items():
            d = rec.to_dict()
            runs.append(report.row([labels[method], rec.status, f"{rec.wall_time_s:.1f}", rec.ranks,
                                    report.size(d), report.notes(d)]))
        a, b, _ = self["particle.semi_axes"]
        head = (f"<p>A free {'sphere' if a == b else f'prolate (lambda = {a / b:.3g})'} in a "
                f"{self['channel.width'] * 1e6:g} x {self['channel.height'] * 1e6:g} um duct (periodic length "
                f"{self['channel.length'] * 1e6:g} um), Re = {self.reynolds:.3g} (U_mean D_h / nu), U_max = "
                f"{self.u_max:.4g} m/s. Focusing: {html.escape(self._criterion())}. Status: <b>{summary['status']}</b>.</p>")
        (run_dir / "report.html").write_text(report.page(f"xcheck: {self.name}", head + body +
                                                         f"<h2>Runs</h2><table>{''.join(runs)}</table>"))
        records.write_summary(run_dir, summary)
        return summary

    def _criterion(self) -> str:
        return (f"stop once the mean position over a window of {self.focus_window * 1e6:.4g} us moved less than "
                f"{self['migration.focus_tolerance']:g} x the short half-side from the window before; focusing time when "
                f"the position (mean over half a window) enters {self['migration.focus_band']:g} x the short half-side of "
                "the final one for good; modes from Jeffery's orbit constant e = C/(1+C) against the local vorticity "
                f"axis (logrolling e < {trajectory.LOGROLLING_MAX:g}, tumbling e > {trajectory.TUMBLING_MIN:g}, "
                "kayaking between)")

    def _pair_html(self, done: dict, labels: dict, checks: dict) -> str:
        names = list(done)
        head = ["quantity"] + [labels[m] for m in names] + (["difference"] if len(names) == 2 else [])
        rows = [report.row(head, "th")]
        for what, get in trajectory.QUANTITIES:
            values = [get(done[m]) for m in names]
            cells = [what] + [trajectory.fmt(v) for v in values]
            if len(names) == 2:
                numbers = [v for v in values if isinstance(v, (int, float))]
                cells.append(trajectory.fmt(values[0] - values[1]) if len(numbers) == 2 else "")
            rows.append(report.row(cells))
        rows += trajectory.lift_line_rows(checks)
        return (f"<table>{''.join(rows)}</table>"
                '<p><img src="migration.png" alt="trajectory, orientation and rotation of each method"></p>'
                "<p>Each method's folder holds its trajectory.csv (and trajectory.vtp for ParaView); "
                "machine-readable: summary.json.</p>")

    def _campaign_html(self, done: dict, labels: dict, run_dir: Path) -> str:
        rows, header = [], ["method", "case"] + [q for q, _ in trajectory.QUANTITIES]
        for method, cases in done.items():
            for case in cases:
                rows.append([labels[method], case["case"]] + [trajectory.fmt(get(case)) for _, get in trajectory.QUANTITIES])
        with open(run_dir / "campaign.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(header)
            writer.writerows(rows)
        missing = len(self.cases()) - max((len(c) for c in done.values()), default=0)
        return (f"<p>{len(self.cases())} cases; {missing} not finished (run them with `xcheck run SCENE --case K` "
                "or cluster/migration_array.sbatch, then `xcheck compare SCENE --out OUT --resume`).</p><table>"
                + report.row(header, "th") + "".join(report.row(r) for r in rows) + "</table>")


def case_label(length: float, ratio: float, y: float, z: float) -> str:
    return f"L{length * 1e6:.4g}um-ar{ratio:g}-y{y * 1e6:.4g}-z{z * 1e6:.4g}"
