"""Import Mitsuba 3 once, on the CPU ``llvm_ad_rgb`` variant, with a usable libLLVM.

Every module that needs Mitsuba calls :func:`mitsuba` instead of ``import mitsuba``
so the LLVM choice and the variant are made in one place, before Dr.Jit loads.
"""

from __future__ import annotations

import functools
import platform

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
