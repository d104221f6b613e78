"""Scene: the one description of a channel case that both methods read.

A scene is a TOML file in SI units. `SCHEMA` below is its whole vocabulary: every key, its
default, what it allows and what it means (the README's schema table is printed from it by
`xcheck schema`). `load()` reads a file, applies `--set key=value` overrides and validates
everything before any engine starts; every bad value gives one line naming the key, the value
and what is allowed, and all such lines are reported together in a `SceneError`.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from comparison import analytic

LAMINAR_RE_MAX = 2000.0     # duct flow stays laminar below about this Re_Dh
MIN_ACROSS = 3              # particles or cells across the smallest gap
VISCOUS_ACOUSTIC = 2.5      # SPH dt <= this x nu/c0^2 (measured, h/dx = 3; see Scene.dt_limit)
DUCT_SOUND_SPEED_FACTOR = 10.0      # c0 / largest velocity (Mach 0.1)
COUETTE_SOUND_SPEED_FACTOR = 20.0   # measured: at 10 a jeffery_l3 run drifted past 10% density spread


class InputError(ValueError):
    """Bad input found before any engine starts (scene keys, method-specific limits)."""


class SceneError(InputError):
    """One line per bad key; str() joins them."""

    def __init__(self, lines: list[str]):
        self.lines = lines
        super().__init__("\n".join(lines))


@dataclass(frozen=True)
class Key:
    kind: str                  # float, int, str, bool, vector, strings
    default: Any               # None = required, AUTO = derived from other keys, OPTIONAL = may be absent
    doc: str
    check: Callable[[Any], bool] | None = None
    allowed: str = ""
    choices: tuple = ()


AUTO = "auto"
OPTIONAL = "optional"
OUTPUTS = ("velocity_vtk", "sph_particles", "foam_vtk")

positive = (lambda v: v > 0, "> 0")
fraction = (lambda v: 0 < v <= 1, "in (0, 1]")


def _key(kind, default, doc, rule=(None, ""), choices=()):
    return Key(kind, default, doc, rule[0], rule[1], tuple(choices))


SCHEMA: dict[str, Key] = {
    "channel.width": _key("float", None, "lateral size W along y [m]", positive),
    "channel.height": _key("float", None, "vertical size H along z [m]", positive),
    "channel.length": _key("float", None, "periodic length L along x [m]", positive),
    "fluid.density": _key("float", 1000.0, "rho [kg/m^3]", positive),
    "fluid.viscosity": _key("float", 1e-3, "dynamic viscosity mu [Pa s]", positive),
    "flow.kind": _key("str", "duct", "duct: body-force-driven duct (walls at y and z); couette: plates at "
                      "z = 0 and H moving at -+U, periodic in x and y", choices=("duct", "couette")),
    "flow.shear_rate": _key("float", OPTIONAL, "couette: shear rate 2U/H [1/s]", positive),
    "flow.reynolds": _key("float", OPTIONAL, "duct: target Re = U_mean D_h / nu (give this or flow.body_force)",
                          (lambda v: 0 < v <= LAMINAR_RE_MAX, f"in (0, {LAMINAR_RE_MAX:g}] (laminar duct flow)")),
    "flow.body_force": _key("float", OPTIONAL, "duct: driving acceleration g along x [m/s^2]", positive),
    "particle.semi_axes": _key("vector", OPTIONAL, "prolate semi-axes [a, b, b] [m], a >= b",
                               (lambda v: len(v) == 3 and min(v) > 0, "three values > 0")),
    "particle.center": _key("vector", OPTIONAL, "centre [x, y, z] from the channel corner [m]",
                            (lambda v: len(v) == 3, "three values")),
    "particle.axis": _key("vector", [1.0, 0.0, 0.0], "direction of the major axis",
                          (lambda v: len(v) == 3 and any(v), "three values, not all zero")),
    "particle.density": _key("float", AUTO, "particle density [kg/m^3] (auto: neutrally buoyant)", positive),
    "run.end_time": _key("float", AUTO, "longest simulated time [s] (auto: 40 slowest viscous decay times)",
                         positive),
    "run.half_orbits": _key("int", 1, "couette: stop after the particle has turned this many half "
                            "Jeffery orbits (one gives the period, by symmetry)", (lambda v: v >= 1, ">= 1")),
    "run.steady_tolerance": _key("float", 1e-3,
                                 "steady when the mean velocity changes by less than this fraction "
                                 "over one slowest viscous decay time",
                                 (lambda v: 0 < v <= 0.1, "in (0, 0.1]")),
    "sph.smoothing_length": _key("float", 2e-6, "Lucy kernel cutoff h [m]", positive),
    "sph.spacing": _key("float", AUTO, "lattice spacing dx [m] (auto: h/3)", positive),
    "sph.sound_speed_factor": _key("float", AUTO, "c0 = factor x the scene's largest velocity (auto: 10 "
                                   "for a duct; 20 for couette, where at 10 the density drifts past 10% "
                                   "within half an orbit)", (lambda v: v >= 1, ">= 1")),
    "sph.dt_factor": _key("float", 1.0, "time step as a fraction of the stability limit "
                          "(up to 10 with sph.stress_test)", (lambda v: 0 < v <= 10, "in (0, 1], or (0, 10] "
                                                              "with sph.stress_test = true")),
    "sph.stress_test": _key("bool", False, "allow time steps above the stability limit, to see the "
                            "blow-up detected (stability sweeps)"),
    "sph.dt": _key("float", AUTO, "time step [s] (auto: dt_factor x stability limit)", positive),
    "sph.wall_treatment": _key("str", "calibrated", "calibrated: walls moved in by the measured offset; "
                               "none: stock walls", choices=("calibrated", "none")),
    "sph.periodic_length": _key("float", AUTO, "x-length of the SPH box [m] (auto: channel.length with a "
                                "particle, else 3 h, enough for x-invariant flow)", positive),
    "foam.cells_across": _key("int", 20, "cells across the smaller channel side (couette: background "
                              "cells across the gap)",
                              (lambda v: v >= MIN_ACROSS, f">= {MIN_ACROSS}")),
    "foam.orientations": _key("int", 7, "couette: orientations in [0, 90] deg of the quasi-static solves",
                              (lambda v: v >= 3, ">= 3")),
    "foam.surface_level": _key("int", 3, "couette: snappyHexMesh refinement level at the particle "
                               "(each level halves the background cell)", (lambda v: 0 <= v <= 6, "in 0..6")),
    "foam.residual": _key("float", 1e-8, "steady when the Ux initial residual of a step is below this "
                          "(sets the number of implicit steps)", positive),
    "foam.max_steps": _key("int", 50, "limit on the implicit time steps", positive),
    "overset.cells_across": _key("int", 32, "couette, overset: background cells across the gap",
                                 (lambda v: v >= MIN_ACROSS, f">= {MIN_ACROSS}")),
    "overset.surface_level": _key("int", 2, "couette, overset: snappyHexMesh level at the particle in the "
                                  "component (each level halves the background cell)", (lambda v: 0 <= v <= 5, "in 0..5")),
    "overset.step": _key("float", 0.02, "couette, overset: time step x shear rate", (lambda v: 0 < v <= 0.1, "in (0, 0.1]")),
    "overset.density_ratio": _key("float", 10.0, "couette, overset: particle / fluid density of the free body "
                                  "(a neutrally buoyant body is unstable in the explicit coupling)", positive),
    "overset.relaxation": _key("float", 0.3, "couette, overset: six-DoF accelerationRelaxation",
                               (lambda v: 0 < v <= 1, "in (0, 1]")),
    "overset.outer_correctors": _key("int", 3, "couette, overset: PIMPLE outer correctors per step "
                                     "(they converge the fluid; v1912 moves the body once per step)", (lambda v: v >= 1, ">= 1")),
    "overset.settle_angle": _key("float", 20.0, "couette, overset: the period is timed from when the body has "
                                 "turned this far [deg] (its start-up kick in the suddenly imposed shear left "
                                 "behind)", (lambda v: 0 <= v < 180, "in [0, 180)")),
    "overset.margin": _key("float", AUTO, "couette, overset: component box beyond the particle [m] "
                           "(auto: 3 background cells; with 1.5 cells a lambda = 2 body turned at half Jeffery's rate)", positive),
    "compare.methods": _key("strings", ["foam", "sph"], "methods `xcheck compare` and `xcheck bench` run, in "
                            "order (couette scenes may add overset)", choices=("foam", "sph", "overset")),
    "compare.points_across": _key("int", 40, "common-grid points across the smaller side",
                                  (lambda v: v >= 5, ">= 5")),
    "compare.sph_tolerance": _key("float", 0.02, "pass mark: relative L2 error of SPH", fraction),
    "compare.foam_tolerance": _key("float", 0.01, "pass mark: relative L2 error of OpenFOAM", fraction),
    "bench.sph_refinements": _key("vector", [1.5, 1.0, 0.75],
                                  "bench: SPH spacing and h scaled by these factors (h/dx kept)",
                                  (lambda v: len(v) >= 3 and min(v) > 0, "at least three values > 0")),
    "bench.foam_cells_across": _key("vector", [10, 20, 40], "bench: OpenFOAM cells across",
                                    (lambda v: len(v) >= 3 and min(v) >= MIN_ACROSS,
                                     f"at least three values >= {MIN_ACROSS}")),
    "bench.foam_surface_levels": _key("vector", [1, 2, 3], "bench, couette: quasi-static surface levels",
                                      (lambda v: len(v) >= 2 and min(v) >= 0, "at least two values >= 0")),
    "bench.overset_surface_levels": _key("vector", [1, 2], "bench, couette: overset surface levels",
                                         (lambda v: len(v) >= 2 and min(v) >= 0, "at least two values >= 0")),
    "stability.dt_factors": _key("vector", [0.5, 1.0, 2.0, 4.0, 8.0],
                                 "stability sweep: SPH time steps, as fractions of the stability limit",
                                 (lambda v: len(v) >= 1 and 0 < min(v) and max(v) <= 10, "values in (0, 10]")),
    "stability.sound_speed_factors": _key("vector", [5.0, 10.0, 20.0],
                                          "stability sweep: c0 / the scene's largest velocity",
                                          (lambda v: len(v) >= 1 and min(v) >= 1, "values >= 1")),
    "stability.decay_times": _key("float", 3.0, "stability sweep: simulated time of each run, in slowest "
                                  "viscous decay times", positive),
    "stability.overset_relaxations": _key("vector", [0.3, 1.0], "stability sweep: overset accelerationRelaxation "
                                          "values", (lambda v: len(v) >= 1 and 0 < min(v) and max(v) <= 1, "values in (0, 1]")),
    "stability.overset_density_ratios": _key("vector", [1.0, 3.0, 10.0], "stability sweep: overset particle / "
                                             "fluid density ratios", (lambda v: len(v) >= 1 and min(v) > 0, "values > 0")),
    "stability.overset_orbit_fraction": _key("float", 0.1, "stability sweep: simulated time of each overset run, "
                                             "in Jeffery periods", (lambda v: 0 < v <= 1, "in (0, 1]")),
    "outputs.write": _key("strings", ["velocity_vtk"], "what a run writes besides summary.json",
                          choices=OUTPUTS),
}


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text                     # bare words are strings: --set sph.wall_treatment=none


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    flat = {}
    for name, value in table.items():
        key = f"{prefix}{name}"
        if isinstance(value, dict):
            flat.update(_flatten(value, key + "."))
        else:
            flat[key] = value
    return flat


def _coerce(key: str, spec: Key, value: Any) -> tuple[Any, str | None]:
    bad = f"{key} = {value!r}: "
    if spec.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None, bad + "expected a number"
        value = float(value)
        if not math.isfinite(value):
            return None, bad + "expected a finite number"
    elif spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            return None, bad + "expected a whole number"
    elif spec.kind == "bool":
        if not isinstance(value, bool):
            return None, bad + "expected true or false"
    elif spec.kind == "str":
        if value not in spec.choices:
            return None, bad + f"expected one of {', '.join(spec.choices)}"
    elif spec.kind == "vector":
        if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                  for v in value):
            return None, bad + "expected a list of numbers"
        value = [float(v) for v in value]
    elif spec.kind == "strings":
        if not isinstance(value, list) or any(v not in spec.choices for v in value):
            return None, bad + f"expected a list drawn from {', '.join(spec.choices)}"
    if spec.check is not None and not spec.check(value):
        return None, bad + f"allowed: {spec.allowed}"
    return value, None


class Scene:
    """Validated scene values (SI) and the quantities both methods derive from them."""

    def __init__(self, values: dict[str, Any], name: str, given: set[str]):
        self.values = values
        self.name = name
        self.given = given          # keys the file or --set gave (the rest are defaults)

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    def get(self, key: str, default=None):
        return self.values.get(key, default)

    def with_values(self, overrides: dict[str, Any]) -> "Scene":
        """A validated copy with some dotted keys replaced (bench levels, calibration runs)."""
        raw = {k: v for k, v in self.values.items() if k in self.given}
        raw.update(overrides)
        return build(raw, self.name)

    # --- derived quantities -------------------------------------------------------------
    @property
    def nu(self) -> float:
        return self["fluid.viscosity"] / self["fluid.density"]

    @property
    def couette(self) -> bool:
        return self["flow.kind"] == "couette"

    @property
    def body_force(self) -> float:
        if self.couette:
            return 0.0
        if "flow.body_force" in self.values:
            return self["flow.body_force"]
        return analytic.body_force_for_reynolds(self["flow.reynolds"], self["channel.width"],
                                                self["channel.height"], self.nu)

    @property
    def u_mean(self) -> float:
        if self.couette:
            return 0.0
        return analytic.duct_mean_velocity(self["channel.width"], self["channel.height"],
                                           self.body_force, self.nu)

    @property
    def u_max(self) -> float:
        """Largest velocity in the scene: duct centreline, or the Couette plate speed."""
        if self.couette:
            return self["flow.shear_rate"] * self["channel.height"] / 2
        return float(analytic.duct_velocity(0.0, 0.0, self["channel.width"], self["channel.height"],
                                            self.body_force, self.nu))

    @property
    def reynolds(self) -> float:
        """Duct Re = U_mean D_h / nu; for Couette the particle Re_p = shear rate a^2 / nu."""
        if self.couette:
            return self["flow.shear_rate"] * self["particle.semi_axes"][0] ** 2 / self.nu
        return analytic.reynolds(self.u_mean, self["channel.width"], self["channel.height"], self.nu)

    @property
    def decay_time(self) -> float:
        if self.couette:
            return self["channel.height"] ** 2 / (math.pi**2 * self.nu)
        return analytic.slowest_decay_time(self["channel.width"], self["channel.height"], self.nu)

    @property
    def aspect_ratio(self) -> float:
        a, b, _ = self["particle.semi_axes"]
        return a / b

    @property
    def jeffery_period(self) -> float:
        return analytic.jeffery_period(self.aspect_ratio, self["flow.shear_rate"])

    @property
    def end_time(self) -> float:
        """run.end_time, or 40 decay times (duct), or twice the Jeffery time of the half orbits asked."""
        if self["run.end_time"] != AUTO:
            return self["run.end_time"]
        if self.couette:
            return self["run.half_orbits"] * self.jeffery_period
        return 40 * self.decay_time

    @property
    def h(self) -> float:
        return self["sph.smoothing_length"]

    @property
    def spacing(self) -> float:
        return self["sph.spacing"] if self["sph.spacing"] != AUTO else self.h / 3

    @property
    def sound_speed(self) -> float:
        factor = self["sph.sound_speed_factor"]
        if factor == AUTO:
            factor = COUETTE_SOUND_SPEED_FACTOR if self.couette else DUCT_SOUND_SPEED_FACTOR
        return factor * self.u_max

    @property
    def dt_limit(self) -> float:
        """Largest stable SPH time step.

        Morris et al. (1997) limits with smoothing length = cutoff/2 (LAMMPS Lucy kernel):
        acoustic 0.125 h/c0, viscous 0.031 h^2/nu, body force 0.18 sqrt(h/g); and a measured one,
        VISCOUS_ACOUSTIC nu/c0^2: once the kernel Reynolds number c0 h/nu passes about 20, fix sph
        grows a bulk density oscillation at the acoustic limit (README, "SPH stability").
        """
        hs = self.h / 2
        c0 = self.sound_speed
        limits = [0.25 * hs / c0, VISCOUS_ACOUSTIC * self.nu / c0**2, 0.125 * hs**2 / self.nu]
        if self.body_force > 0:
            limits.append(0.25 * math.sqrt(hs / self.body_force))
        return min(limits)

    @property
    def dt(self) -> float:
        return self["sph.dt"] if self["sph.dt"] != AUTO else self["sph.dt_factor"] * self.dt_limit

    @property
    def sph_periodic_length(self) -> float:
        if self["sph.periodic_length"] != AUTO:
            return self["sph.periodic_length"]
        return self["channel.length"] if self.has_particle else min(self["channel.length"], 3 * self.h)

    @property
    def has_particle(self) -> bool:
        return "particle.semi_axes" in self.values

    @property
    def smallest_gap(self) -> tuple[float, str]:
        """Narrowest fluid gap and what bounds it (channel side, particle-wall gap, particle images).

        A Couette particle tumbles in the x-z plane, so its gap to the plates is taken at the
        semi-major axis; in x and y its gap is to its own periodic images.
        """
        if self.couette:
            gap, where = self["channel.height"], "channel.height"
        else:
            gap, where = min((self["channel.width"], "channel.width"), (self["channel.height"], "channel.height"))
        if self.has_particle:
            extents = particle_extents(self["particle.semi_axes"], self["particle.axis"])
            centre = self["particle.center"]
            sizes = (self["channel.length"], self["channel.width"], self["channel.height"])
            if self.couette:
                reach = self["particle.semi_axes"][0]
                gaps = [centre[2] - reach, sizes[2] - centre[2] - reach,
                        sizes[0] - 2 * extents[0], sizes[1] - 2 * extents[1]]
            else:
                gaps = [g for axis in (1, 2) for g in (centre[axis] - extents[axis],
                                                       sizes[axis] - centre[axis] - extents[axis])]
            if min(gaps) < gap:
                gap, where = min(gaps), "particle.center"
        return gap, where

    def foam_cells(self) -> tuple[int, int]:
        """Cells along y and z: foam.cells_across on the smaller side, same size on the other."""
        across = self["foam.cells_across"]
        w, hgt = self["channel.width"], self["channel.height"]
        small = min(w, hgt)
        return max(across, round(across * w / small)), max(across, round(across * hgt / small))

    def summary(self) -> dict[str, Any]:
        return {"values": self.values, "derived": {
            "body_force": self.body_force, "u_mean": self.u_mean, "u_max": self.u_max,
            "reynolds": self.reynolds, "decay_time": self.decay_time, "end_time": self.end_time,
            "sph_spacing": self.spacing, "sph_sound_speed": self.sound_speed, "sph_dt": self.dt,
            "sph_dt_limit": self.dt_limit, "sph_periodic_length": self.sph_periodic_length}}


def particle_extents(semi_axes, axis) -> list[float]:
    """Half-extents along x, y, z of a spheroid with semi-axes (a, b, b) and major axis `axis`."""
    a, b, c = semi_axes
    norm = math.sqrt(sum(v * v for v in axis))
    e = [v / norm for v in axis]
    # for a spheroid, extent^2 along unit d = b^2 + (a^2 - b^2) (d . e)^2 (b = c required)
    return [math.sqrt(b * b + (a * a - b * b) * e[i] ** 2) for i in range(3)]


def _check_relations(scene: Scene, given: set[str]) -> list[str]:
    errors = []
    v = scene.values
    if v["flow.kind"] == "couette":
        for key in ("flow.reynolds", "flow.body_force"):
            if key in v:
                errors.append(f"{key} = {v[key]!r}: not used by flow.kind = 'couette' (give flow.shear_rate)")
        if "flow.shear_rate" not in v:
            errors.append("flow.shear_rate: missing, required by flow.kind = 'couette'")
        if "particle.semi_axes" not in v:
            errors.append("particle.semi_axes: missing, a couette scene measures a particle's rotation")
        if errors:
            return errors
    else:
        if "overset" in v["compare.methods"]:
            errors.append(f"compare.methods = {v['compare.methods']!r}: overset is for flow.kind = 'couette' only")
        if "flow.shear_rate" in v:
            errors.append(f"flow.shear_rate = {v['flow.shear_rate']!r}: only for flow.kind = 'couette'")
        if ("flow.reynolds" in v) == ("flow.body_force" in v):
            errors.append("flow: give exactly one of flow.reynolds or flow.body_force")
            return errors
        if "flow.body_force" in v and scene.reynolds > LAMINAR_RE_MAX:
            errors.append(f"flow.body_force = {v['flow.body_force']!r}: gives Re = {scene.reynolds:.4g}, "
                          f"allowed: Re <= {LAMINAR_RE_MAX:g} (laminar duct flow)")
    particle_keys = [k for k in given if k.startswith("particle.")]
    if particle_keys and not {"particle.semi_axes", "particle.center"} <= set(v):
        errors.append("particle: a particle needs both particle.semi_axes and particle.center")
    if scene.has_particle and "particle.center" in v:
        a, b, c = v["particle.semi_axes"]
        if not (a >= b and abs(b - c) <= 1e-12 * b):
            errors.append(f"particle.semi_axes = {v['particle.semi_axes']!r}: allowed: prolate [a, b, b] "
                          "with a >= b")
        else:
            extents = particle_extents(v["particle.semi_axes"], v["particle.axis"])
            sizes = (v["channel.length"], v["channel.width"], v["channel.height"])
            centre = v["particle.center"]
            for i, name in enumerate("xyz"):
                if not extents[i] < centre[i] < sizes[i] - extents[i]:
                    errors.append(f"particle.center = {centre!r}: the particle does not fit along {name}, "
                                  f"allowed: {extents[i]:.4g} < {name} < {sizes[i] - extents[i]:.4g} m")
                    break
    if errors:
        return errors
    gap, where = scene.smallest_gap
    if gap / scene.spacing < MIN_ACROSS:
        key = "sph.spacing" if "sph.spacing" in given else "sph.smoothing_length"
        errors.append(f"{key} = {v[key]!r}: leaves {gap / scene.spacing:.2f} particles across the "
                      f"smallest gap ({where}, {gap:.3g} m), allowed: at least {MIN_ACROSS}")
    if scene.spacing > scene.h:
        errors.append(f"sph.spacing = {scene.spacing!r}: allowed: <= sph.smoothing_length ({scene.h!r}) so "
                      "that each particle has neighbours")
    cells = scene.foam_cells()
    if not scene.has_particle and min(cells) < MIN_ACROSS:
        errors.append(f"foam.cells_across = {v['foam.cells_across']!r}: allowed: >= {MIN_ACROSS}")
    if not v["sph.stress_test"] and v["sph.dt_factor"] > 1:
        errors.append(f"sph.dt_factor = {v['sph.dt_factor']!r}: above the stability limit, allowed: in (0, 1] "
                      "(or set sph.stress_test = true to see the blow-up detected)")
    if "sph.dt" in given and v["sph.dt"] > scene.dt_limit and not v["sph.stress_test"]:
        errors.append(f"sph.dt = {v['sph.dt']!r}: above the stability limit, allowed: <= {scene.dt_limit:.4g} s "
                      f"(min of 0.125 h/c0, {VISCOUS_ACOUSTIC:g} nu/c0^2, 0.031 h^2/nu, 0.18 sqrt(h/g)); "
                      "sph.stress_test = true allows it")
    if scene.sph_periodic_length < 2 * scene.h + 0.5e-6 * 2:
        errors.append(f"sph.periodic_length = {scene.sph_periodic_length!r}: allowed: >= 2 h + 1 um "
                      "(kernel and neighbour skin)")
    return errors


def build(raw: dict[str, Any], name: str = "scene") -> Scene:
    """Validate a flat {dotted key: value} mapping into a Scene."""
    errors, values = [], {}
    for key in raw:
        if key not in SCHEMA:
            section = key.split(".")[0]
            near = [k for k in SCHEMA if k.startswith(section + ".")]
            hint = f"known {section} keys: {', '.join(near)}" if near else \
                f"known sections: {', '.join(sorted({k.split('.')[0] for k in SCHEMA}))}"
            errors.append(f"{key} = {raw[key]!r}: unknown key, {hint}")
    for key, spec in SCHEMA.items():
        if key in raw:
            value, error = _coerce(key, spec, raw[key])
            if error:
                errors.append(error)
            else:
                values[key] = value
        elif spec.default is None:
            errors.append(f"{key}: missing, required ({spec.doc})")
        elif spec.default != OPTIONAL:
            values[key] = spec.default
    if errors:
        raise SceneError(errors)
    scene = Scene(values, name, set(raw))
    errors = _check_relations(scene, scene.given)
    if errors:
        raise SceneError(errors)
    return scene


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    overrides = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key.strip():
            raise SceneError([f"--set {pair!r}: expected KEY=VALUE, e.g. --set channel.width=60e-6"])
        overrides[key.strip()] = _parse_value(text.strip())
    return overrides


def load(path: str | Path, overrides: list[str] = ()) -> Scene:
    path = Path(path)
    try:
        raw = _flatten(tomllib.loads(path.read_text()))
    except FileNotFoundError:
        raise SceneError([f"scene {str(path)!r}: no such file"]) from None
    except tomllib.TOMLDecodeError as error:
        raise SceneError([f"scene {str(path)!r}: not valid TOML ({error})"]) from None
    raw.update(parse_overrides(list(overrides)))
    return build(raw, path.stem)


def schema_table() -> str:
    """Markdown table of every scene key (for the README)."""
    rows = ["| key | default | allowed | meaning |", "|---|---|---|---|"]
    for key, spec in SCHEMA.items():
        if isinstance(spec.default, bool):
            default = str(spec.default).lower()
        elif spec.default is None or spec.default == OPTIONAL:
            default = "required" if spec.default is None else "optional"
        else:
            default = spec.default
        allowed = spec.allowed or (", ".join(spec.choices) if spec.choices else "")
        rows.append(f"| `{key}` | {default} | {allowed} | {spec.doc} |")
    return "\n".join(rows)
