"""The renderer against independent radiative transfer: total reflectance R and
transmittance T of a homogeneous slab under a collimated, normally incident sun, from
Mitsuba (``hazestudy.slabscenes.measure_slab_rt``) and from adding-doubling
(``iadpython``, refractive index 1 everywhere)."""

from __future__ import annotations

import itertools

import numpy as np

#: Cases of the issue: albedo x optical thickness x g.
ALBEDOS = (0.9, 0.99)
THICKNESSES = (1.0, 10.0)
GS = (0.0, 0.85)
#: Quadrature points of adding-doubling (iadpython is reliable for 8..24, STUDY.md).
IAD_QUAD_PTS = 16
#: Pass criterion: |Mitsuba - AD| <= Z_MAX * s.e. + EDGE_TOL (finite-slab edges lose light).
Z_MAX = 3.0
EDGE_TOL = 0.005


def adding_doubling_rt(albedo: float, optical_thickness: float, g: float) -> tuple[float, float]:
    """Total (R, T) of a slab, collimated normal incidence, index-matched boundaries."""
    import iadpython as iad

    s = iad.Sample(a=albedo, b=optical_thickness, g=g, n=1.0, n_above=1.0, n_below=1.0, quad_pts=IAD_QUAD_PTS)
    r, t, *_ = s.rt()
    return float(r), float(t)


def compare(albedo, optical_thickness, g, spp: int, seeds) -> list[dict]:
    """Mitsuba mean, standard error, AD value, z-score and pass flag for R and T."""
    from .slabscenes import measure_slab_rt

    mc = measure_slab_rt(optical_thickness, albedo, g, spp=spp, seeds=seeds)
    ref = dict(zip(("R", "T"), adding_doubling_rt(albedo, optical_thickness, g)))
    rows = []
    for q in ("R", "T"):
        v = np.asarray(mc[q], float)
        mean, se = float(v.mean()), float(v.std(ddof=1) / np.sqrt(v.size))
        diff = mean - ref[q]
        rows.append({"albedo": albedo, "b": optical_thickness, "g": g, "quantity": q, "mitsuba": mean, "se": se,
                     "reference": ref[q], "z": diff / se if se > 0 else float("inf"),
                     "pass": abs(diff) <= Z_MAX * se + EDGE_TOL, "spp": spp, "seeds": list(map(int, seeds))})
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
            "criterion": f"pass: |Mitsuba - adding-doubling| <= {Z_MAX} s.e. + {EDGE_TOL} (finite-slab edge allowance); "
                         f"{len(seeds)} independent seeds of {spp} samples each; iadpython quad_pts {IAD_QUAD_PTS}"}
