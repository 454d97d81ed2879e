"""Import Mitsuba 3 once, on the CPU ``llvm_ad_rgb`` variant, with a usable libLLVM.

Every module that needs Mitsuba calls :func:`mitsuba` instead of ``import mitsuba``
so the LLVM choice and the variant are made in one place, before Dr.Jit loads.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import platform
import sys

from hazestudy.infra import llvm

#: The only variant this study renders with (CPU, RGB, differentiable build).
VARIANT = "llvm_ad_rgb"


class RenderingUnavailableError(RuntimeError):
    """Mitsuba cannot render here (no libLLVM, missing variant, ...)."""


@functools.lru_cache(maxsize=None)
def mitsuba():
    """Return the ``mitsuba`` module with :data:`VARIANT` set and plugins registered."""
    try:
        llvm.configure()
    except llvm.LLVMNotFoundError as exc:
        raise RenderingUnavailableError(str(exc)) from exc
    try:
        import mitsuba as mi  # noqa: PLC0415 - must follow llvm.configure()

        mi.set_variant(VARIANT)
    except (ImportError, AttributeError, ValueError, RuntimeError, OSError) as exc:
        raise RenderingUnavailableError(f"Mitsuba variant {VARIANT!r} is unavailable: {exc}") from exc
    import plugins  # noqa: PLC0415 - registers the Python plugins with this variant

    plugins.register_all(mi)
    return mi


def drjit():
    mitsuba()
    import drjit as dr  # noqa: PLC0415

    return dr


def versions() -> dict:
    """The software a render depends on, for file headers and the report: Python,
    Mitsuba, Dr.Jit, the variant and the libLLVM in use (path and version)."""
    mi, dr = mitsuba(), drjit()
    try:
        choice = llvm.find_libllvm()
        llvm_text = f"{choice.path} ({choice.major})"
    except llvm.LLVMNotFoundError:
        llvm_text = "unknown"
    return {"python": platform.python_version(), "mitsuba": mi.__version__, "drjit": dr.__version__,
            "variant": VARIANT, "llvm": llvm_text}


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
