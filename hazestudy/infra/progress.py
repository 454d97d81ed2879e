"""Progress lines for long work: stage headers and counted steps with elapsed time, each
stage's wall and CPU time, and warnings as one readable line each."""

from __future__ import annotations

import contextlib
import sys
import time
import warnings


class Progress:
    """Prints ``[stage i/n] message (elapsed)`` lines to stderr, times each stage (wall
    seconds, and process CPU seconds: every thread of this process, Dr.Jit's included,
    so a figure that other jobs on shared cores inflate less) and collects warnings."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.times: dict[str, dict] = {}  #: stage -> {"wall_s", "cpu_s"}
        self.warnings: list[dict] = []  #: {"category", "message", "source", "count"}
        self._open: tuple[str, float, float] | None = None

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def stage(self, name: str) -> None:
        self._close()
        self._open = (name, time.perf_counter(), time.process_time())
        print(f"\n== {name}  (t = {self.elapsed():.0f} s)", file=self.stream, flush=True)

    def _close(self) -> None:
        if self._open is not None:
            name, wall, cpu = self._open
            t = self.times[name] = {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu}
            self._open = None
            self.info(f"{name.split(' ', 1)[-1]}: {t['wall_s']:.0f} s wall, {t['cpu_s']:.0f} s CPU")

    def step(self, i: int, n: int, message: str) -> None:
        print(f"  [{i}/{n}] {message}  (t = {self.elapsed():.0f} s)", file=self.stream, flush=True)

    def info(self, message: str) -> None:
        print(f"  {message}", file=self.stream, flush=True)

    def summary(self) -> dict:
        """Close the open stage, print one line of stage times and return them."""
        self._close()
        if self.times:
            self.info("stage times, wall (CPU) s: " + ", ".join(
                f"{name.split(' ', 1)[-1]} {t['wall_s']:.0f} ({t['cpu_s']:.0f})" for name, t in self.times.items()))
        return self.times

    def warn(self, message, category=UserWarning, filename: str = "", lineno: int = 0) -> None:
        """One warning as one line, ``warning (Category): message [where]``; a repeat of the
        same message is counted, not printed again."""
        text = " ".join(str(message).split())
        for w in self.warnings:
            if w["category"] == category.__name__ and w["message"] == text:
                w["count"] += 1
                return
        where = f"{filename.rsplit('/', 1)[-1]}:{lineno}" if filename else ""
        self.warnings.append({"category": category.__name__, "message": text, "source": where, "count": 1})
        self.info(f"warning ({category.__name__}): {text}" + (f"  [{where}]" if where else ""))

    @contextlib.contextmanager
    def capturing_warnings(self):
        """Within it, every Python warning goes through :meth:`warn` (one line, repeats
        counted) instead of the default multi-line print with its source line. Filters that
        turn warnings into errors (a test suite's) are kept."""
        with warnings.catch_warnings():
            if not any(f[0] == "error" for f in warnings.filters):
                warnings.simplefilter("always")
            old = warnings.showwarning
            warnings.showwarning = lambda message, category, filename, lineno, file=None, line=None: \
                self.warn(message, category, filename, lineno)
            try:
                yield self
            finally:
                warnings.showwarning = old
