"""SPH engine: scene -> LAMMPS deck (units micro) -> `lmp` from the PyPI wheel -> record + observable.

One module per observable, each with its deck beside it, on the shared ones:
- `deck` (the settings a scene implies, the lattice, the deck's variable header),
- `lammps` (running `lmp`, the log parser, the outcome), `bodies` (lattice bodies and their calibration);
- `field` (`channel.lmp`: steady flow, then the velocity samples; also the wall calibration's plates),
  `rotation` (`couette.lmp`: a spheroid between moving plates, stopped after the half orbits asked),
  `lift` (`lift.lmp`: a held body's lateral force, stopped at the standard error asked),
  `migration` (`migration.lmp`: a free body carried down the duct, stopped once it has focused).
The watched decks stop when their watcher writes the stop file; all halt on a blow-up.
This module is the engine the studies see: its scene keys, its checks, and the throughput probe.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

from core import process
from core.engine import Engine
from core.record import Failed
from core.scene import AUTO, MIN_ACROSS, SceneError, key, positive
from sph_case import field, lift, migration, plugin, rotation, walls
from sph_case.deck import (NEIGHBOUR_SKIN, SKIN_M, VISCOUS_ACOUSTIC, corrected, dt, dt_limit, h, layout, periodic_length,
                           sound_speed, spacing)
from sph_case.lammps import deck_command

# atom-steps per second per core, for --plan: scenes/migration_sphere.toml (54 560 atoms) on 2 ranks of the
# 2-core machine measured 0.50 M atom-steps/s (docs/migration.md; an earlier session's machine, 1.7 M)
PLAN_THROUGHPUT = 0.25e6
# the largest density change the viscous pressure may cause, nu U_max / (c0^2 H/2) (Morris et al. 1997's delta):
# at a low Re the scene's c0 = factor x U_max leaves the viscous stress, not the inertia, compressing the
# fluid (the shipped scenes: 0.03-0.3%; the lift scene at Re = 1 with the factor 10: 1.3%)
VISCOUS_COMPRESSION = 0.01
# LAMMPS' own memory count, per atom with its ghosts: 0.86 kB on migration_prolate, 0.99 kB on migration_sphere
# (2 ranks, "Per MPI rank memory allocation")
BYTES_PER_ATOM = 1.0e3
OBSERVABLES = {"field": field, "rotation": rotation, "force": lift, "trajectory": migration}   # each writes its deck, runs it

PROBE = """
# xcheck throughput probe: pairs inside the kernel against the pairs the neighbour list holds
compute         inside all coord/atom cutoff ${h}
compute         inside_sum all reduce sum c_inside
run             0
print           "XCHECK pairs inside $(c_inside_sum/2)"
"""
LOOP = re.compile(r"Loop time of (\S+) on \d+ procs for (\d+) steps with (\d+) atoms")
LISTED = re.compile(r"Total # of neighbors = (\d+)")
INSIDE = re.compile(r"^XCHECK pairs inside (\S+)", re.M)


def throughput(scene, run_dir: Path, np_ranks: int = 1, steps: int = 500) -> dict:
    """Atom-steps per second of the scene's own deck over `steps` steps, and the fraction of the
    neighbour list's pairs that fall inside the kernel (the rest is the skin's cost)."""
    deck, lay, _ = OBSERVABLES[scene.observable].write_deck(scene, run_dir)
    deck.write_text(deck.read_text() + PROBE)
    overrides = ("-var", "check_every", str(steps), "-var", "max_chunks", "1", "-var", "sample_steps", "0")
    rc = process.run(deck_command(deck, np_ranks, overrides), run_dir, "screen.txt")
    text = (run_dir / "log.lammps").read_text(errors="replace")
    if rc != 0 or not INSIDE.search(text):
        raise Failed(f"throughput probe of {scene.name} failed (see {run_dir / 'log.lammps'})")
    seconds, n_steps, atoms = max(((float(t), int(n), int(a)) for t, n, a in LOOP.findall(text)), key=lambda r: r[1])
    listed, inside = int(LISTED.findall(text)[-1]), float(INSIDE.search(text)[1])
    (run_dir / "field.dump").unlink(missing_ok=True)
    return {"scene": scene.name, "ranks": np_ranks, "atoms": atoms, "steps": n_steps, "seconds": seconds,
            "atom_steps_per_s": n_steps * atoms / seconds, "pairs_listed": listed, "pairs_inside": inside,
            "inside_fraction": inside / listed, "skin_m": NEIGHBOUR_SKIN * h(scene)}



class Sph(Engine, method="sph"):
    labels = {"field": "SPH (LAMMPS)", "rotation": "SPH (LAMMPS)", "force": "SPH (LAMMPS)", "trajectory": "SPH (LAMMPS)"}
    keys = {
        "sph.smoothing_length": key("float", 2e-6, "Lucy kernel cutoff h [m]", positive),
        "sph.spacing": key("float", AUTO, "lattice spacing dx [m] (auto: h/3)", positive),
        "sph.sound_speed_factor": key("float", 10.0, "c0 = factor x the scene's largest velocity",
                                      (lambda v: v >= 1, ">= 1")),
        "sph.dt_factor": key("float", 1.0, "time step as a fraction of the stability limit (up to 10 with "
                             "sph.stress_test)", (lambda v: 0 < v <= 10, "in (0, 1], or (0, 10] with sph.stress_test = true")),
        "sph.stress_test": key("bool", False, "allow time steps above the stability limit, to see the blow-up "
                               "detected (stability sweeps)"),
        "sph.dt": key("float", AUTO, "time step [s] (auto: dt_factor x stability limit)", positive),
        "sph.wall_treatment": key("str", "calibrated", "calibrated: walls moved in by the measured offset; none: "
                                  "stock walls", choices=("calibrated", "none")),
        "sph.viscosity_treatment": key("str", "calibrated", "calibrated: the deck's viscosity divided by the "
                                       "measured effective/nominal ratio of Morris' term at this h/dx; none: as is",
                                       choices=("calibrated", "none")),
        "sph.body_treatment": key("str", "lattice", "lattice: the body is the lattice sites inside the nominal "
                                  "surface; calibrated: inside a surface grown so that the lattice body plus the "
                                  "calibrated body offset (sph_case/body_offset.json) has the nominal size",
                                  choices=("calibrated", "lattice")),
        "sph.body_pairs": key("str", "excluded", "interacting: the pair forces between particles of the rigid body "
                              "are computed (Morris' viscous term then vanishes on each body particle in a rigid "
                              "rotation); excluded: left out (the pressure forces cancel inside a rigid body)",
                              choices=("interacting", "excluded")),
        "sph.density_filter": key("str", "none", "none: the density as the continuity equation integrates it; "
                                  "shepard: each fluid particle's density replaced by its Shepard kernel average "
                                  "every sph.filter_every steps (the fix sph/regularise of sph_case/plugins/); "
                                  "shepard_walls: the wall particles' too (the body's left to keep its calibrated "
                                  "size); shepard_all: the wall and body particles' too; summation: each fluid particle's density set to its "
                                  "kernel sum (a gap in the particles' arrangement lowers it)",
                                  choices=("none", "shepard", "shepard_walls", "shepard_all", "summation")),
        "sph.particle_shift": key("str", "none", "none: fluid particles move with their velocity only; fickian: each "
                                  "also moved down the gradient of the kernel concentration every sph.filter_every "
                                  "steps (the plugin's fix sph/regularise)", choices=("none", "fickian")),
        "sph.shift_coefficient": key("float", 0.04, "the particle shift's diffusion coefficient per call, x h^2 "
                                     "(sph.particle_shift)", (lambda v: 0 < v <= 0.2, "in (0, 0.2]")),
        "sph.filter_every": key("int", 20, "steps between two calls of the density filter and the particle shift",
                                (lambda v: v >= 1, ">= 1")),
        "sph.remesh_every": key("float", 0.0, "a duct's or a sphere's run (flow.kind = duct, lift or migration) put "
                                "back on its starting places (sph.initial_disorder's, if jittered) this often [s], in "
                                "whole stop-check chunks (a chunk shortened to it, in whole samples, where it is "
                                "shorter; a duct's steady tolerance then asked of each chunk in proportion): the "
                                "fluid's velocities and densities fitted onto them, the body re-made about its centre "
                                "with its rigid motion (sph_case/remesh.py); 0: never",
                                (lambda v: v >= 0, ">= 0")),
        "sph.initial_disorder": key("float", 0.0, "the fluid particles jittered at the start, at random by up to this "
                                    "fraction of the spacing along each axis (0: the lattice; a check of how much a "
                                    "result owes to the particles' arrangement)", (lambda v: 0 <= v <= 0.3, "in [0, 0.3]")),
        "sph.periodic_length": key("float", AUTO, "x-length of the SPH box [m] (auto: channel.length with a "
                                   "particle, else 3 h, enough for x-invariant flow)", positive),
        "bench.sph_refinements": key("vector", [1.5, 1.0, 0.75], "bench: SPH spacing and h scaled by these "
                                     "factors (h/dx kept)", (lambda v: len(v) >= 3 and min(v) > 0, "at least three values > 0")),
        "stability.dt_factors": key("vector", [0.5, 1.0, 2.0, 4.0, 8.0], "stability sweep: SPH time steps, as "
                                    "fractions of the stability limit",
                                    (lambda v: len(v) >= 1 and 0 < min(v) and max(v) <= 10, "values in (0, 10]")),
        "stability.sound_speed_factors": key("vector", [5.0, 10.0, 20.0], "stability sweep: c0 / the scene's "
                                             "largest velocity", (lambda v: len(v) >= 1 and min(v) >= 1, "values >= 1")),
        "stability.decay_times": key("float", 3.0, "stability sweep: simulated time of each SPH run, in slowest "
                                     "viscous decay times", positive),
    }

    def check(self, scene) -> None:
        """The SPH path's limits, before it starts: resolution of the smallest gap, the time step,
        the wall calibration's range, and neutral buoyancy (every SPH particle carries the
        fluid's mass)."""
        v, given, errors = scene.values, scene.given, []
        gap, where = scene.smallest_gap
        dx = spacing(scene)
        if scene.observable in ("force", "trajectory"):
            # body particles sit dx/2 inside the surface, wall particles dx/2 outside the wall plane:
            # beyond a gap of h - dx they are out of each other's kernel (the limit for the wall gap)
            errors += scene.refuse_closer_than(h(scene) - dx, f"the SPH kernel's reach h - dx for sph.smoothing_length = "
                                               f"{h(scene):g} m, sph.spacing = {dx:.4g} m (a body particle would "
                                               "interact with wall particles)")
            gap, where = min((scene.sizes[i], f"channel.{('width', 'height')[i - 1]}") for i in (1, 2))
        if scene.observable == "force" and scene.tumbles:
            errors.append(f"particle.axis = {v['particle.axis']!r}: SPH's held lift of a tumbling prolate is not built "
                          "(its average needs whole orbits, longer than a lift run), allowed: the vorticity axis "
                          "(logrolling), or compare.methods = ['foam']")
        if gap / dx < MIN_ACROSS:
            name = "sph.spacing" if "sph.spacing" in given else "sph.smoothing_length"
            errors.append(f"{name} = {v[name]!r}: leaves {gap / dx:.2f} particles across the smallest gap "
                          f"({where}, {gap:.3g} m), allowed: at least {MIN_ACROSS}")
        if dx > h(scene):
            errors.append(f"sph.spacing = {dx!r}: allowed: <= sph.smoothing_length ({h(scene)!r}) so that each "
                          "particle has neighbours")
        if not v["sph.stress_test"] and v["sph.dt_factor"] > 1:
            errors.append(f"sph.dt_factor = {v['sph.dt_factor']!r}: above the stability limit, allowed: in (0, 1] "
                          "(or set sph.stress_test = true to see the blow-up detected)")
        if "sph.dt" in given and v["sph.dt"] > dt_limit(scene) and not v["sph.stress_test"]:
            errors.append(f"sph.dt = {v['sph.dt']!r}: above the stability limit, allowed: <= {dt_limit(scene):.4g} s "
                          f"(min of 0.125 h/c0, {VISCOUS_ACOUSTIC:g} nu/c0^2, 0.031 h^2/nu, 0.18 sqrt(h/g)); "
                          "sph.stress_test = true allows it")
        c0 = sound_speed(scene)
        compression = scene.nu * scene.u_max / (c0**2 * scene["channel.height"] / 2)
        if compression > VISCOUS_COMPRESSION and not v["sph.stress_test"]:
            least = v["sph.sound_speed_factor"] * math.sqrt(compression / VISCOUS_COMPRESSION)   # compression ~ 1/c0^2
            errors.append(f"sph.sound_speed_factor = {v['sph.sound_speed_factor']!r}: c0 = {c0:.3g} m/s lets "
                          f"the viscous pressure change the density by {compression:.2%} (nu U_max / (c0^2 H/2), at this "
                          f"Re), allowed: >= {math.ceil(least * 10) / 10:g} (Morris et al.'s 1%), or sph.stress_test = true")
        if periodic_length(scene) < 2 * h(scene) + 2 * SKIN_M:
            errors.append(f"sph.periodic_length = {periodic_length(scene)!r}: allowed: >= 2 h + 1 um "
                          "(kernel and neighbour skin)")
        if (scene.has_particle and v["sph.body_treatment"] == "calibrated"
                and walls.body_offset(h(scene), dx, scene["particle.semi_axes"][1]) is None):
            errors.append(f"sph.body_treatment = 'calibrated': h/dx = {h(scene) / dx:.3g} has no body calibration "
                          f"({walls.BODY_TABLE.name}; `xcheck calibrate-bodies`), allowed: set sph.body_treatment=lattice")
        if v["sph.remesh_every"] > 0 and (scene.observable not in ("field", "force", "trajectory")
                                          or scene.has_particle and len(set(v["particle.semi_axes"])) > 1):
            errors.append(f"sph.remesh_every = {v['sph.remesh_every']!r}: only a duct or a sphere (flow.kind = duct, "
                          "lift or migration) is remeshed (the body is re-made in its starting orientation, which "
                          "would undo a spheroid's turn), allowed: 0")
        density = v.get("particle.density", AUTO)
        if scene.has_particle and density != AUTO and density != v["fluid.density"]:
            errors.append(f"particle.density = {density!r}: the SPH path models neutrally buoyant particles only, "
                          f"allowed: auto or {v['fluid.density']!r} (fluid.density)")
        if errors:
            raise SceneError(errors)
        lay = layout(scene)             # and the wall calibration's range
        sizes = ["channel.width", "channel.height", "sph.spacing" if "sph.spacing" in given else "sph.smoothing_length"]
        settings = ", ".join(f"{k} = {v[k]!r}" for k in sizes) + f" (periodic length {periodic_length(scene):.3g} m)"
        refusal = process.memory_refusal(settings, lay.atoms, "SPH atoms", BYTES_PER_ATOM, "LAMMPS' own count")
        if refusal:
            raise SceneError([refusal])
        if corrected(scene):
            plugin.check()              # the deck's fix sph/regularise: built, current, loadable

    def run(self, scene, run_dir, np_ranks=1, say=print, resume=False):
        if resume:
            return migration.run(scene, run_dir, np_ranks, say, resume=True)
        return OBSERVABLES[scene.observable].run(scene, run_dir, np_ranks, say)

    def plan(self, scene) -> dict:
        """Atoms, time step and steps to run.end_time (an upper bound where the run stops on a
        criterion), and the core-hours they take at the measured PLAN_THROUGHPUT (a remesh's time not
        counted); for a free particle, whether a turn in place keeps it the kernel's reach from the walls."""
        lay, step = layout(scene), dt(scene)
        steps = math.ceil(scene.end_time / step)
        out = {"atoms": lay.atoms, "dt_s": step, "steps_to_end_time": steps,
               "core_hours_to_end_time": lay.atoms * steps / PLAN_THROUGHPUT / 3600,
               "core_hours_per_simulated_ms": lay.atoms * 1e-3 / step / PLAN_THROUGHPUT / 3600,
               "throughput_per_core": PLAN_THROUGHPUT}
        if scene.observable == "trajectory":
            # a turning particle sweeps the sphere of its semi-major axis: a gap below the kernel's reach
            # there is under-resolved (the scaled campaign's 12.8 um prolate passed the wall at 0.22 um)
            sweep = min(min(scene.wall_gaps([axes[0]] * 3, centre)) for axes, centre in scene.releases())
            reach = h(scene) - spacing(scene)
            out.update(sweep_wall_gap_m=sweep, kernel_reach_m=reach, sweep_resolved="yes" if sweep >= reach else "no")
        return out

    def resumes(self, scene, run_dir) -> bool:
        """A migration run continues from its newest checkpoint (one it cannot go on from is refused)."""
        return scene.observable == "trajectory" and migration.resumable_checkpoint(scene, run_dir) is not None

    def bench_levels(self, scene):
        return [(f"dx{spacing(scene) * f * 1e6:.3g}um",
                 {"sph.spacing": spacing(scene) * f, "sph.smoothing_length": h(scene) * f}, spacing(scene) * f)
                for f in scene["bench.sph_refinements"]]

    def stability_sweep(self, scene):
        return {"column": ("sph.dt_factor", scene["stability.dt_factors"]),
                "row": ("sph.sound_speed_factor", scene["stability.sound_speed_factors"]),
                "fixed": {"sph.stress_test": True, "run.end_time": scene["stability.decay_times"] * scene.decay_time},
                "note": f"Each run: {scene['stability.decay_times']:g} slowest decay times; a blow-up is detected by "
                        "the deck's fix halt (fluid density spread past 10% or a lost atom) or NaN in the thermo "
                        "output. The time step is a multiple of the stability limit min(0.125 h/c0, 2.5 nu/c0^2, "
                        "0.031 h^2/nu, 0.18 sqrt(h/g)); the sound speed a multiple of the scene's largest velocity."}
