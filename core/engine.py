"""The engine interface every method implements, and the registry the studies ask.

An engine (SPH, the steady mesh solves, overset, ...) subclasses `Engine` with `method=...`,
which registers it under that name and adds its settings to the scene schema. It states which
observables it can produce (`labels`: observable -> the name the report gives it), checks a
scene before anything starts, and runs it, returning the record and the raw observable:
  "field":    {"points": (N, 2) cross-section coordinates [m], "u": (N,) streamwise velocity [m/s]}
              and "samples": "particles" (with "kernel" and "spacing" [m]) or "cells"
  "rotation": a time series {"t", "phi", "rate"[, "settle"]} of a free body, or a table
              {"phi", "rate"} of torque-free rates at fixed orientations.
  "trajectory": a free body's time series {"t", "centre" (N, 3; x unwrapped), "velocity",
              "axis" (unit major axis), "omega" (angular velocity), ...} in SI.
  "force":    the mean force [N] on a body held at the scene's one position, free along x and
              in rotation: {"force": (3,), "force_error": uncertainty of its line component,
              "uncertainty": what that is (a standard error, a mesh change)}.
A scenario that asks for "force" gives its line (`line_axis`), the free spin axis (`spin_axis`),
`lift_scale`, `radius`, `undisturbed(centre)` (the first guess of the free motion) and its stop
settings (lift.*). One that asks for "trajectory" gives `focused(t, centre)` (its stop),
`focus_window`, `sample_interval`, `checkpoint_interval`, `undisturbed(centre)` and `refuse_closer_than`.
A scenario that asks for "field" gives `steady_tolerance` (the stop condition); one that asks
for "rotation" gives `half_orbits` and `jeffery_period`; every scene gives its walls, wall
speed, body force, velocity, time scales and end time (core.scene.Scene).
Bench and stability levels are data an engine declares: which of its keys to refine or sweep.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, ClassVar

from core import scene as scenes
from core.record import RunRecord

ENGINES: dict[str, "Engine"] = {}


class Engine:
    method: ClassVar[str] = ""
    labels: ClassVar[dict[str, str]] = {}           # observable -> label in reports
    keys: ClassVar[dict[str, scenes.Key]] = {}

    def __init_subclass__(cls, method: str | None = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if method:
            cls.method = method
            scenes.register_keys(cls.keys)
            scenes.METHODS.append(method)
            ENGINES[method] = cls()

    def supports(self, scene) -> bool:
        return scene.observable in self.labels

    def label(self, scene) -> str:
        return self.labels[scene.observable]

    def check(self, scene) -> None:
        """Raise an InputError (one line per problem) for what only this engine can judge."""

    def run(self, scene, run_dir: Path, np_ranks: int = 1,
            say: Callable[[str], None] = print, resume: bool = False) -> tuple[RunRecord, Any]:
        """Run the scene's observable; (record, raw observable or None if the run did not finish).
        `resume` (only where `resumes` said so): continue from the checkpoint in run_dir."""
        raise NotImplementedError

    def plan(self, scene) -> dict[str, Any] | None:
        """What a run of the scene would cost, before it starts (`xcheck run --plan`): sizes, steps,
        an estimate of core-hours; None where the engine cannot say."""
        return None

    def resumes(self, scene, run_dir: Path) -> bool:
        """Whether an unfinished run of this scene in run_dir can continue from a checkpoint."""
        return False

    def bench_levels(self, scene) -> list[tuple[str, dict[str, Any], float]]:
        """(label, scene overrides, resolution length [m]) of each refinement level, coarse first."""
        return []

    def stability_sweep(self, scene) -> dict[str, Any] | None:
        """This engine's stability sweep, or None: {"column": (key, values), "row": (key, values),
        "fixed": overrides of every run (its length, a stress-test switch), "note": how a blow-up is
        detected}."""
        return None


def check(scene, methods) -> None:
    """Refuse, before anything starts, a method that is unknown, does not support the scene's
    kind, or finds fault with the scene."""
    for method in methods:
        engine = ENGINES.get(method)
        if engine is None or not engine.supports(scene):
            allowed = ", ".join(m for m, e in ENGINES.items() if e.supports(scene))
            raise scenes.InputError(f"method {method!r}: not for flow.kind = {scene.kind!r}, allowed: {allowed}")
    for method in methods:
        ENGINES[method].check(scene)
