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
#: Pass criterion: |Mitsuba - AD| < Z_MAX * s.e. + RT_TOLERANCE + |AD(16) - AD(24)|.
Z_MAX = 4.0  #: two-sided, p ~ 6e-5 per value under H0
RT_TOLERANCE = 2e-3  #: finite-slab edge loss allowed in R and T [1]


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
        tol = RT_TOLERANCE + abs(ref[q] - check[q])
        rows.append({"albedo": albedo, "b": optical_thickness, "g": g, "quantity": q, "mitsuba": mean, "se": se,
                     "reference": ref[q], "z": diff / se if se > 0 else float("inf"), "tolerance": tol,
                     "pass": abs(diff) < Z_MAX * se + tol, "spp": spp, "seeds": list(map(int, seeds))})
    return rows


def validate(spp: int, seeds, cases=None, progress=None) -> dict:
    cases = list(cases or itertools.product(ALBEDOS, THICKNESSES, GS))
    rows = []
    for i, (a, b, g) in enumerate(cases, 1):
        rows += compare(a, b, g, spp, seeds)
        if progress:
            progress(f"[{i}/{len(cases)}] albedo {a}, b {b}, g {g}: R {rows[-2]['mitsuba']:.4f} (AD {rows[-2]['reference']:.4f}),"
                     f" T {rows[-1]['mitsuba']:.4f} (AD {rows[-1]['reference']:.4f})")
    return {"rows": rows, "all_pass": all(r["pass"] for r in rows),
            "criterion": f"pass: |Mitsuba - adding-doubling| < {Z_MAX} s.e. + {RT_TOLERANCE} (finite-slab edge "
                         f"allowance) + |AD({IAD_QUAD_PTS}) - AD({IAD_QUAD_PTS_CHECK})| (quadrature); {len(seeds)} "
                         f"independent seeds of {spp} samples each"}
