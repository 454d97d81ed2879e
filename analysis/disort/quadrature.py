"""Quadrature over the hemisphere a surface element sees: Gauss-Legendre in cosine, the
azimuth arc of ``n.v > 0`` in closed form for cosine series."""

from __future__ import annotations

import math

import numpy as np


def _gauss(lo, hi, x, wx):
    """Gauss-Legendre nodes and weights on [lo, hi] (arrays broadcast against the rule)."""
    half = 0.5 * (hi - lo)
    return lo[..., None] + half[..., None] * (x + 1.0), half[..., None] * wx


def hemisphere_rule(n: np.ndarray, order: int, mu0: float):
    """Quadrature of ``int_{n.v>0} f(v) (n.v) dOmega`` for each normal in ``n`` (k, 3).

    Yields one block per piece of the cosine range: view cosines ``mu`` and Gauss
    weights ``wm`` (k, a); the lobe ``n.v = A + Bc cos(phi - phin)`` (``A``, ``Bc`` (k, a),
    ``phin`` (k, 1)) and the azimuth range ``[start, end]`` (k, a) where it is positive;
    and, for integrands that are not cosine series, azimuth nodes ``phi`` [rad] with
    weights ``w`` (k, a, b) that include ``wm`` and ``n.v``.

    The pieces: the two world hemispheres; cosines split at the tangency ``|mu| = |n_xy|``
    (where the azimuth range changes from an arc to the full circle) and, looking up, at
    the sun's ``mu0``; azimuths split at the sun's azimuth, so that Gauss nodes crowd
    toward the forward-scattering peak."""
    if order < 2:
        raise ValueError(f"order={order!r}: must be >= 2")
    x, wx = np.polynomial.legendre.leggauss(order)
    k = n.shape[0]
    nh = np.hypot(n[:, 0], n[:, 1])
    phin = np.arctan2(n[:, 1], n[:, 0])[:, None]
    for sign in (1.0, -1.0):  # world upper, lower hemisphere of view cosines
        cuts = [np.zeros(k), nh, np.ones(k)] + ([np.full(k, mu0)] if sign > 0 else [])
        cuts = np.sort(np.stack(cuts, 1), axis=1)
        for c in range(cuts.shape[1] - 1):
            am, wm = _gauss(cuts[:, c], cuts[:, c + 1], x, wx)  # |mu| (k, order)
            mu = sign * am
            A = n[:, 2:3] * mu
            Bc = np.sqrt(np.clip(1.0 - mu * mu, 0.0, 1.0)) * nh[:, None]
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(Bc > 0, -A / np.where(Bc > 0, Bc, 1.0), np.where(A > 0, -np.inf, np.inf))
            full = r <= -1.0
            delta = np.where(full, math.pi, np.arccos(np.clip(r, -1.0, 1.0)))
            start = np.where(full, -math.pi, phin - delta)
            end = np.where(full, math.pi, phin + delta)
            sun = np.mod(-start, 2.0 * math.pi)  # the sun's azimuth, measured from the start
            split = start + np.minimum(sun, end - start)
            pieces = [_gauss(lo, hi, x, wx) for lo, hi in ((start, split), (split, end))]
            phi = np.concatenate([p for p, _ in pieces], axis=-1)
            wphi = np.concatenate([w for _, w in pieces], axis=-1)
            lobe = np.maximum(A[..., None] + Bc[..., None] * np.cos(phi - phin[..., None]), 0.0)
            yield {"mu": mu, "wm": wm, "A": A, "Bc": Bc, "phin": phin, "start": start, "end": end,
                   "phi": phi, "w": wm[..., None] * wphi * lobe}


def lobe_cosine_moments(blk: dict, m: np.ndarray) -> np.ndarray:
    """``F_m = int_start^end (A + Bc cos(phi - phin)) cos(m phi) dphi`` in closed form
    (k, a, len(m)): the azimuth integral of a cosine series against the lobe ``n.v``."""
    A, Bc, pn = blk["A"][..., None], blk["Bc"][..., None], blk["phin"][..., None]
    s, e = blk["start"][..., None], blk["end"][..., None]

    def sin_int(j, shift):  # int_s^e cos(j phi + shift) dphi, j >= 0
        jj = np.where(j == 0, 1.0, j)
        return np.where(j == 0, (e - s) * np.cos(shift), (np.sin(jj * e + shift) - np.sin(jj * s + shift)) / jj)

    m = m.astype(np.float64)
    # cos(phi - pn) cos(m phi) = (cos((m + 1) phi - pn) + cos((m - 1) phi + pn)) / 2, cos even
    lower = np.where(m >= 1, sin_int(np.abs(m - 1), np.where(m >= 1, pn, -pn)), sin_int(np.ones_like(m), -pn))
    return A * sin_int(m, 0.0 * pn) + 0.5 * Bc * (sin_int(m + 1, -pn) + lower)
