"""Scene: the one description of a channel case that every method reads.

A scene is a TOML file in SI units. Its vocabulary (`SCHEMA`) is assembled from owners: the
keys every scene has (below), each scenario kind's section (a `Scene` subclass per
`flow.kind`, registered by subclassing) and each engine's settings (registered with
`register_keys`). `build()` validates everything before any engine starts; every bad value
gives one line naming the key, the value and what is allowed, and all such lines are reported
together in a `SceneError`.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar

MIN_ACROSS = 3              # particles or cells across the smallest gap


class InputError(ValueError):
    """Bad input found before any engine starts (scene keys, method-specific limits)."""


class SceneError(InputError):
    """One line per bad key; str() joins them."""

    def __init__(self, lines: list[str]):
        self.lines = lines
        super().__init__("\n".join(lines))


@dataclass(frozen=True)
class Key:
    kind: str                  # float, int, str, bool, vector, vectors, strings, path
    default: Any               # None = required, AUTO = derived from other keys, OPTIONAL = may be absent
    doc: str
    check: Callable[[Any], bool] | None = None
    allowed: str = ""
    choices: tuple | Callable[[], tuple] = ()

    @property
    def options(self) -> tuple:
        return tuple(self.choices()) if callable(self.choices) else self.choices


AUTO = "auto"
OPTIONAL = "optional"
OUTPUTS = ("velocity_vtk", "sph_particles", "foam_vtk", "trajectory_vtk", "sph_body")
MAX_SPEED = 150.0           # m/s: Mach 0.1 in water; a faster "liquid" flow is a unit slip
WATER = {"fluid.viscosity": 1e-3, "fluid.density": 1000.0}
FLOW_KEYS = ("flow.body_force", "flow.shear_rate", "flow.reynolds")

positive = (lambda v: v > 0, "> 0")
fraction = (lambda v: 0 < v <= 1, "in (0, 1]")


def key(kind, default, doc, rule=(None, ""), choices=()) -> Key:
    return Key(kind, default, doc, rule[0], rule[1], choices if callable(choices) else tuple(choices))


SCHEMA: dict[str, Key] = {}
KINDS: dict[str, type["Scene"]] = {}
METHODS: list[str] = []          # engine names, filled by core.engine as engines register


def register_keys(keys: dict[str, Key]) -> None:
    """Add an owner's keys (a scenario's section, an engine's settings) to the schema; kinds that
    share a key (the duct's flow keys, with and without a particle) register the same Key."""
    clash = {k for k in keys if k in SCHEMA and SCHEMA[k] is not keys[k]}
    if clash:
        raise ValueError(f"scene keys registered twice: {sorted(clash)}")
    SCHEMA.update(keys)


register_keys({
    "channel.width": key("float", None, "lateral size W along y [m]", positive),
    "channel.height": key("float", None, "vertical size H along z [m]", positive),
    "channel.length": key("float", None, "periodic length L along x [m]", positive),
    "fluid.density": key("float", 1000.0, "rho [kg/m^3]", positive),
    "fluid.viscosity": key("float", 1e-3, "dynamic viscosity mu [Pa s]", positive),
    "flow.kind": key("str", "duct", "the scenario", choices=lambda: tuple(KINDS)),
    "particle.semi_axes": key("vector", OPTIONAL, "prolate semi-axes [a, b, b] [m], a >= b",
                              (lambda v: len(v) == 3 and min(v) > 0, "three values > 0")),
    "particle.center": key("vector", OPTIONAL, "centre [x, y, z] from the channel corner [m]",
                           (lambda v: len(v) == 3, "three values")),
    "particle.axis": key("vector", [1.0, 0.0, 0.0], "direction of the major axis",
                         (lambda v: len(v) == 3 and any(v), "three values, not all zero")),
    "particle.density": key("float", AUTO, "particle density [kg/m^3] (auto: neutrally buoyant)", positive),
    "run.end_time": key("float", AUTO, "longest simulated time [s] (auto: set by the scenario)", positive),
    "compare.methods": key("strings", ["foam", "sph"], "methods `xcheck compare` and `xcheck bench` run, in "
                           "order (each must support the scene's flow.kind)", choices=lambda: tuple(METHODS)),
    "outputs.write": key("strings", ["velocity_vtk"], "what a run writes besides summary.json", choices=OUTPUTS),
})


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text                     # bare words are strings: --set sph.wall_treatment=none


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    flat = {}
    for name, value in table.items():
        dotted = f"{prefix}{name}"
        if isinstance(value, dict):
            flat.update(_flatten(value, dotted + "."))
        else:
            flat[dotted] = value
    return flat


def _coerce(name: str, spec: Key, value: Any) -> tuple[Any, str | None]:
    bad = f"{name} = {value!r}: "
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
    elif spec.kind == "path":
        if not isinstance(value, str) or not Path(value).is_file():
            return None, bad + "expected the path of an existing file"
    elif spec.kind == "str":
        if value not in spec.options:
            return None, bad + f"expected one of {', '.join(spec.options)}"
    elif spec.kind == "vector":
        if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                  for v in value):
            return None, bad + "expected a list of numbers"
        value = [float(v) for v in value]
    elif spec.kind == "vectors":
        if not isinstance(value, list) or not all(isinstance(row, list) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in row) for row in value):
            return None, bad + "expected a list of lists of numbers"
        value = [[float(v) for v in row] for row in value]
    elif spec.kind == "strings":
        if not isinstance(value, list) or any(v not in spec.options for v in value):
            return None, bad + f"expected a list drawn from {', '.join(spec.options)}"
    if spec.check is not None and not spec.check(value):
        return None, bad + f"allowed: {spec.allowed}"
    return value, None


def particle_extents(semi_axes, axis) -> list[float]:
    """Half-extents along x, y, z of a spheroid with semi-axes (a, b, b) and major axis `axis`."""
    a, b, _ = semi_axes
    norm = math.sqrt(sum(v * v for v in axis))
    e = [v / norm for v in axis]
    # for a spheroid, extent^2 along unit d = b^2 + (a^2 - b^2) (d . e)^2 (b = c required)
    return [math.sqrt(b * b + (a * a - b * b) * e[i] ** 2) for i in range(3)]


class Scene:
    """Validated scene values (SI) and the quantities every method derives from them.

    A scenario kind subclasses this with `kind=...` (which registers it for `flow.kind`) and
    states its section (`keys`), the defaults it changes in other sections (`defaults`), the
    axes its walls bound (`walls`), the observable it asks of an engine (`observable`), its
    cross-key rules, derived scales and reference, and how it judges and reports runs.
    """
    kind: ClassVar[str] = ""
    doc: ClassVar[str] = ""
    observable: ClassVar[str] = ""
    keys: ClassVar[dict[str, Key]] = {}
    defaults: ClassVar[dict[str, Any]] = {}
    walls: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, kind: str | None = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if kind:
            cls.kind = kind
            register_keys(cls.keys)
            KINDS[kind] = cls

    def __init__(self, values: dict[str, Any], name: str, given: set[str]):
        self.values = values
        self.name = name
        self.given = given          # keys the file or --set gave (the rest are defaults)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def get(self, name: str, default=None):
        return self.values.get(name, default)

    def with_values(self, overrides: dict[str, Any]) -> "Scene":
        """A validated copy with some dotted keys replaced (bench levels, calibration runs)."""
        raw = {k: v for k, v in self.values.items() if k in self.given}
        raw.update(overrides)
        return build(raw, self.name)

    # --- quantities every scenario has -----------------------------------------------------
    @property
    def nu(self) -> float:
        return self["fluid.viscosity"] / self["fluid.density"]

    @property
    def has_particle(self) -> bool:
        return "particle.semi_axes" in self.values

    @property
    def aspect_ratio(self) -> float:
        a, b, _ = self["particle.semi_axes"]
        return a / b

    @property
    def sizes(self) -> tuple[float, float, float]:
        return self["channel.length"], self["channel.width"], self["channel.height"]

    body_force = 0.0            # driving acceleration along x [m/s^2]
    wall_speed = 0.0            # walls normal to z move at -+ this along x [m/s]

    @property
    def u_max(self) -> float:
        """Largest velocity of the undisturbed flow [m/s]."""
        raise NotImplementedError

    @property
    def decay_time(self) -> float:
        """e-folding time of the slowest viscous mode: the start-up and steady-state clock [s]."""
        raise NotImplementedError

    @property
    def reynolds(self) -> float:
        raise NotImplementedError

    def auto_end_time(self) -> float:
        raise NotImplementedError

    @property
    def end_time(self) -> float:
        return self["run.end_time"] if self["run.end_time"] != AUTO else self.auto_end_time()

    def particle_gaps(self) -> list[float]:
        """The particle's gaps to the walls and to its periodic images (none without a particle)."""
        if not self.has_particle:
            return []
        extents = particle_extents(self["particle.semi_axes"], self["particle.axis"])
        centre, gaps = self["particle.center"], []
        for axis, size in enumerate(self.sizes):
            if "xyz"[axis] in self.walls:
                gaps += [centre[axis] - extents[axis], size - centre[axis] - extents[axis]]
            else:
                gaps.append(size - 2 * extents[axis])
        return gaps

    @property
    def smallest_gap(self) -> tuple[float, str]:
        """Narrowest fluid gap and what bounds it: a walled channel side, or the particle."""
        sides = [(self.sizes[i], f"channel.{('length', 'width', 'height')[i]}")
                 for i in range(3) if "xyz"[i] in self.walls]
        gap, where = min(sides)
        gaps = self.particle_gaps()
        if gaps and min(gaps) < gap:
            gap, where = min(gaps), "particle.center"
        return gap, where

    def speed_rule(self) -> list[str]:
        """A flow faster than any incompressible liquid flow, blamed on the key that caused it: a fluid
        property more than 10x from water's (the one furthest off), else the key that drives the flow."""
        speed = self.u_max
        if speed <= MAX_SPEED:
            return []
        off = {k: abs(math.log10(self[k] / water)) for k, water in WATER.items() if k in self.given}
        blame = max(off, key=off.get) if off and max(off.values()) > 1 else \
            next((k for k in FLOW_KEYS if k in self.given), "fluid.viscosity")
        return [f"{blame} = {self.values[blame]!r}: gives a largest flow velocity of {speed:.3g} m/s, allowed: "
                f"<= {MAX_SPEED:g} m/s (Mach 0.1 in water; faster is no incompressible liquid flow: check the units)"]

    def rules(self) -> list[str]:
        """Cross-key rules of every scene (a plausible flow speed; a particle that is complete, prolate
        and fits)."""
        v = self.values
        speed = self.speed_rule()
        if speed:
            return speed
        if any(k.startswith("particle.") for k in self.given) and not {"particle.semi_axes", "particle.center"} <= set(v):
            return ["particle: a particle needs both particle.semi_axes and particle.center"]
        if self.has_particle:
            a, b, c = v["particle.semi_axes"]
            if not (a >= b and abs(b - c) <= 1e-12 * b):
                return [f"particle.semi_axes = {v['particle.semi_axes']!r}: allowed: prolate [a, b, b] with a >= b"]
            extents = particle_extents(v["particle.semi_axes"], v["particle.axis"])
            centre = v["particle.center"]
            for i, name in enumerate("xyz"):
                if not extents[i] < centre[i] < self.sizes[i] - extents[i]:
                    return [f"particle.center = {centre!r}: the particle does not fit along {name}, "
                            f"allowed: {extents[i]:.4g} < {name} < {self.sizes[i] - extents[i]:.4g} m"]
        return []

    def cases(self) -> list[tuple[str, dict[str, Any]]]:
        """(label, overrides) of the independent runs a scene is made of (the positions of a lift
        line); none for a scene that is one run."""
        return []

    def bench_scene(self) -> "Scene":
        """The scene the bench refines and the stability sweep stresses (a lift line: one position)."""
        return self

    def derived(self) -> dict[str, Any]:
        return {"u_max": self.u_max, "reynolds": self.reynolds, "decay_time": self.decay_time,
                "end_time": self.end_time, "body_force": self.body_force}

    def summary(self) -> dict[str, Any]:
        return {"kind": self.kind, "values": self.values, "derived": self.derived()}


def build(raw: dict[str, Any], name: str = "scene") -> Scene:
    """Validate a flat {dotted key: value} mapping into the Scene of its flow.kind."""
    errors, values = [], {}
    kind_value = raw.get("flow.kind", SCHEMA["flow.kind"].default)
    cls = KINDS.get(kind_value)
    for dotted in raw:
        if dotted not in SCHEMA:
            section = dotted.split(".")[0]
            near = [k for k in SCHEMA if k.startswith(section + ".")]
            hint = f"known {section} keys: {', '.join(near)}" if near else \
                f"known sections: {', '.join(sorted({k.split('.')[0] for k in SCHEMA}))}"
            errors.append(f"{dotted} = {raw[dotted]!r}: unknown key, {hint}")
    others = {k for other in KINDS.values() if other is not cls for k in other.keys} - set(cls.keys if cls else ())
    for dotted, spec in SCHEMA.items():
        if dotted in others and dotted not in raw:
            continue                    # another kind's section
        if dotted in raw:
            value, error = _coerce(dotted, spec, raw[dotted])
            if error:
                errors.append(error)
            else:
                values[dotted] = value
        elif cls is not None and dotted in cls.defaults:
            values[dotted] = cls.defaults[dotted]
        elif spec.default is None:
            errors.append(f"{dotted}: missing, required ({spec.doc})")
        elif spec.default != OPTIONAL:
            values[dotted] = spec.default
    if errors or cls is None:
        raise SceneError(errors)
    foreign = [k for k in raw if k not in cls.keys and any(k in other.keys for other in KINDS.values())]
    errors = [f"{k} = {values[k]!r}: not used by flow.kind = {cls.kind!r}" for k in foreign]
    scene = cls(values, name, set(raw))
    errors = errors or scene.rules()
    if errors:
        raise SceneError(errors)
    return scene


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    overrides = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep or not name.strip():
            raise SceneError([f"--set {pair!r}: expected KEY=VALUE, e.g. --set channel.width=60e-6"])
        overrides[name.strip()] = _parse_value(text.strip())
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
    """Markdown table of every scene key (for docs/scenes.md), then each kind's changed defaults."""
    rows = ["| key | default | allowed | meaning |", "|---|---|---|---|"]
    for dotted, spec in SCHEMA.items():
        if isinstance(spec.default, bool):
            default = str(spec.default).lower()
        elif spec.default is None or spec.default == OPTIONAL:
            default = "required" if spec.default is None else "optional"
        else:
            default = spec.default
        allowed = spec.allowed or ", ".join(spec.options)
        doc = spec.doc
        if dotted == "flow.kind":
            doc = "; ".join(f"{k}: {c.doc}" for k, c in KINDS.items())
        changed = [f"{k}: {c.defaults[dotted]}" for k, c in KINDS.items() if dotted in c.defaults]
        if changed:
            doc += f" (default by flow.kind: {', '.join(changed)})"
        rows.append(f"| `{dotted}` | {default} | {allowed} | {doc} |")
    return "\n".join(rows)
