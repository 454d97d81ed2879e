"""Custom Mitsuba plugins written in Python, one per file.

:func:`register_all` is called by :func:`hazestudy.mitsuba_env.mitsuba` after the
variant is set; each plugin module exposes ``register()``.
"""

from __future__ import annotations

_REGISTERED = False


def register_all() -> None:
    global _REGISTERED
    if _REGISTERED:
        return
    import importlib
    import pkgutil

    for info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register()
    _REGISTERED = True
