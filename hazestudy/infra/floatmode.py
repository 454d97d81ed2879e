"""The floating-point mode of Dr.Jit's worker threads, for the thread that calls Mitsuba.

Dr.Jit's worker threads run every kernel with denormals flushed (MXCSR flush-to-zero and
denormals-are-zero); the calling thread keeps IEEE denormals, and Dr.Jit runs a kernel
there when it has one thread or the launch is one block. :func:`worker_float_mode` gives
the calling thread the workers' mode, so a render has the same bits at 1 thread as at 2
(docs/PHYSICS.md 8.11).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import platform
import sys

#: MXCSR bits flush-to-zero (bit 15) and denormals-are-zero (bit 6): the mode Dr.Jit's worker
#: threads run kernels in (docs/PHYSICS.md 8.11).
MXCSR_FTZ_DAZ = 0x8040


class _FEnv(ctypes.Structure):
    """glibc's x86-64 ``fenv_t``: 28 bytes of x87 state, then MXCSR."""

    _fields_ = [("x87", ctypes.c_uint8 * 28), ("mxcsr", ctypes.c_uint32)]


@functools.lru_cache(maxsize=None)
def _libm():
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
    except OSError:
        return None


@contextlib.contextmanager
def worker_float_mode():
    """Run the block with denormals flushed (FTZ and DAZ) on this thread, as Dr.Jit's worker
    threads run every kernel; the calling thread keeps denormals, and Dr.Jit runs a kernel
    there when it has one thread or the launch is one block. Without this, volpath with a
    heterogeneous medium gave another image at 1 thread than at 2 (docs/PHYSICS.md 8.11).
    Restores the thread's mode afterwards. A no-op off x86-64 Linux."""
    libm = _libm()
    env = _FEnv()
    if libm is None or libm.fegetenv(ctypes.byref(env)) != 0:
        yield
        return
    before = env.mxcsr
    env.mxcsr = before | MXCSR_FTZ_DAZ
    libm.fesetenv(ctypes.byref(env))
    try:
        yield
    finally:
        libm.fegetenv(ctypes.byref(env))
        env.mxcsr = before
        libm.fesetenv(ctypes.byref(env))
