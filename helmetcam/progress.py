"""Progress and stage timing for long work.

``Progress`` prints one line per stage to stderr ("[repair] segment ... 0.12 s") unless quiet, and
records wall times so the report can list them under ``stages``.  Stages use it as::

    with progress.stage("repair.segment"):
        ...
    for item in progress.iter(items, "plan.passes"):   # a counter for long loops
        ...
"""

from __future__ import annotations

import contextlib
import sys
import time
from typing import Iterable, Iterator, TypeVar

T = TypeVar("T")


class Progress:
    """Stage timer and progress printer.  ``times_s``: stage name -> wall seconds."""

    def __init__(self, quiet: bool = False, stream=None):
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.times_s: dict[str, float] = {}
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def say(self, message: str) -> None:
        if not self.quiet:
            print(message, file=self.stream, flush=True)

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time a stage; its wall time is added to ``times_s[name]``."""
        if not self.quiet and self._tty:
            print(f"[{name}] ...", end="\r", file=self.stream, flush=True)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            self.times_s[name] = self.times_s.get(name, 0.0) + dt
            self.say(f"[{name}] {dt:.3f} s")

    def iter(self, items: Iterable[T], name: str, total: int | None = None) -> Iterator[T]:
        """Iterate with a counter on a terminal (every ~0.2 s), silent elsewhere."""
        if total is None and hasattr(items, "__len__"):
            total = len(items)  # type: ignore[arg-type]
        last = 0.0
        for i, item in enumerate(items):
            now = time.perf_counter()
            if not self.quiet and self._tty and now - last > 0.2:
                print(f"[{name}] {i}/{total if total is not None else '?'}", end="\r",
                      file=self.stream, flush=True)
                last = now
            yield item


QUIET = Progress(quiet=True)
