"""The integrators a scene can be rendered with, picked by name into the XML's
``<integrator type="$integrator">`` block (``scenes/*.xml``).

``volpath`` is Mitsuba's volumetric path tracer (the reference: it sees ``hazeslab``
through majorants and point queries only); ``haze`` is ``plugins/haze_integrator.py``,
which uses the slab's closed-form optical depth. Both take ``max_depth`` and
``rr_depth`` (``analysis.constants.MAX_DEPTH``, ``RR_DEPTH``).
"""

from __future__ import annotations

from .params import SceneError

#: Integrator names accepted by :meth:`hazestudy.scenes.SceneSpec.load` (first: default).
INTEGRATORS = ("volpath", "haze")
#: The default (the reference renders).
DEFAULT_INTEGRATOR = INTEGRATORS[0]


def check_integrator(name: str) -> str:
    """``name`` if it is one of :data:`INTEGRATORS`, else :class:`SceneError`."""
    if name not in INTEGRATORS:
        raise SceneError(f"unknown integrator {name!r} (known: {', '.join(INTEGRATORS)})", "integrator", name)
    return name
