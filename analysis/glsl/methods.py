"""What each method of ``analysis.model.ALL_METHODS`` exports: GLSL sources, parameters
(uniforms, constants) and float tables. One exporter per method family."""

from __future__ import annotations

import math

import numpy as np

from analysis.model import METHODS
from analysis.corrected.physics import PROFILES, ScenePhysics

from .uniforms import Constant, Sampler, Uniform

#: ``HAZE_METHOD`` of paper.glsl per method of the paper's family.
PAPER_FAMILY = {"exact": 0, "paper": 1, "simulator": 2}


def paper_family(method: str, physics: ScenePhysics, params) -> dict:
    """Eqs. (2), (6), (7)/(8) with :class:`~analysis.model.HazeParams` ``params``; the
    scene gives the layer top and the sky."""
    if params is None:
        raise ValueError(f"method {method!r} needs HazeParams (calibrated or physical), got None")
    consts = [Constant("HAZE_METHOD", PAPER_FAMILY[method], f"{method}: 0 exact (7), 1 paper (8), 2 simulator",
                       define=True)]
    if method == "simulator":
        sim = METHODS["simulator"]
        consts += [Constant("HAZE_SIM_T_FACTOR", sim.t_factor, "t = factor d / V [1]"),
                   Constant("HAZE_KOSCHMIEDER", sim.koschmieder, "V = constant * lambda [1]")]
    uniforms = [
        Uniform("float", "haze_layer_top", physics.layer_top, "h, height of the layer top [m]"),
        Uniform("vec3", "haze_mfp", params.mfp, "lambda, mean free path per channel, eq. (2) [m]"),
        Uniform("float", "haze_delta", params.delta, "delta, decay of the light profile (6) [1/m]"),
        Uniform("vec3", "haze_n0", params.n0, "N0, mean radiance at the layer top [radiance]"),
        Uniform("vec3", "haze_sky_radiance", physics.sky_radiance, "radiance of the sky dome [radiance]"),
    ]
    note = (f"Weber-Fechner a = {float(params.a):g} (a display preference, not fitted): under the study's one "
            "display model (docs/PHYSICS.md 3.6) the display shows this linear colour; a acts only through the floor "
            "N0 exp((clamp - 1) / a) of the stray light, which this function does not apply.")
    return {"sources": ["common.glsl", "paper.glsl"], "constants": consts, "uniforms": uniforms,
            "textures": {}, "notes": [note]}


def profile_part(physics: ScenePhysics) -> tuple:
    """Constants and uniforms of profile.glsl (the corrected methods' extinction profile)."""
    from analysis.corrected.segments import FLAT_MU

    s = physics.soft_scale
    consts = [Constant("HAZE_PROFILE", PROFILES.index(physics.profile), f"{physics.profile}: 0 uniform, "
                       "1 exponential, 2 soft_top", define=True),
              Constant("HAZE_FLAT_MU", FLAT_MU, "below this |w_z| a segment's tau is local extinction x length [1]")]
    uniforms = [
        Uniform("float", "haze_layer_top", physics.layer_top, "h, nominal layer top [m]"),
        Uniform("float", "haze_box_top", physics.box_top, "top of the medium (h, or soft_top's z_max) [m]"),
        Uniform("float", "haze_scale_height", physics.scale_height, "H of the exponential profile [m]"),
        Uniform("float", "haze_soft_scale", s, "s, logistic scale of the soft_top edge [m]"),
        Uniform("float", "haze_soft_norm", 1.0 + math.exp(-physics.layer_top / s), "soft_top normalisation [1]"),
        Uniform("vec3", "haze_mfp", physics.mfp, "mean free path 1/sigma_t at the ground per channel [m]"),
        Uniform("vec3", "haze_tau_total", physics.tau_total(), "vertical optical depth of the layer [1]"),
        Uniform("float", "haze_F_total", physics.antiderivative_step(0.0, physics.box_top),
                "F(box top) - F(0), the profile's integral [m]"),
    ]
    return consts, uniforms


def solved_for(physics: ScenePhysics) -> str:
    """What a corrected method's exported constants were solved for (a README note)."""
    return (f"albedo {physics.albedo.tolist()}, g {physics.g:g}, sun elevation {physics.sun_elevation_deg:g} deg "
            f"(only the sun's azimuth may change), sun irradiance {physics.sun_irradiance:g}, sky "
            f"{physics.sky_radiance.tolist()}, ground albedo {physics.ground_albedo.tolist()}")


def table_family(method: str, physics: ScenePhysics, params) -> dict:
    """The ``table`` method: profile constants and the scene's two tables."""
    from analysis.corrected.methods import CORRECTED_METHODS

    table = CORRECTED_METHODS[method].table(physics)
    consts, uniforms = profile_part(physics)
    notes = [f"Tables solved for {solved_for(physics)}; resolution {table.resolution}."]
    textures = {"haze_radiance_table": rgba(radiance_texture(table.radiance)),
                "haze_irradiance_table": rgba(table.irradiance)}
    return {"sources": ["common.glsl", "profile.glsl", "table.glsl"], "constants": consts, "uniforms": uniforms,
            "textures": textures, "notes": notes}


def radiance_texture(radiance: np.ndarray) -> np.ndarray:
    """The radiance table (n_x, 2 n_mu, n_phi, 3) with two guard rows between its
    hemispheres (n_x, 2 n_mu + 2, n_phi, 3): rows ``[down block, its last row, the up
    block's first row, up block]``, so that a filtered fetch at the edge of either block
    (a weight of a few ulp on the neighbouring row) reads a copy of the edge, never the
    other hemisphere (table.glsl's ``haze_view_coord``)."""
    n_mu = radiance.shape[1] // 2
    down, up = radiance[:, :n_mu], radiance[:, n_mu:]
    return np.concatenate([down, down[:, -1:], up[:, :1], up], axis=1)


def rgba(table: np.ndarray) -> np.ndarray:
    """float32 (..., 4) with the RGB table and alpha 0 (RGBA32F is filterable everywhere)."""
    out = np.zeros(table.shape[:-1] + (4,), np.float32)
    out[..., :3] = table
    return out


def twostream_family(method: str, physics: ScenePhysics, params) -> dict:
    """The ``twostream`` method: profile constants and the scene's two-stream solution."""
    from analysis.corrected import twostream as TS

    ts = TS.coefficients(physics)
    consts, uniforms = profile_part(physics)
    uniforms += [Uniform("vec3", f"haze_ts_{name}", getattr(ts, name), comment) for name, comment in (
        ("scale", "s = 1 - w g^2, tau' = s tau [1]"), ("k", "mode rate in tau' [1]"),
        ("gamma1", "two-stream gamma1 [1]"), ("gamma2", "two-stream gamma2 [1]"),
        ("amp_top", "A of exp(-k tau') [E]"), ("amp_bottom", "B of exp(-k (T' - tau')) [E]"),
        ("c_up", "particular F_up / exp(-tau'/mu0) [E]"), ("c_dn", "particular F_dn / exp(-tau'/mu0) [E]"),
        ("tau_scaled", "T', scaled optical depth of the layer [1]"))]
    uniforms += [
        Uniform("float", "haze_ts_mu0", ts.mu0, "cosine of the sun's zenith angle [1]"),
        Uniform("vec3", "haze_albedo", physics.albedo, "single-scattering albedo [1]"),
        Uniform("float", "haze_g", physics.g, "Henyey-Greenstein asymmetry [1]"),
        Uniform("float", "haze_sun_irradiance", physics.sun_irradiance, "E0 normal to the beam [E]"),
        Uniform("vec3", "haze_sky_radiance", physics.sky_radiance, "isotropic sky [E per sr]"),
        Uniform("vec3", "haze_ground_albedo", physics.ground_albedo, "Lambertian ground at infinity [1]"),
    ]
    notes = [f"Two-stream solution for {solved_for(physics)}."]
    return {"sources": ["common.glsl", "profile.glsl", "twostream.glsl", "twostream_pixel.glsl"], "constants": consts, "uniforms": uniforms,
            "textures": {}, "notes": notes}


def _patchy_physics(method: str, physics):
    from analysis.corrected.patchy import PatchyPhysics

    if not isinstance(physics, PatchyPhysics):
        raise ValueError(f"method {method!r} needs PatchyPhysics (the scene's physics with its density field), "
                         f"got {type(physics).__name__}")
    return physics


def effective_family(method: str, physics, params) -> dict:
    """The ``effective`` method: twostream's uniforms for the mean slab, the field's CV and
    correlation length, and the piecewise-exponential transmittance's node rule."""
    from analysis.corrected import patchy as P

    pp = _patchy_physics(method, physics)
    part = twostream_family(method, pp.mean_physics, params)
    part["constants"] += [
        Constant("HAZE_EFF_SEGMENTS", P.EFFECTIVE_SEGMENTS, "pieces of the piecewise-exponential transmittance",
                 define=True),
        Constant("HAZE_EFF_RATIO", P.EFFECTIVE_RATIO, "ratio of successive nodes' distances [1]"),
        Constant("HAZE_EFF_FIRST", P.EFFECTIVE_FIRST, "first node at this fraction of min(ell, mfp) [1]"),
        Constant("HAZE_G_SERIES", P.G_SERIES, "g(x) by its series below this [1]"),
        Constant("HAZE_LOG1P_SERIES", P.LOG1P_SERIES, "log1p(y)/y by its series below this [1]")]
    part["uniforms"] += [
        Uniform("float", "haze_eff_cv", pp.cv, "coefficient of variation of the density [1]"),
        Uniform("float", "haze_eff_ell", pp.correlation_length, "correlation length of the density [m]")]
    part["sources"] = ["common.glsl", "profile.glsl", "twostream.glsl", "patchy.glsl", "effective.glsl"]
    part["notes"] = part["notes"] + [f"Mean density {pp.mean_density:g} (mfp above is the mean field's)."]
    return part


def column_family(method: str, physics, params) -> dict:
    """The ``column`` method: twostream's uniforms for the mean slab, the field and its
    column table as one-channel 3-D textures, their placement and the march's step rule."""
    from analysis.corrected import patchy as P

    pp = _patchy_physics(method, physics)
    if pp.field is None:
        raise ValueError(f"method {method!r} needs a density field (the scene's density_file) for its texture")
    f = pp.field
    table = P.column_table(pp)
    part = twostream_family(method, pp.mean_physics, params)
    nx, ny, nz = f.shape_xyz
    voxel = min(f.size[0] / nx, f.size[1] / ny, f.size[2] / nz)
    part["constants"] += [Constant("HAZE_COLUMN_MAX_STEPS", P.COLUMN_MAX_STEPS, "most march steps per ray", define=True)]
    part["uniforms"] += [
        Uniform("vec3", "haze_field_origin", f.origin, "lower corner of the field (one period in x, y) [m]"),
        Uniform("vec3", "haze_field_size", f.size, "extent of the field's texture [m]"),
        Uniform("vec3", "haze_column_z", (table.origin[2], table.size[2], 0.0),
                "column table's z origin and extent (texel centres on the nodes) [m]"),
        Uniform("float", "haze_mean_density", pp.mean_density, "<d>, the field's mean [1]"),
        Uniform("float", "haze_column_step", voxel / P.COLUMN_STEPS_PER_VOXEL, "march step target [m]"),
        Uniform("float", "haze_column_reach", P.COLUMN_TAU_MAX * float(min(pp.physics.mfp)) / pp.mean_density,
                "longest marched part of a segment (the rest in the mean field) [m]")]
    wrap = (f.periodic, f.periodic, False)
    part["textures"] = {"haze_density": f.data[..., None].astype(np.float32),
                        "haze_column_ratio": table.data[..., None].astype(np.float32)}
    part["samplers"] = {"haze_density": Sampler(f.filter, wrap), "haze_column_ratio": Sampler("linear", wrap)}
    part["sources"] = ["common.glsl", "profile.glsl", "twostream.glsl", "patchy.glsl", "column.glsl"]
    part["notes"] = part["notes"] + [f"Density field {nx}x{ny}x{nz} voxels ({f.filter}, "
                                     f"{'periodic' if f.periodic else 'spanning the box'}), column table "
                                     f"{table.data.shape[0]} heights; mean density {pp.mean_density:g}."]
    return part


#: method name -> exporter(method, physics, params) -> dict.
EXPORTERS = {**{m: paper_family for m in PAPER_FAMILY}, "table": table_family, "twostream": twostream_family}
#: The patchy-haze methods' exporters (their ``physics`` a PatchyPhysics; not in model.ALL_METHODS).
PATCHY_EXPORTERS = {"effective": effective_family, "column": column_family}
