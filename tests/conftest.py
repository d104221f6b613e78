"""Shared fixtures: scenes small enough for the suite, built from the shipped duct scene."""
from pathlib import Path

import pytest

from xcheck import scene as scenes

ROOT = Path(__file__).resolve().parents[1]
DUCT = ROOT / "scenes" / "duct.toml"


@pytest.fixture
def duct():
    """The shipped demo scene, with optional --set style overrides."""
    def make(*overrides):
        return scenes.load(DUCT, list(overrides))
    return make
