"""Run directories, the result record (`summary.json`) every command writes, and the one mapping
of an engine run's outcome to its status.

A run directory is never overwritten: `new_run_dir` refuses a non-empty one. A run that
crashes or is interrupted keeps its logs, and its summary says so (`status`).
"""
from __future__ import annotations

import json
import math
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

STATUSES = ("ok", "unstable", "failed", "interrupted")       # in rising severity
EXIT_CODES = {"ok": 0, "unstable": 1, "failed": 1, "interrupted": 130}


class RunDirError(RuntimeError):
    pass


class Unstable(RuntimeError):
    """An engine detected a blow-up (its symptom is the message)."""


class Failed(RuntimeError):
    """An engine command failed (its fatal line is the message)."""


def worst(statuses) -> str:
    return max(statuses, key=STATUSES.index)


def new_run_dir(out: str | Path | None, default_parent: str | Path, stem: str) -> Path:
    """`out` if given and empty or absent (refuse a non-empty one); else a fresh timestamped folder."""
    if out is not None:
        path = Path(out)
        if path.exists() and any(path.iterdir()):
            raise RunDirError(f"--out {str(path)!r}: already holds results; runs never overwrite, "
                              "choose another folder")
        path.mkdir(parents=True, exist_ok=True)
        return path
    parent = Path(default_parent)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for suffix in [""] + [f"-{i}" for i in range(1, 1000)]:
        path = parent / f"{stem}-{stamp}{suffix}"
        try:
            path.mkdir(parents=True)
            return path
        except FileExistsError:
            continue
    raise RunDirError(f"could not make a new run folder under {parent}")


@dataclass
class RunRecord:
    """What one engine run produced: its status, cost and diagnostics, in SI units."""
    method: str                       # sph | foam | overset | ...
    status: str = "ok"
    message: str = ""
    wall_time_s: float = math.nan
    ranks: int = 1
    counts: dict[str, int] = field(default_factory=dict)      # atoms, cells, ...
    diagnostics: dict[str, Any] = field(default_factory=dict)
    errors: dict[str, float] = field(default_factory=dict)     # vs the reference, relative
    files: dict[str, str] = field(default_factory=dict)        # logs, decks, VTK, relative to run dir

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@contextmanager
def outcome(record: RunRecord):
    """Time an engine run and map how it ended to the record's status: Unstable -> unstable,
    Failed or a missing binary/file -> failed, Ctrl-C or SIGTERM -> interrupted (logs kept)."""
    start = time.perf_counter()
    try:
        yield record
    except Unstable as error:
        record.status, record.message = "unstable", str(error)
    except (Failed, FileNotFoundError) as error:
        record.status, record.message = "failed", str(error)
    except KeyboardInterrupt:
        record.status, record.message = "interrupted", "interrupted by the user; logs kept"
    finally:
        record.wall_time_s = time.perf_counter() - start


def clean(value):
    """JSON has no NaN/inf: write null for them so other tools can read summary.json."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "tolist"):          # numpy arrays and scalars
        return clean(value.tolist())
    return value


def write_summary(run_dir: Path, summary: dict[str, Any]) -> Path:
    path = Path(run_dir) / "summary.json"
    path.write_text(json.dumps(clean(summary), indent=2) + "\n")
    return path
