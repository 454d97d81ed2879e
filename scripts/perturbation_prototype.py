"""Prototype of the perturbation estimator (docs/PHYSICS.md 15.6), numpy, for one case only:
a uniform-profile slab with the ``hazeslab`` noise (patchy haze), no panels, eye inside.

Not wired into the study or the CLI. Per camera ray: ``L = L0_d(eye, v)`` (the solver,
exact) ``+ dL``, ``dL`` by the null-collision walk in the true medium: constant majorant
``(1 + a) / mfp`` (``|n| <= 1``), at each tentative collision the score ``beta (sigma_t -
sigma_t0) / sigma_bar (j0 - L0_d)`` from :mod:`analysis.perturbation.field`; at a real one
the sun's NEE difference ``beta w p(v . s) E (T - T0)`` (``T`` by ratio tracking of the
noise residual on top of ``T0``, both toward the sun), then an HG bounce; at the ground
``beta A/pi E mu0 (T - T0)`` and a cosine bounce; through the top the walk ends. Camera
rays are the path tracer's sensor's (random offsets per sample, shared by the pixels).
Usage: ``python scripts/perturbation_prototype.py REF.exr [spp] [amplitude] [seed] [save.npz]``: prints the
per-pixel agreement with the reference render (z-scores) and the noise.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

#: Bounces after which Russian roulette starts (the haze integrator's rr_depth) [1].
RR_DEPTH = 5


def main(ref_path: str, spp: int = 64, amplitude: float = 0.3, seed: int = 1, save: str = "") -> None:
    from analysis import disort, exr
    from analysis.corrected.physics import ScenePhysics
    from analysis.corrected.table import folded_azimuth
    from analysis.perturbation.field import build_field
    from hazestudy import scenes
    from hazestudy.engines.geometry import trace
    from plugins.haze_medium import Noise

    spec = scenes.resolve("inside_up", {"width": 16, "height": 16, "noise_amplitude": amplitude})
    p = spec.params
    assert p["profile"] == "uniform" and len(set(p["mfp"])) == 1, "prototype: uniform grey profile only"
    phys = ScenePhysics.from_scene_params(p)
    mfp, h, a = float(p["mfp"][0]), float(p["h"]), amplitude
    w, A = np.asarray(p["albedo"]), np.asarray(p["ground_albedo"])
    E, g = float(p["sun_irradiance"]), float(p["g"])
    s = phys.sun_dir
    mu0 = s[2]
    noise = Noise(p["noise_scale"], p["noise_seed"])
    t0 = time.perf_counter()
    import os

    from analysis.perturbation.field import FieldResolution

    # PERTURB_RES="n_x,n_mu,n_phi,quad_mu,quad_phi" picks another table resolution
    res = os.environ.get("PERTURB_RES")
    fld = build_field(phys, FieldResolution(*map(int, res.split(","))) if res else FieldResolution())
    t_build = time.perf_counter() - t0
    sols = [disort.solve(phys.slab(c)) for c in range(3)]
    rng = np.random.default_rng(seed)
    W, H = 16, 16
    scene = spec.load()
    rays = trace(scene, W, H, tuple((float(x), float(y)) for x, y in rng.uniform(0, 1, (spp, 2))))
    eye = rays["origin"]
    d0 = rays["d"].reshape(-1, 3)
    n = d0.shape[0]
    t0 = time.perf_counter()
    # the camera term: the solver at the eye's depth, exact
    tau_eye = (h - eye[2]) / mfp
    phi_v = np.degrees(folded_azimuth(d0[:, 0], d0[:, 1], s))
    L0_eye = np.stack([sols[c].radiance(np.full(n, tau_eye), np.clip(d0[:, 2], -1, 1), phi_v) for c in range(3)], -1)

    sig0, sigbar = 1.0 / mfp, (1.0 + a) / mfp
    o = np.broadcast_to(eye, (n, 3)).copy()
    d = d0.copy()
    beta = np.ones((n, 3))
    score = np.zeros((n, 3))
    alive = np.ones(n, bool)

    def sigma_t(x):
        return sig0 * (1.0 + a * noise(np, x[:, 0], x[:, 1], x[:, 2]))

    def sun_T(x):
        """(T, T0) toward the sun from points x: T0 closed form, T = T0 x ratio tracking of
        the residual a n / mfp with majorant a / mfp (weights 1 - n)."""
        length = (h - x[:, 2]) / mu0
        T0 = np.exp(-length * sig0)
        k = rng.poisson(a * sig0 * length)
        T = T0.copy()
        for j in range(int(k.max()) if k.size else 0):
            m = k > j
            u = rng.uniform(0, 1, m.sum()) * length[m]
            y = x[m] + u[:, None] * s
            T[m] *= 1.0 - noise(np, y[:, 0], y[:, 1], y[:, 2])
        return T, T0

    def fetch_view(x, dd):
        xr = np.clip((h - x[:, 2]) / h, 0, 1)
        ph = folded_azimuth(dd[:, 0], dd[:, 1], s)
        return xr, np.clip(dd[:, 2], -1, 1), ph

    depth = np.zeros(n, int)
    tentative = 0
    while alive.any():
        i = np.flatnonzero(alive)
        # one flight: tentative collisions until a real one, the ground or the top
        flying = i
        event = np.zeros(n, int)  # 1 real collision, 2 ground, 3 top
        while flying.size:
            t = rng.exponential(1.0 / sigbar, flying.size)
            dz = d[flying, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_top = np.where(dz > 0, (h - o[flying, 2]) / dz, np.inf)
                t_gnd = np.where(dz < 0, -o[flying, 2] / dz, np.inf)
            hit_top = (t >= t_top) & (t_top <= t_gnd)
            hit_gnd = (t >= t_gnd) & ~hit_top
            inside = ~(hit_top | hit_gnd)
            event[flying[hit_top]] = 3
            gi = flying[hit_gnd]
            o[gi] = o[gi] + t_gnd[hit_gnd, None] * d[gi]
            o[gi, 2] = 0.0
            event[gi] = 2
            ci = flying[inside]
            x = o[ci] + t[inside, None] * d[ci]
            st = sigma_t(x)
            tentative += ci.size
            xr, mu, ph = fetch_view(x, d[ci])
            src = fld.in_scatter(xr, mu, ph) - fld.radiance(xr, mu, ph)
            score[ci] += beta[ci] * ((st - sig0) / sigbar)[:, None] * src
            o[ci] = x
            real = rng.uniform(0, 1, ci.size) < st / sigbar
            event[ci[real]] = 1
            flying = ci[~real]
        top = i[event[i] == 3]
        alive[top] = False
        # real collisions: the sun's NEE difference, then an HG bounce
        ri = i[event[i] == 1]
        if ri.size:
            T, T0 = sun_T(o[ri])
            cos_s = d[ri] @ s
            score[ri] += beta[ri] * w * (disort.hg_phase(cos_s, g) * E * (T - T0))[:, None]
            beta[ri] *= w
            d[ri] = _hg_sample(rng, d[ri], g)
        gi = i[event[i] == 2]
        if gi.size:
            T, T0 = sun_T(o[gi])
            score[gi] += beta[gi] * A / math.pi * (E * mu0 * (T - T0))[:, None]
            beta[gi] *= A
            d[gi] = _cosine_up(rng, gi.size)
        bi = np.concatenate([ri, gi])
        depth[bi] += 1
        rr = bi[depth[bi] >= RR_DEPTH]
        q = np.minimum(beta[rr].max(axis=1), 1.0)
        keep = rng.uniform(0, 1, rr.size) < q
        beta[rr[keep]] /= q[keep, None]
        alive[rr[~keep]] = False
    wall = time.perf_counter() - t0
    L = (L0_eye + score).reshape(spp, H, W, 3)
    mean, var = L.mean(axis=0), L.var(axis=0, ddof=1) / spp
    print(f"field build {t_build:.1f} s; walk {wall:.1f} s for {n} paths, {tentative} tentative collisions")
    print(f"dL share of the pixel: median {np.median(np.abs(score.reshape(spp, H, W, 3).mean(0)) / mean):.3e}")
    print(f"relative noise (std of the mean / mean): median {np.median(np.sqrt(var) / mean):.3e}")
    if save:  # the image and its variance, for comparing two runs (e.g. two table resolutions)
        np.savez(save, mean=mean, var=var)
    if ref_path:
        layers, _ = exr.read_exr(ref_path)
        rm, rv = layers[""], layers["var"]
        z = (mean - rm) / np.sqrt(var + rv)
        print(f"reference noise median {np.median(np.sqrt(rv) / rm):.3e}; rel diff median "
              f"{np.median(np.abs(mean / rm - 1)):.3e}, mean {np.mean(mean / rm - 1):+.3e}")
        print(f"z: mean {z.mean():+.3f}, std {z.std():.3f}, |z|>3 {np.mean(np.abs(z) > 3):.3f}, "
              f"pooled z of the image mean {(mean - rm).sum() / math.sqrt((var + rv).sum()):+.2f}")


def _frame(d):
    t = np.where(np.abs(d[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(d, t)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(d, e1)


def _hg_sample(rng, d, g):
    from analysis.perturbation.field import hg_cosine

    ct = hg_cosine(rng.uniform(0, 1, d.shape[0]), g)
    st = np.sqrt(np.clip(1 - ct * ct, 0, 1))
    psi = rng.uniform(0, 2 * math.pi, d.shape[0])
    e1, e2 = _frame(d)
    out = ct[:, None] * d + st[:, None] * (np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _cosine_up(rng, k):
    r, psi = np.sqrt(rng.uniform(0, 1, k)), rng.uniform(0, 2 * math.pi, k)
    return np.stack([r * np.cos(psi), r * np.sin(psi), np.sqrt(np.clip(1 - r * r, 0, 1))], -1)


if __name__ == "__main__":
    args = sys.argv[1:]
    main(args[0] if args else "", *[f(v) for f, v in zip((int, float, int, str), args[1:])])
