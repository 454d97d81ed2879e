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
#: The scene files' own default (a file loads on its own with Mitsuba's integrator).
DEFAULT_INTEGRATOR = INTEGRATORS[0]
#: What the study and ``hazestudy render`` use: the faster one, validated against
#: ``volpath`` per pixel on every kind and profile (tests/test_haze_integrator.py) and,
#: in every report, against the discrete-ordinates solution (section 1b).
STUDY_INTEGRATOR = "haze"


def check_integrator(name: str) -> str:
    """``name`` if it is one of :data:`INTEGRATORS`, else :class:`SceneError`."""
    if name not in INTEGRATORS:
        raise SceneError(f"unknown integrator {name!r} (known: {', '.join(INTEGRATORS)})", "integrator", name)
    return name
