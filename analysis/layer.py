"""The paper's layer in closed form: the in-haze segment of a ray (section 4) and the light
along it, eqs. (2), (6) and (7) with the 1/lambda weight (:mod:`analysis.model` builds
its methods on these; the conventions are the model's: physical sign of ``dz``,
lengths in metres, any array shape, the floating type of the inputs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def as_float(value) -> np.ndarray:
    """``value`` as an array, floating (float64 unless it already is a float type)."""
    value = np.asarray(value)
    return value if np.issubdtype(value.dtype, np.floating) else value.astype(np.float64)


# --- Path geometry ------------------------------------------------------------------


def haze_interval(eye_z, sin_phi, distance, layer_top):
    """The part ``[t0, t1]`` of each ray inside the layer ``0 <= z <= h`` (section 4).

    Ray ``z(t) = eye_z + t sin_phi`` for ``0 <= t <= distance`` (``inf``: sky). Slab
    intersection covers the paper's four cases at once: eye inside (``t0 = 0``) or
    above (entry at the top, ``t0 = (h - z_e)/sin_phi`` looking down); object inside
    (``t1 = distance``) or beyond the layer (``t1`` at the top, ``(h - z_e)/sin_phi``
    looking up, or at the ground plane). A horizontal ray inside with no surface has
    ``t1 = inf``. Returns ``(t0, t1, entered)`` with ``entered = t1 > t0``; where not
    entered, ``t0`` and ``t1`` carry no meaning. Lengths in metres, ``eye_z >= 0``.
    """
    z_e, s, dist = np.broadcast_arrays(*(as_float(x) for x in (eye_z, sin_phi, distance)))
    h = np.asarray(layer_top, dtype=np.result_type(z_e, s, dist))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ta = -z_e / s  # to the ground plane z = 0
        tb = (h - z_e) / s  # to the layer top z = h
        flat = s == 0
        inside = (z_e >= 0) & (z_e <= h)
        t_lo = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
        t_hi = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
    t0 = np.maximum(t_lo, 0)
    t1 = np.minimum(t_hi, dist)
    return t0, t1, t1 > t0


@dataclass(frozen=True)
class Segment:
    """In-haze segments of the rays that enter the layer, compressed to those rays.

    ``entered`` has the pixel shape; the other arrays are 1-D over the entered rays,
    in C order of ``entered``.
    """

    entered: np.ndarray  #: (S) bool, the ray crosses a positive length of haze
    length: np.ndarray  #: (n,) d = t1 - t0 [m], may be inf
    dz0: np.ndarray  #: (n,) depth below the top at entry, h - z(t0) [m]
    dz_end: np.ndarray  #: (n,) depth below the top at exit, h - z(t1) [m]
    sin_phi: np.ndarray  #: (n,)


def haze_segment(eye_z, sin_phi, distance, layer_top) -> Segment:
    """:func:`haze_interval` as a :class:`Segment` with the entry and exit depths.

    ``dz0 = h - z_e`` for an eye inside, ``0`` for an eye above (it enters at the top);
    ``dz_end = 0`` exactly where the ray leaves through the top, else ``h - z(t1)``
    clamped to ``[0, h]`` (rounding).
    """
    z_e, s, dist = np.broadcast_arrays(*(as_float(x) for x in (eye_z, sin_phi, distance)))
    t0, t1, entered = haze_interval(z_e, s, dist, layer_top)
    z_e, s, dist, t0, t1 = (x[entered] for x in (z_e, s, dist, t0, t1))
    h = np.asarray(layer_top, dtype=t0.dtype)
    length = t1 - t0
    dz0 = np.maximum(h - z_e, 0)
    with np.errstate(invalid="ignore", over="ignore"):
        dz_end = np.where(s == 0, dz0, np.clip(dz0 - s * length, 0, h))
    dz_end = np.where((s > 0) & (t1 < dist), 0, dz_end)  # left through the top
    return Segment(entered=entered, length=length, dz0=dz0, dz_end=dz_end, sin_phi=s)


# --- Light in the layer ----------------------------------------------------------------


def light_profile(dz, n0, delta):
    """Eq. (6): mean radiance ``N(dz) = N0 exp(-delta dz)`` at depth ``dz`` below the top.

    ``dz`` [m] is clamped at >= 0 (above the layer N = N0); ``delta`` [1/m] is the
    profile's own decay constant (the paper suggests ``1/lambda``). Broadcasts.
    """
    return n0 * np.exp(-delta * np.maximum(dz, 0))


def transmission(d, mfp):
    """Eq. (2): ``T = exp(-d/lambda)`` over the in-haze length ``d`` [m] (inf -> 0)."""
    with np.errstate(over="ignore"):  # d/lambda -> inf is T = 0
        return np.exp(-d / mfp)


def relexp(x):
    """``(1 - exp(-x))/x`` for real ``x`` (1 at 0), accurate near 0 through ``expm1``.

    Grows like ``exp(-x)/|x|`` for ``x -> -inf``; callers that can meet large negative
    ``x`` use the log-space form in :func:`inscattered` instead.
    """
    x = np.asarray(x)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.where(x == 0, 1, -np.expm1(-x) / x)


def log_inscatter(dz0, dz_end, d, sin_phi, mfp, delta):
    """``ln(I / N0)`` for eq. (7) with the 1/lambda weight (see :func:`inscattered`)."""
    inv_l = 1 / mfp
    k = inv_l - delta * sin_phi
    ak = np.abs(k)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # d relexp(|k| d) = (1 - exp(-|k| d)) / |k|; for d = inf, k > 0 (horizontal rays),
        # and written as d * relexp so that a subnormal d stays > 0
        seg = np.where(np.isinf(d), 1 / ak, d * relexp(ak * d))
        # k < 0: the exponential grows along the path; factor it out at the far end
        expo = np.where(k >= 0, -delta * dz0, -delta * dz_end - d * inv_l)
        return expo + np.log(seg) - np.log(mfp)


def log_one_minus_t(d, mfp):
    """``ln(1 - exp(-d/lambda))`` without underflow for tiny ``d`` or overflow of ``d/lambda``."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x = d / mfp
        small = np.log(d) - np.log(mfp) + np.log(relexp(np.minimum(x, 1)))
        return np.where(x > 1, np.log(-np.expm1(-x)), small)


def inscattered(dz0, dz_end, d, sin_phi, mfp, delta, n0):
    """Eq. (7) with the 1/lambda weight the paper omits: in-scattered radiance ``I``.

    ``I = int_{t0}^{t1} (1/lambda) N(dz(t)) exp(-(t - t0)/lambda) dt``
    ``  = N0 exp(-delta dz0) (d/lambda) relexp(k d)``, ``k = 1/lambda - delta sin(phi)``,
    with ``N`` from (6) and ``dz(t) = dz0 - (t - t0) sin(phi)`` (physical sign).
    For ``k < 0`` it is evaluated as ``N0 exp(-delta dz_end - d/lambda) (d/lambda)
    relexp(|k| d)`` (the same number, no overflow). Domain: ``d in [0, inf]``
    (``inf`` needs ``k > 0``, true for horizontal rays), ``mfp > 0``, ``delta >= 0``.
    ``0 <= I <= N0 (1 - T)``: the pixel is ``T * direct + I``, and the paper's average
    stray light is ``N_stray = I / (1 - T)``.
    """
    with np.errstate(over="ignore"):
        return n0 * np.exp(log_inscatter(dz0, dz_end, d, sin_phi, mfp, delta))
