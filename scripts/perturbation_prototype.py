"""Prototype run of the perturbation estimator (docs/PHYSICS.md 15.6, 15.8): patchy haze
(the ``hazeslab`` noise) in ``inside_up`` at 16 x 16 px, no panels, eye inside, by the
numpy walk of :mod:`analysis.perturbation.walk`, against a path-tracer render.

Not wired into the study or the CLI. Per camera ray ``L = L0_d(eye, v)`` (the solver,
exact) ``+ dL``; majorant ``(1 + a) / mfp`` (``|n| <= 1``), the sun's residual tracked
with ``a / mfp`` (weights ``1 - n``). Camera rays are the path tracer's sensor's (random
offsets per sample, shared by the pixels). Usage: ``python scripts/perturbation_prototype.py
REF.exr [spp] [amplitude] [seed] [save.npz]`` (``REF.exr`` from ``hazestudy render
inside_up --set width=16 --set height=16 --set noise_amplitude=A``; "" for none);
``PERTURB_RES="n_x,n_mu,n_phi,quad_mu,quad_phi"`` picks another table resolution.
Prints the per-pixel agreement (z-scores) and the noise.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np


def main(ref_path: str, spp: int = 64, amplitude: float = 0.3, seed: int = 1, save: str = "") -> None:
    from analysis import disort, exr
    from analysis.corrected.physics import ScenePhysics
    from analysis.corrected.table import folded_azimuth
    from analysis.perturbation.field import FieldResolution, build_field
    from analysis.perturbation.walk import walk
    from hazestudy import scenes
    from hazestudy.engines.geometry import trace
    from plugins.haze_medium import Noise

    W = H = 16
    spec = scenes.resolve("inside_up", {"width": W, "height": H, "noise_amplitude": amplitude})
    p = spec.params
    phys = ScenePhysics.from_scene_params(p)
    sig0, a = 1.0 / float(p["mfp"][0]), amplitude
    noise = Noise(p["noise_scale"], p["noise_seed"])
    t0 = time.perf_counter()
    res = os.environ.get("PERTURB_RES")
    fld = build_field(phys, FieldResolution(*map(int, res.split(","))) if res else FieldResolution())
    t_build = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    rays = trace(spec.load(), W, H, tuple((float(x), float(y)) for x, y in rng.uniform(0, 1, (spp, 2))))
    eye, d0 = rays["origin"], rays["d"].reshape(-1, 3)
    n = d0.shape[0]
    t0 = time.perf_counter()
    tau_eye = (phys.layer_top - eye[2]) * sig0
    phi_v = np.degrees(folded_azimuth(d0[:, 0], d0[:, 1], phys.sun_dir))
    L0_eye = np.stack([disort.solve(phys.slab(c)).radiance(np.full(n, tau_eye), np.clip(d0[:, 2], -1, 1), phi_v)
                       for c in range(3)], -1)
    out = walk(fld, eye, d0, lambda x: sig0 * (1.0 + a * noise(np, x[:, 0], x[:, 1], x[:, 2])),
               (1.0 + a) * sig0, a * sig0, rng)
    wall = time.perf_counter() - t0
    dL = out["dL"].reshape(spp, H, W, 3)
    L = L0_eye.reshape(spp, H, W, 3) + dL
    mean, var = L.mean(axis=0), L.var(axis=0, ddof=1) / spp
    print(f"field build {t_build:.1f} s; walk {wall:.1f} s for {n} paths, {out['tentative']} tentative collisions")
    print(f"dL share of the pixel: median {np.median(np.abs(dL.mean(0)) / mean):.3e}")
    print(f"relative noise (std of the mean / mean): median {np.median(np.sqrt(var) / mean):.3e}")
    if save:  # the image and its variance, for comparing two runs (e.g. two table resolutions)
        np.savez(save, mean=mean, var=var)
    if ref_path:
        layers, _ = exr.read_exr(ref_path)
        rm, rv = layers[""], layers["var"]
        z = (mean - rm) / np.sqrt(var + rv)
        print(f"reference noise median {np.median(np.sqrt(rv) / rm):.3e}; rel diff median "
              f"{np.median(np.abs(mean / rm - 1)):.3e}, image mean {mean.mean() / rm.mean() - 1:+.3e}")
        print(f"z: mean {z.mean():+.3f}, std {z.std():.3f}, |z|>3 {np.sum(np.abs(z) > 3)} of {z.size}")


if __name__ == "__main__":
    args = sys.argv[1:]
    main(args[0] if args else "", *[f(v) for f, v in zip((int, float, int, str), args[1:])])
