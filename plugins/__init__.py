"""Custom Mitsuba plugins written in Python, one per file.

:func:`register_all` is handed the Mitsuba module once its variant is set (by the
application, :func:`hazestudy.infra.mitsuba_env.mitsuba`); each plugin module exposes
``register(mi)``. Plugins never import the application: Mitsuba is handed to them.
"""

from __future__ import annotations

_REGISTERED = False


def register_all(mi) -> None:
    """Register every plugin of this package with ``mi`` (once)."""
    global _REGISTERED
    if _REGISTERED:
        return
    # named, not discovered: the import graph (code digests) sees what a render runs
    from plugins import haze_integrator, haze_medium, probe_sensor

    for module in (haze_integrator, haze_medium, probe_sensor):
        module.register(mi)
    _REGISTERED = True
