"""The one process runner for every external command (lmp, each OpenFOAM utility and solver).

`run` starts the command in its working folder with stdout and stderr in a log file, hands a
watcher the lines a log has gained since its last look (`LogTail`: only the new bytes are read,
so watching costs the same at any run length), and always terminates the child on the way out:
an exception in the watcher, Ctrl-C or SIGTERM never leaves an engine running.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Callable, Sequence

TERMINATE_GRACE_S = 10.0


def machine_memory() -> int:
    """This machine's physical memory [bytes]."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def memory_refusal(settings: str, count: int, items: str, bytes_each: float, basis: str) -> str | None:
    """One line refusing a run of `count` `items` (atoms, cells) at `bytes_each` when they need more than
    this machine's memory, naming the `settings` that size it; None where they fit."""
    need, have = count * bytes_each, machine_memory()
    if need <= have:
        return None
    return (f"{settings}: {count} {items}, about {need / 2**30:.3g} GiB at {bytes_each / 1e3:.2g} kB each ({basis}), "
            f"more than this machine's {have / 2**30:.3g} GiB of memory, allowed: at most {have / bytes_each:.3g} "
            f"{items} here (a smaller channel or a coarser resolution), or a machine with more memory")


class LogTail:
    """Complete lines a growing text file has gained since the last `lines()` call."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.offset = 0
        self.partial = ""

    def lines(self, final: bool = False) -> list[str]:
        """New complete lines; `final` also returns an unterminated last line."""
        if self.path.exists():
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read()
            self.offset += len(data)
            self.partial += data.decode(errors="replace")
        lines = self.partial.split("\n")
        self.partial = "" if final else lines.pop()
        return [line for line in lines if line or not final]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=TERMINATE_GRACE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run(command: Sequence[str], cwd: Path, log: str, *, env: dict | None = None,
        watch: Callable[[list[str]], None] | None = None, watch_log: str | None = None,
        poll_s: float = 0.5) -> int:
    """Run `command` in `cwd`, output to cwd/log; return its exit status.

    `watch(lines)` gets the new lines of cwd/watch_log (default: the log) every `poll_s` and once
    more after the child exits; whatever it raises ends the run (the child is terminated first).
    """
    cwd = Path(cwd)
    tail = LogTail(cwd / (watch_log or log))
    with open(cwd / log, "w") as out:
        proc = subprocess.Popen(list(command), cwd=cwd, stdout=out, stderr=subprocess.STDOUT, env=env)
        try:
            while True:
                try:
                    proc.wait(timeout=poll_s)      # returns as soon as the child exits
                    break
                except subprocess.TimeoutExpired:
                    if watch is not None:
                        watch(tail.lines())
            if watch is not None:
                watch(tail.lines(final=True))
        finally:
            _stop(proc)
    return proc.returncode
