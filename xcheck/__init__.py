"""xcheck: cross-check SPH (LAMMPS) against mesh CFD (OpenFOAM) on one microchannel scene.

The public face. Importing it registers every scenario kind and engine; `load` reads a scene.
  core/         the ground vocabulary: scene schema, records, units, analytic references,
                orientation, the process runner, the engine interface
  sph_case/, foam_cases/, meshes/   the engines (they import core only)
  comparison/   the scenario kinds (one module each) and the analysis and report they use
  xcheck/       the studies (run, compare, bench, stability, wall calibration) and the CLI
"""
from comparison import duct  # noqa: F401, I001  (scenario kinds register themselves, in this order)
from comparison import couette  # noqa: F401
from comparison import lift  # noqa: F401
from comparison import migration  # noqa: F401
from core import engine as _engine
from core import scene as _scene
from foam_cases import case as _foam  # noqa: F401  (the engines register themselves)
from sph_case import case as _sph  # noqa: F401

ENGINES = _engine.ENGINES
KINDS = _scene.KINDS


def load(path, overrides=()):
    """Read and validate a scene file with `--set KEY=VALUE` overrides; the methods its
    compare.methods names must support its kind."""
    scene = _scene.load(path, list(overrides))
    for method in scene["compare.methods"]:
        if not ENGINES[method].supports(scene):
            raise _scene.SceneError([f"compare.methods = {scene['compare.methods']!r}: {method} is not for "
                                     f"flow.kind = {scene.kind!r}, allowed: "
                                     + ", ".join(m for m, e in ENGINES.items() if e.supports(scene))])
    return scene
