"""Shared fixtures, and the two tiers: `engine` tests run LAMMPS or OpenFOAM for real; the rest
(the fast tier, `make test-fast`) need neither. An engine test skips, with the reason, only when
its engine is truly absent, and never under CI (CI=true), where both are installed."""
import os
import shutil
import sys
from pathlib import Path

import pytest

import xcheck

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
DUCT = SCENES / "duct.toml"
LOGS = Path(__file__).with_name("logs")


def _missing_engines() -> list[str]:
    lmp = Path(sys.executable).with_name("lmp")
    missing = [] if lmp.exists() or shutil.which("lmp") else ["lmp (PyPI lammps wheel)"]
    return missing + [f"{tool} (Debian openfoam)" for tool in ("blockMesh", "pimpleFoam") if not shutil.which(tool)]


def pytest_collection_modifyitems(config, items):
    missing = _missing_engines()
    if not missing:
        return
    if os.environ.get("CI") == "true":
        raise pytest.UsageError(f"CI must run every engine test, but these are missing: {', '.join(missing)}")
    skip = pytest.mark.skip(reason=f"engine absent: {', '.join(missing)} (make setup installs them)")
    for item in items:
        if "engine" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def duct():
    """The shipped demo scene, with optional --set style overrides."""
    def make(*overrides):
        return xcheck.load(DUCT, list(overrides))
    return make


def load(name: str, *overrides):
    return xcheck.load(SCENES / name, list(overrides))
