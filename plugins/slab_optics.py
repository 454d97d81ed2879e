"""Closed-form optical depth of the smooth ``hazeslab`` profile along a ray, and its inverse.

Along a ray ``z(s) = z0 + s dz`` (``dz`` the z component of the unit direction) the
*unit* optical depth of the smooth profile ``f`` (:data:`plugins.haze_medium.PROFILES`) is

    R(dt) = int_0^dt f(z0 + s dz) ds        [m]  (multiply by sigma_t0 [1/m] for tau)

:func:`unit_depth` evaluates it and :func:`invert_unit_depth` solves ``R(dt) = u`` for
``dt``: uniform and exponential in closed form, the soft top through the logistic
antiderivative (softplus) and a few Newton steps on the monotone ``R``. Both are written
once for numpy and Dr.Jit through an ``xp`` namespace (as the profiles are), and are
accurate for nearly horizontal rays (``dz -> 0``) through ``expm1``/``log1p`` written
with Kahan's tricks (Dr.Jit has neither). The caller keeps ``[z0, z0 + dt dz]`` inside
the medium box (:func:`plugins.haze_medium.slab_box`): outside it the density is zero,
which these formulas do not know.
"""

from __future__ import annotations

import math

import numpy as np

from analysis import constants as C

#: Newton steps refining the soft top's inversion after the closed-form start [1].
SOFT_TOP_NEWTON_STEPS = 3
#: ``|dz dt|`` below this fraction of the logistic scale uses the midpoint rule for the
#: soft top (its error ~ fraction^2 / 24 relative; the softplus difference loses
#: ~ 6e-8 / fraction relative in float32 above it) [1].
SOFT_TOP_FLAT_FRACTION = 1e-3


def where(xp, cond, a, b):
    """Elementwise ``a if cond else b`` for numpy or Dr.Jit."""
    return np.where(cond, a, b) if xp is np else xp.select(cond, a, b)


def expm1(xp, x):
    """``exp(x) - 1``, accurate near 0 (Kahan: ``(u - 1) x / log u`` with ``u = e^x``)."""
    u = xp.exp(x)
    um1 = u - 1.0
    exact = um1 == 0.0
    val = where(xp, exact, x, um1 * x / xp.log(where(xp, exact, 2.0, u)))
    return where(xp, um1 == -1.0, -1.0, val)


def log1p(xp, x):
    """``log(1 + x)``, accurate near 0 (Goldberg: ``log(u) x / (u - 1)`` with ``u = 1 + x``)."""
    u = 1.0 + x
    d = u - 1.0
    return where(xp, d == 0.0, x, xp.log(u) * x / where(xp, d == 0.0, 1.0, d))


def _relexp(xp, x):
    """``(1 - e^-x) / x`` with the limit 1 at x = 0."""
    return where(xp, x == 0.0, 1.0, -expm1(xp, -x) / where(xp, x == 0.0, 1.0, x))


def _rellog(xp, x):
    """``-log(1 - x) / x`` for ``x < 1`` with the limit 1 at x = 0; inf for ``x >= 1``."""
    w = 1.0 - x
    d = 1.0 - w
    ok = w > 0.0
    val = where(xp, d == 0.0, 1.0, xp.log(where(xp, ok, w, 1.0)) / where(xp, d == 0.0, -1.0, -d))
    return where(xp, ok, val, math.inf)


def _softplus(xp, a):
    """``(max(a, 0), log(1 + e^-|a|))``: the two parts of ``log(1 + e^a)``."""
    return xp.maximum(a, 0.0), log1p(xp, xp.exp(-xp.abs(a)))


def _soft_scale(p):
    s = p.edge_width / C.SOFT_TOP_EDGE_SCALES
    return s, 1.0 + math.exp(-(p.top - p.bottom) / s)


def _soft_density(xp, z, p):
    s, norm = _soft_scale(p)
    return norm / (1.0 + xp.exp((z - p.top) / s))


def unit_depth(xp, p, z0, dz, dt):
    """``R(dt) = int_0^dt f(z0 + s dz) ds`` [m] for the profile of ``p`` (a ``SlabParams``).

    ``z0`` [m] start height, ``dz`` [1] direction z component, ``dt >= 0`` [m] length.
    """
    if p.profile == "uniform":
        return dt + 0.0 * z0
    if p.profile == "exponential":
        e0 = xp.exp(-(z0 - p.bottom) / p.scale_height)
        return e0 * dt * _relexp(xp, dz * dt / p.scale_height)
    s, norm = _soft_scale(p)
    rise = dz * dt
    a0, a1 = (p.top - z0) / s, (p.top - z0 - rise) / s
    m0, l0 = _softplus(xp, a0)
    m1, l1 = _softplus(xp, a1)
    # both below the top: max(a0,0) - max(a1,0) = rise / s exactly, so norm dt separates out
    below = (a0 >= 0.0) & (a1 >= 0.0)
    dm = where(xp, below, 0.0, m0 - m1)
    flat = xp.abs(rise) < SOFT_TOP_FLAT_FRACTION * s
    safe_dz = where(xp, flat, 1.0, dz)
    steep = where(xp, below, norm * dt, 0.0) + norm * s * (dm + (l0 - l1)) / safe_dz
    mid = _soft_density(xp, z0 + 0.5 * rise, p) * dt
    return where(xp, flat, mid, steep)


def _soft_top_start(xp, p, z0, dz, u):
    """Closed-form ``dt`` from the softplus antiderivative (inaccurate only for dz ~ 0)."""
    s, norm = _soft_scale(p)
    a0 = (p.top - z0) / s
    m0, l0 = _softplus(xp, a0)
    y1 = m0 + l0 - u * dz / (norm * s)  # softplus(a1), must stay > 0 (else no root: escape)
    y1c = xp.maximum(y1, 1e-30)
    # softplus^-1(y) = log(expm1(y)) = y + log(1 - e^-y)
    a1 = where(xp, y1c > 1.0, y1c + log1p(xp, -xp.exp(-y1c)), xp.log(expm1(xp, y1c)))
    flat = xp.abs(dz) * u < SOFT_TOP_FLAT_FRACTION * s * _soft_density(xp, z0, p)
    steep = (a0 - a1) * s / where(xp, flat, 1.0, dz)
    guess = u / _soft_density(xp, z0, p)
    return where(xp, flat, guess, where(xp, y1 > 0.0, steep, math.inf))


def invert_unit_depth(xp, p, z0, dz, u, dt_max):
    """The ``dt`` in ``[0, dt_max]`` [m] with ``R(dt) = u`` [m] (:func:`unit_depth`).

    Meaningful where ``u <= R(dt_max)`` (the caller's collision test); the result is
    clipped to ``[0, dt_max]``.
    """
    if p.profile == "uniform":
        dt = u + 0.0 * z0
    elif p.profile == "exponential":
        e0 = xp.exp(-(z0 - p.bottom) / p.scale_height)
        dt = (u / e0) * _rellog(xp, u * dz / (p.scale_height * e0))
    else:
        dt = xp.minimum(xp.maximum(_soft_top_start(xp, p, z0, dz, u), 0.0), dt_max)
        for _ in range(SOFT_TOP_NEWTON_STEPS):  # R is monotone, R' = f > 0
            step = (unit_depth(xp, p, z0, dz, dt) - u) / _soft_density(xp, z0 + dt * dz, p)
            dt = xp.minimum(xp.maximum(dt - step, 0.0), dt_max)
    return xp.minimum(xp.maximum(dt, 0.0), dt_max)
