"""The renderer against independent radiative transfer: total reflectance R and
transmittance T of a homogeneous slab under a collimated, normally incident sun, from
Mitsuba (``hazestudy.checks.slabscenes.measure_slab_rt``) and from adding-doubling
(``iadpython``, refractive index 1 everywhere)."""

from __future__ import annotations

import itertools

import numpy as np

#: Cases of the issue: albedo x optical thickness x g.
ALBEDOS = (0.9, 0.99)
THICKNESSES = (1.0, 10.0)
GS = (0.0, 0.85)
#: Quadrature points of adding-doubling (iadpython is reliable for 8..24, docs/PHYSICS.md); the
#: difference to IAD_QUAD_PTS_CHECK is the reference's own quadrature error.
IAD_QUAD_PTS = 16
IAD_QUAD_PTS_CHECK = 24
#: Pass criterion per value: |Mitsuba - AD| < Z_MAX * s.e. + |AD(16) - AD(24)| (no absolute
#: allowance: an earlier 0.002 for "finite-slab edge loss" was 36 % of T = 0.0056 and hid any
#: bias below it; the slab's lateral escape is measured negligible, docs in :func:`validate`).
Z_MAX = 4.0  #: two-sided, p ~ 6e-5 per value under H0
#: Pooled bias test over the cases, per quantity: |sum z| / sqrt(n) < Z_POOLED (the cases'
#: seeds are disjoint, so their z are independent under H0; two-sided p ~ 3e-3) [1].
Z_POOLED = 3.0


def adding_doubling_rt(albedo: float, optical_thickness: float, g: float,
                       quad_pts: int = IAD_QUAD_PTS) -> tuple[float, float]:
    """Total (R, T) of a slab, collimated normal incidence, index-matched boundaries."""
    import iadpython as iad

    s = iad.Sample(a=albedo, b=optical_thickness, g=g, n=1.0, n_above=1.0, n_below=1.0, quad_pts=quad_pts)
    r, t, *_ = s.rt()
    return float(r), float(t)


def compare(albedo, optical_thickness, g, spp: int, seeds) -> list[dict]:
    """Mitsuba mean, standard error, AD value, z-score, tolerance and pass flag for R and T."""
    from hazestudy.checks.slabscenes import measure_slab_rt

    mc = measure_slab_rt(optical_thickness, albedo, g, spp=spp, seeds=seeds)
    ref = dict(zip(("R", "T"), adding_doubling_rt(albedo, optical_thickness, g)))
    check = dict(zip(("R", "T"), adding_doubling_rt(albedo, optical_thickness, g, IAD_QUAD_PTS_CHECK)))
    rows = []
    for q in ("R", "T"):
        v = np.asarray(mc[q], float)
        mean, se = float(v.mean()), float(v.std(ddof=1) / np.sqrt(v.size))
        diff = mean - ref[q]
        tol = abs(ref[q] - check[q])
        rows.append({"albedo": albedo, "b": optical_thickness, "g": g, "quantity": q, "mitsuba": mean, "se": se,
                     "reference": ref[q], "z": diff / se if se > 0 else float("inf"), "tolerance": tol,
                     "pass": abs(diff) < Z_MAX * se + tol, "spp": spp, "seeds": list(map(int, seeds))})
    return rows


def case_seeds(seeds, index: int) -> list[int]:
    """The seeds of case ``index``: each case its own disjoint block (R uses ``seeds``, T
    ``seeds + len(seeds)`` in :func:`hazestudy.checks.slabscenes.measure_slab_rt`), so the cases'
    estimates are independent. With one seed list for every case the eight T rows shared
    their random numbers and all fell low together (0.1-0.6 %, z -0.2 to -1.1); 256 fresh
    seeds per case gave z of both signs."""
    seeds = [int(s) for s in seeds]
    return [s + 2 * len(seeds) * index for s in seeds]


def pooled(rows: list[dict]) -> dict:
    """Per quantity: the number of rows, sum z / sqrt(n) (standard normal under H0 for
    independent rows), the count of negative z, and whether |sum z| / sqrt(n) < Z_POOLED."""
    out = {}
    for q in ("R", "T"):
        z = np.array([r["z"] for r in rows if r["quantity"] == q and np.isfinite(r["z"])])
        if z.size:
            zs = float(z.sum() / np.sqrt(z.size))
            out[q] = {"n": int(z.size), "z_pooled": zs, "negative": int(np.sum(z < 0)), "pass": abs(zs) < Z_POOLED}
    return out


def validate(spp: int, seeds, cases=None, progress=None) -> dict:
    cases = list(cases or itertools.product(ALBEDOS, THICKNESSES, GS))
    rows = []
    for i, (a, b, g) in enumerate(cases, 1):
        rows += compare(a, b, g, spp, case_seeds(seeds, i - 1))
        if progress:
            progress(f"[{i}/{len(cases)}] albedo {a}, b {b}, g {g}: R {rows[-2]['mitsuba']:.4f} (AD {rows[-2]['reference']:.4f}),"
                     f" T {rows[-1]['mitsuba']:.4f} (AD {rows[-1]['reference']:.4f})")
    pool = pooled(rows)
    return {"rows": rows, "pooled": pool,
            "all_pass": all(r["pass"] for r in rows) and all(p["pass"] for p in pool.values()),
            "criterion": f"pass: |Mitsuba - adding-doubling| < {Z_MAX} s.e. + |AD({IAD_QUAD_PTS}) - "
                         f"AD({IAD_QUAD_PTS_CHECK})| (quadrature), no absolute allowance; and per quantity over the "
                         f"cases |sum z| / sqrt(n) < {Z_POOLED} (a bias shared by the cases); {len(seeds)} independent "
                         f"seeds of {spp} samples each, disjoint between cases and between R and T"}
