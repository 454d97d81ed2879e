"""Flux conservation of a 3-D solver: a conservative patchy slab (albedo 1) over a black
ground, under a sun at the zenith; what leaves the medium box through each face, tallied,
must add up to what the sun puts in.

The box ``|x|, |y| <= extent``, ``0 <= z <= h`` is bounded by six rectangles, each exactly
one face, its normal pointing into the box, the medium on its normal side (Mitsuba's
``exterior``), a null BSDF, and an ``irradiancemeter`` on it: the meter's rays start on
the face and go into the box (cosine-weighted about the inward normal), so it measures the
mean irradiance ``E_i`` that arrives at face ``i`` from inside, i.e. the flux leaving
through it is ``E_i A_i``. No ground: a black ground absorbs exactly what crosses
``z = 0`` downwards, and so does empty space. No sky. Tallied, in units of the incident
flux ``E_sun A_top`` (the zenith sun enters through the top face only):

* ``R`` reflected: the top meter, ``E_top A_top``;
* ``T`` transmitted: the bottom meter (diffuse) plus the direct beam, which meters never
  see (a delta light), added in closed form: ``mean over the bottom face of
  exp(-tau(x, y))``, ``tau`` the column's vertical optical depth (Gauss-Legendre
  quadrature of the medium's own field, :data:`COLUMN_NODES` points a column over
  :data:`FACE_NODES` squared columns);
* ``S`` through the sides: the four side meters, ``sum E_i A_i``.

``R + T + S = 1`` within the Monte Carlo error: each meter is :data:`PASSES` independent
renders (seeds distinct between meters), its standard error from their spread, and the
errors of independent meters add in quadrature (the quadrature's error is far below).
The same tallies run with the ``haze`` integrator on ``hazeslab`` and with ``volpath`` on
the C++ grid medium of the same field (:mod:`hazestudy.checks.grid3d`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from hazestudy.infra.mitsuba_env import mitsuba
from . import grid3d, slabscenes

#: The slab of the check: height [m], mean free path [m] (vertical optical thickness
#: h / mfp = 5 before the noise), lateral half-width [m], the noise (amplitude [1],
#: scale [m], seed), the phase function's g [1].
SLAB = {"h": 20.0, "mfp": 4.0, "extent": 60.0, "noise_amplitude": 0.5, "noise_scale": 10.0, "noise_seed": 3,
        "g": 0.7}
#: Sun irradiance [W/m^2] (any: every tally is relative to it).
SUN_IRRADIANCE = 1.0
#: Samples per pass, passes per meter, base seed.
SPP, PASSES, SEED = 4096, 8, 31
#: Gauss-Legendre nodes along a column and along each horizontal axis of the bottom face.
COLUMN_NODES, FACE_NODES = 48, 192
#: Cell spacing of the C++ grid [m] (grid3d's rule: 1/20 of the noise scale).
GRID_SPACING_M = grid3d.NOISE_SPACING_SCALES * SLAB["noise_scale"]
#: Faces: name -> (centre, rotation (axis, degrees) taking +z to the inward normal, half sizes).
_FACES = ("top", "bottom", "x-", "x+", "y-", "y+")


def params(slab: dict = SLAB) -> dict:
    """Scene-parameter form of ``slab`` (as :func:`grid3d.procedural_grid` reads it)."""
    return {"h": slab["h"], "mfp": [slab["mfp"]] * 3, "extent": slab["extent"], "profile": "uniform",
            "scale_height": 50.0, "edge_width": 5.0, "noise_amplitude": slab["noise_amplitude"],
            "noise_scale": slab["noise_scale"], "noise_seed": slab["noise_seed"]}


def _face_transform(name: str, e: float, h: float):
    """``rectangle`` to_world of face ``name``: its local +z the box's inward normal."""
    T = mitsuba().ScalarTransform4f
    if name in ("top", "bottom"):
        flip = T().rotate([1.0, 0.0, 0.0], 180.0) if name == "top" else T()
        return T().translate([0.0, 0.0, h if name == "top" else 0.0]) @ T().scale([e, e, 1.0]) @ flip
    axis, sign = name[0], 1.0 if name[1] == "+" else -1.0
    # rotate +z onto -sign * axis (inward), then place the face at sign * e
    to = T().rotate([0.0, 1.0, 0.0], -90.0 * sign) if axis == "x" else T().rotate([1.0, 0.0, 0.0], 90.0 * sign)
    where = [sign * e, 0.0, 0.5 * h] if axis == "x" else [0.0, sign * e, 0.5 * h]
    half = [0.5 * h, e, 1.0] if axis == "x" else [e, 0.5 * h, 1.0]
    return T().translate(where) @ to @ T().scale(half)


def face_area(name: str, slab: dict = SLAB) -> float:
    """Area [m^2] of face ``name``."""
    e, h = slab["extent"], slab["h"]
    return 4.0 * e * e if name in ("top", "bottom") else 2.0 * e * h


def scene(medium: dict, integrator: str, slab: dict = SLAB, spp: int = SPP) -> dict:
    """The check's scene dict: the six metered faces around ``medium``, the zenith sun."""
    e, h = slab["extent"], slab["h"]
    out = {"type": "scene", "integrator": slabscenes.integrator() | {"type": integrator}, "haze": medium,
           "sun": {"type": "directional", "direction": [0.0, 0.0, -1.0],
                   "irradiance": {"type": "rgb", "value": SUN_IRRADIANCE}}}
    for name in _FACES:
        sensor = {"type": "irradiancemeter", "medium": {"type": "ref", "id": "haze"},
                  # distinct seeds: Mitsuba's dict parser would merge identical sub-trees
                  "sampler": {"type": "independent", "sample_count": int(spp), "seed": _FACES.index(name)},
                  "film": {"type": "hdrfilm", "width": 1, "height": 1, "rfilter": {"type": "box"},
                           "pixel_format": "rgb", "component_format": "float32"}}
        out[f"face_{name}"] = {"type": "rectangle", "to_world": _face_transform(name, e, h), "bsdf": {"type": "null"},
                               "exterior": {"type": "ref", "id": "haze"}, f"{name}_meter": sensor}
    return out


def direct_transmittance(extinction, slab: dict = SLAB) -> float:
    """Mean over the bottom face of ``exp(-tau)``, ``tau`` the vertical optical depth of
    ``extinction`` (a function of points (..., 3) [m], 1/m) over ``0 <= z <= h``."""
    e, h = slab["extent"], slab["h"]
    xz, wz = np.polynomial.legendre.leggauss(COLUMN_NODES)
    xf, wf = np.polynomial.legendre.leggauss(FACE_NODES)
    z, x = 0.5 * h * (xz + 1.0), e * xf
    X, Y = np.meshgrid(x, x, indexing="ij")
    tau = np.zeros_like(X)
    for zi, wi in zip(z, wz):
        tau += 0.5 * h * wi * extinction(np.stack([X, Y, np.full_like(X, zi)], -1))
    return float(np.sum(np.outer(wf, wf) * np.exp(-tau)) / 4.0)


def tally(mi_scene, slab: dict = SLAB, spp: int = SPP, passes: int = PASSES, seed: int = SEED) -> dict:
    """Each face's outgoing flux over the incident one: mean and standard error over
    ``passes`` renders of its meter (grey: the channel mean), and process CPU seconds."""
    mi = mitsuba()
    ids = [s.id() for s in mi_scene.sensors()]
    incident = SUN_IRRADIANCE * face_area("top", slab)
    out, t0 = {}, time.process_time()
    for k, name in enumerate(_FACES):
        idx = ids.index(f"{name}_meter")
        v = [float(np.mean(np.asarray(mi.render(mi_scene, sensor=idx, seed=seed + k * passes + p, spp=spp))[..., :3]))
             for p in range(passes)]
        flux = np.array(v) * face_area(name, slab) / incident
        out[name] = (float(flux.mean()), float(flux.std(ddof=1) / math.sqrt(passes)))
    out["seconds"] = time.process_time() - t0
    return out


def balance(faces: dict, t_direct: float) -> dict:
    """``R``, ``T`` (diffuse + ``t_direct``), ``S`` and ``R + T + S`` with standard errors
    (independent meters: in quadrature); ``z`` of the sum against 1."""
    def total(names):
        return sum(faces[n][0] for n in names), math.sqrt(sum(faces[n][1] ** 2 for n in names))
    r, t_d, s = total(["top"]), total(["bottom"]), total(["x-", "x+", "y-", "y+"])
    sum_, sum_se = total(_FACES)
    sum_ += t_direct
    return {"R": r[0], "R_se": r[1], "T": t_d[0] + t_direct, "T_diffuse": t_d[0], "T_direct": t_direct, "T_se": t_d[1],
            "S": s[0], "S_se": s[1], "sum": sum_, "sum_se": sum_se, "z": (sum_ - 1.0) / sum_se,
            "faces": {n: list(faces[n]) for n in _FACES}, "seconds": faces["seconds"]}


def check(engine: str = "haze", slab: dict = SLAB, spp: int = SPP, passes: int = PASSES, seed: int = SEED,
          albedo: float = 1.0) -> dict:
    """The balance with ``engine`` ``haze`` (on ``hazeslab``) or ``cpp`` (``volpath`` on
    the C++ grid of the same field); ``albedo`` other than 1 is the check's negative
    control (absorption then loses flux)."""
    mi = mitsuba()
    p = params(slab)
    box = dict(bottom=0.0, top=slab["h"], extent=slab["extent"], profile="uniform")
    noise = {k: slab[k] for k in ("noise_amplitude", "noise_scale", "noise_seed")}
    if engine == "haze":
        medium = slabscenes.haze_medium(1.0 / slab["mfp"], albedo, slab["g"], **box, **noise)
        extinction = lambda pts: grid3d.procedural_field(p, pts)  # noqa: E731
        integrator = "haze"
    elif engine == "cpp":
        grid = grid3d.procedural_grid(p, GRID_SPACING_M)
        medium = grid3d.heterogeneous_dict(grid, albedo, slab["g"])
        extinction, integrator = grid.eval, "volpath"
    else:
        raise ValueError(f"flux3d: engine={engine!r} must be 'haze' or 'cpp'")
    faces = tally(mi.load_dict(scene(medium, integrator, slab, spp)), slab, spp, passes, seed)
    return {"engine": engine, "albedo": albedo, **balance(faces, direct_transmittance(extinction, slab))}
