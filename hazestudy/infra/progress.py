"""Progress lines for long work: stage headers and counted steps with elapsed time."""

from __future__ import annotations

import sys
import time


class Progress:
    """Prints ``[stage i/n] message (elapsed)`` lines to stderr."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def stage(self, name: str) -> None:
        print(f"\n== {name}  (t = {self.elapsed():.0f} s)", file=self.stream, flush=True)

    def step(self, i: int, n: int, message: str) -> None:
        print(f"  [{i}/{n}] {message}  (t = {self.elapsed():.0f} s)", file=self.stream, flush=True)

    def info(self, message: str) -> None:
        print(f"  {message}", file=self.stream, flush=True)
