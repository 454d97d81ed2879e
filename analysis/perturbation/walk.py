"""A numpy reference of the perturbation estimator's random walk (docs/PHYSICS.md 15.6),
for a uniform-profile slab (``sigma_t0 = 1 / mfp`` on ``[0, h]``, grey) with a volume
perturbation and no surfaces but the ground: a prototype and a check of the Dr.Jit one.

From the eye along view direction ``v`` (the walk's direction; the tables' view
convention, so the fetch needs no sign flip) the walk tracks the true medium with a
constant majorant ``sigma_bar >= sigma_t`` (delta tracking). At each tentative collision
it scores ``beta (sigma_t - sigma_t0) / sigma_bar (j0 - L0_d)(x, v)``; a real one
(probability ``sigma_t / sigma_bar``) scores the sun's NEE difference ``beta w p(v . s) E
(T - T0)`` and bounces by HG; the ground scores ``beta A/pi E mu0 (T - T0)`` and bounces
by the cosine; through the top the walk ends. ``T`` is ``T0`` (closed form) times the
ratio-tracked residual ``sigma_t - sigma_t0`` along the sun ray (majorant
``residual_bar``, weights ``1 - (sigma_t - sigma_t0) / residual_bar``, unbiased for any
``residual_bar > 0``). Russian roulette from ``rr_depth`` bounces on the largest channel
of ``beta``, as the haze integrator. The returned ``dL`` is added to ``L0_d`` at the eye.
"""

from __future__ import annotations

import math

import numpy as np

#: Bounces after which Russian roulette starts (the haze integrator's rr_depth) [1].
RR_DEPTH = 5


def _frame(d):
    t = np.where(np.abs(d[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(d, t)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(d, e1)


def hg_sample(rng, d, g: float):
    """Directions drawn from HG about unit directions ``d`` (n, 3)."""
    from .field import hg_cosine

    ct = hg_cosine(rng.uniform(0, 1, d.shape[0]), g)
    st = np.sqrt(np.clip(1 - ct * ct, 0, 1))
    psi = rng.uniform(0, 2 * math.pi, d.shape[0])
    e1, e2 = _frame(d)
    out = ct[:, None] * d + st[:, None] * (np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def cosine_up(rng, k: int):
    """``k`` cosine-distributed directions about +z."""
    r, psi = np.sqrt(rng.uniform(0, 1, k)), rng.uniform(0, 2 * math.pi, k)
    return np.stack([r * np.cos(psi), r * np.sin(psi), np.sqrt(np.clip(1 - r * r, 0, 1))], -1)


def walk(fld, eye, d0, sigma_t, sigma_bar: float, residual_bar: float, rng, rr_depth: int = RR_DEPTH) -> dict:
    """``dL`` (n, 3) toward the eye ``eye`` (3,) from view directions ``d0`` (n, 3, unit):
    ``{"dL", "tentative"}`` (the count of tentative collisions). ``fld`` a
    :class:`~analysis.perturbation.field.PlaneParallelField` of a uniform grey profile;
    ``sigma_t(x)`` the true extinction at points (k, 3) [1/m]."""
    from analysis import disort
    from analysis.corrected.table import folded_azimuth

    ph = fld.physics
    if ph.profile != "uniform" or len(set(ph.mfp.tolist())) != 1:
        raise ValueError("walk: a uniform, grey profile only")
    if not sigma_bar > 0 or not residual_bar > 0:
        raise ValueError(f"walk: sigma_bar={sigma_bar!r} and residual_bar={residual_bar!r} must be > 0")
    h, sig0 = ph.layer_top, 1.0 / float(ph.mfp[0])
    w, A, E, g = ph.albedo, ph.ground_albedo, ph.sun_irradiance, ph.g
    s = ph.sun_dir
    mu0 = s[2]
    n = d0.shape[0]
    o = np.broadcast_to(np.asarray(eye, dtype=np.float64), (n, 3)).copy()
    d = np.array(d0, dtype=np.float64)
    beta, score = np.ones((n, 3)), np.zeros((n, 3))
    alive, depth = np.ones(n, bool), np.zeros(n, int)
    tentative = 0

    def sun_T(x):
        length = (h - x[:, 2]) / mu0
        T0 = np.exp(-length * sig0)
        k = rng.poisson(residual_bar * length)
        T = T0.copy()
        for j in range(int(k.max()) if k.size else 0):
            m = k > j
            y = x[m] + (rng.uniform(0, 1, m.sum()) * length[m])[:, None] * s
            T[m] *= 1.0 - (sigma_t(y) - sig0) / residual_bar
        return T, T0

    while alive.any():
        i = np.flatnonzero(alive)
        event = np.zeros(n, int)  # 1 real collision, 2 ground, 3 top
        flying = i
        while flying.size:
            t = rng.exponential(1.0 / sigma_bar, flying.size)
            dz = d[flying, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_top = np.where(dz > 0, (h - o[flying, 2]) / dz, np.inf)
                t_gnd = np.where(dz < 0, -o[flying, 2] / dz, np.inf)
            top = (t >= t_top) & (t_top <= t_gnd)
            gnd = (t >= t_gnd) & ~top
            inside = ~(top | gnd)
            event[flying[top]] = 3
            gi = flying[gnd]
            o[gi] = o[gi] + t_gnd[gnd, None] * d[gi]
            o[gi, 2] = 0.0
            event[gi] = 2
            ci = flying[inside]
            x = o[ci] + t[inside, None] * d[ci]
            st = sigma_t(x)
            tentative += ci.size
            xr, mu, phi = np.clip((h - x[:, 2]) / h, 0, 1), np.clip(d[ci, 2], -1, 1), folded_azimuth(d[ci, 0], d[ci, 1], s)
            src = fld.in_scatter(xr, mu, phi) - fld.radiance(xr, mu, phi)
            score[ci] += beta[ci] * ((st - sig0) / sigma_bar)[:, None] * src
            o[ci] = x
            real = rng.uniform(0, 1, ci.size) < st / sigma_bar
            event[ci[real]] = 1
            flying = ci[~real]
        alive[i[event[i] == 3]] = False
        ri = i[event[i] == 1]
        if ri.size:
            T, T0 = sun_T(o[ri])
            score[ri] += beta[ri] * w * (disort.hg_phase(d[ri] @ s, g) * E * (T - T0))[:, None]
            beta[ri] *= w
            d[ri] = hg_sample(rng, d[ri], g)
        gi = i[event[i] == 2]
        if gi.size:
            T, T0 = sun_T(o[gi])
            score[gi] += beta[gi] * A / math.pi * (E * mu0 * (T - T0))[:, None]
            beta[gi] *= A
            d[gi] = cosine_up(rng, gi.size)
        bi = np.concatenate([ri, gi])
        depth[bi] += 1
        rr = bi[depth[bi] >= rr_depth]
        q = np.minimum(beta[rr].max(axis=1), 1.0)
        keep = rng.uniform(0, 1, rr.size) < q
        beta[rr[keep]] /= q[keep, None]
        alive[rr[~keep]] = False
    return {"dL": score, "tentative": tentative}
