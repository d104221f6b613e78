"""xcheck's own LAMMPS styles (the C++ in sph_case/plugins/), compiled against the PyPI wheel's
headers into the virtual environment and loaded by a deck with `plugin load` (the PLUGIN package).

    python -m sph_case.plugin build      # what `make setup` runs: compiles when a source or the wheel changed

The library is built again when a source or the installed `lammps` wheel's version differs from
the ones it was built from (its stamp, beside it); `check` refuses, in one line and before any run
starts, a library that is missing, stale, or lacks a style a deck uses.
"""
from __future__ import annotations

import calendar
import hashlib
import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from functools import cache
from pathlib import Path

from core.scene import InputError

SOURCES = Path(__file__).parent / "plugins"
LIBRARY = Path(sys.prefix) / "lib" / "xcheck" / "xcheckplugin.so"
STYLES = {"fix": ("sph/regularise",)}     # what the library registers, by LAMMPS category


class PluginError(InputError):
    """The plugin cannot be built or used: one line saying what is wrong and what to do."""


def wheel_version() -> str:
    return importlib.metadata.version("lammps")


def lmp_executable() -> str:
    """The wheel's `lmp` (beside this Python), else one on the PATH."""
    bindir = Path(sys.executable).parent
    lmp = str(bindir / "lmp") if (bindir / "lmp").exists() else shutil.which("lmp")
    if lmp is None:
        raise FileNotFoundError("lmp not found: install the PyPI lammps wheel (make setup)")
    return lmp


def lammps_version(wheel: str) -> str:
    """LAMMPS' own version string ("22 Jul 2025") from the wheel's (2025.7.22.x): the plugin registers with it."""
    year, month, day = (int(v) for v in wheel.split(".")[:3])
    return f"{day} {calendar.month_abbr[month]} {year}"


def _sources() -> list[Path]:
    return sorted(SOURCES.glob("*.cpp")) + sorted(SOURCES.glob("*.h"))


def _stamp() -> dict:
    digest = hashlib.sha256(b"".join(p.name.encode() + p.read_bytes() for p in _sources())).hexdigest()
    return {"wheel": wheel_version(), "sources": digest}


def _stamp_file(library: Path) -> Path:
    return library.with_suffix(".json")


def build(library: Path | None = None, compiler: str | None = None) -> bool:
    """Compile the plugin into `library` (default LIBRARY) unless it is current; True if it was compiled."""
    library = library or LIBRARY
    wanted = _stamp()
    stamp = _stamp_file(library)
    if library.exists() and stamp.exists() and json.loads(stamp.read_text()) == wanted:
        return False
    cxx = compiler or os.environ.get("CXX", "g++")
    if shutil.which(cxx) is None:
        raise PluginError(f"compiler {cxx!r} not found: the LAMMPS plugin needs a C++17 compiler "
                          "(`apt-get install g++`, which `make setup` does)")
    import lammps
    headers = Path(lammps.__file__).parent / "include" / "lammps"
    if not (headers / "fix.h").exists():
        raise PluginError(f"the lammps wheel {wanted['wheel']} has no headers in {headers}: the plugin needs "
                          "a wheel built with the PLUGIN package and its headers (requirements.lock's)")
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as scratch:
        built = Path(scratch) / library.name
        command = [cxx, "-O2", "-std=c++17", "-fPIC", "-shared", "-DLAMMPS_SMALLBIG",
                   f'-DLAMMPS_VERSION="{lammps_version(wanted["wheel"])}"', f"-I{headers}", f"-I{SOURCES}",
                   f"-I{Path(sys.prefix) / 'include'}", *map(str, sorted(SOURCES.glob('*.cpp'))), "-o", str(built)]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            errors = [line for line in done.stderr.splitlines() if "error" in line] or done.stderr.splitlines()[-1:]
            raise PluginError(f"building the LAMMPS plugin failed ({cxx} exited {done.returncode}): "
                              f"{errors[0].strip() if errors else 'no message'}")
        os.replace(built, library)          # whole or not at all: a deck never loads a half-written library
    stamp.write_text(json.dumps(wanted))
    return True


def check(library: Path | None = None, styles: tuple[tuple[str, str], ...] | None = None) -> Path:
    """The library (default LIBRARY), current and registering every style of `styles` ((category, name),
    default all of STYLES), or a PluginError saying what is wrong. Loads it into the wheel's `lmp` once
    per process and library."""
    return _check(library or LIBRARY, styles)


@cache
def _check(library: Path, styles: tuple[tuple[str, str], ...] | None) -> Path:
    if not library.exists():
        raise PluginError(f"the LAMMPS plugin {library} is not built: run `make setup`")
    stamp = _stamp_file(library)
    built = json.loads(stamp.read_text()) if stamp.exists() else {}
    wanted = _stamp()
    if built.get("wheel") != wanted["wheel"]:
        raise PluginError(f"the LAMMPS plugin {library} was built for the lammps wheel {built.get('wheel', 'unknown')}, "
                          f"installed is {wanted['wheel']}: run `make setup` to rebuild it")
    if built.get("sources") != wanted["sources"]:
        raise PluginError(f"the LAMMPS plugin {library} is older than its sources in {SOURCES}: run `make setup`")
    wanted_styles = styles or tuple((category, name) for category, names in STYLES.items() for name in names)
    probe = [f"plugin load {library}"] + [
        f'print "XCHECK style {category} {name} $(is_available({category},{name}))"' for category, name in wanted_styles]
    done = subprocess.run([lmp_executable(), "-log", "none", "-nocite", "-echo", "none"], input="\n".join(probe) + "\n",
                          capture_output=True, text=True)
    found = dict(re.findall(r"^XCHECK style (\S+ \S+) (\d)", done.stdout, re.M))
    for category, name in wanted_styles:
        if found.get(f"{category} {name}") != "1":
            raise PluginError(f"the LAMMPS plugin {library} has no {category} style {name!r} "
                              f"(it has {', '.join(STYLES.get(category, ())) or 'none of that category'}): run `make setup`")
    return library


def main(argv: list[str]) -> int:
    if argv != ["build"]:
        print("usage: python -m sph_case.plugin build", file=sys.stderr)
        return 2
    try:
        compiled = build()
        check()
    except PluginError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"LAMMPS plugin {LIBRARY}: {'built' if compiled else 'up to date'} (lammps wheel {wheel_version()})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
