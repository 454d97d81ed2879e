"""Synthetic calibration problems (tests, coverage checks and the ``calibrate`` benchmark).

A synthetic scene is a :class:`~analysis.model.Geometry` built analytically (no
Mitsuba): rows are view elevations, every other column holds a vertical target panel
at its own distance, the rest see ground or sky. Its "reference" is the model itself
at known parameters plus Gaussian noise of a known relative size, so a calibration
must recover the parameters within its credible intervals.
"""

from __future__ import annotations

import numpy as np

from analysis import constants as C
from analysis.calibration.datasets import Dataset
from analysis.model import Geometry, HazeParams, display, light_profile, radiance

#: Eye heights of the synthetic scene kinds [m] and their elevation ranges [deg].
SYNTH_KINDS = {
    "inside": (C.EYE_INSIDE_Z_M, (-40.0, 30.0)),
    "inside_up": (0.9 * C.LAYER_TOP_M, (-10.0, 60.0)),
    "above_down": (C.EYE_ABOVE_Z_M, (-70.0, -20.0)),
    "above": (C.EYE_ABOVE_Z_M, (5.0, 60.0)),
}
#: Relative standard error of the synthetic references (a typical render's) [1].
SYNTH_REL_NOISE = 0.05
#: Target panels: horizontal distances span [SYNTH_TARGET_MIN_M, SYNTH_TARGET_MAX_M].
SYNTH_TARGET_MIN_M = 5.0
SYNTH_TARGET_MAX_M = 80.0
#: The benchmark's problem: four scene kinds of this size plus a probe [px].
BENCH_SIZE_PX = 64


def synthetic_geometry(kind: str = "inside", shape=(16, 16), h: float = C.LAYER_TOP_M) -> Geometry:
    """Analytic per-pixel geometry of a synthetic scene (see the module docstring)."""
    eye_z, (lo, hi) = SYNTH_KINDS[kind]
    rows, cols = shape
    phi = np.radians(np.linspace(hi, lo, rows))[:, None] * np.ones((1, cols))
    s, c = np.sin(phi), np.cos(phi)
    x_t = np.geomspace(SYNTH_TARGET_MIN_M, SYNTH_TARGET_MAX_M, cols)[None, :] * np.ones((rows, 1))
    panel = (np.arange(cols) % 2 == 0)[None, :] & np.ones((rows, 1), dtype=bool)
    with np.errstate(divide="ignore"):
        d_ground = np.where(s < 0, eye_z / -s, np.inf)
    d_panel = x_t / c
    z_panel = eye_z + d_panel * s
    # kind "above": panels stand on a plateau, all above the layer top
    z_base = h + 10.0 if kind == "above" else 0.0
    hit_panel = panel & (z_panel >= z_base) & (d_panel < d_ground)
    distance = np.where(hit_panel, d_panel, d_ground)
    sky = ~np.isfinite(distance)
    surface_z = np.where(sky, np.nan, np.where(hit_panel, z_panel, 0.0))
    albedo = np.where(hit_panel[..., None], C.TARGET_ALBEDO, np.where(sky[..., None], 0.0, C.GROUND_ALBEDO))
    albedo = np.broadcast_to(albedo, shape + (3,)).copy()
    return Geometry(layer_top=h, eye_z=eye_z, sin_phi=s, distance=distance, surface_z=surface_z,
                    albedo=albedo, sky=sky, sky_radiance=np.full(3, C.SKY_RADIANCE))


def true_params(mfp=(12.0, 10.0, 8.0), delta=0.04, n0=(0.3, 0.32, 0.35), a=0.3) -> HazeParams:
    return HazeParams(mfp=np.asarray(mfp, float), delta=delta, n0=np.asarray(n0, float), a=a)


def scene_params(truth: HazeParams, h: float = C.LAYER_TOP_M) -> dict:
    return {"h": h, "mfp": truth.mfp.tolist(), "albedo": C.ALBEDO, "g": C.HG_G}


def synthetic_dataset(kind: str, truth: HazeParams, rng: np.random.Generator, *, shape=(16, 16),
                      method: str = "paper", rel_noise: float = SYNTH_REL_NOISE, target: str = "linear",
                      key: str | None = None, scene: dict | None = None) -> Dataset:
    """A synthetic image dataset with known answer (``scene``: its scene parameters,
    default :func:`scene_params` of the truth; they set the perceptual white).

    ``target="linear"``: the reference is ``radiance(truth)`` plus Gaussian noise of
    relative sd ``rel_noise`` (its variance image says so); only the linear
    likelihood is used. ``target="perceptual"``: the reference is the radiance the truth's
    display shows (``display(truth)``, the one display model of docs/PHYSICS.md 3.6) with the
    same noise; only the perceptual likelihood is used (``a`` acts only through the clamp's
    floor: the fit holds it fixed).
    """
    geo = synthetic_geometry(kind, shape)
    if target == "linear":
        clean = radiance(geo, truth, method)
    else:  # what the truth's display shows (analysis.perception's one display model)
        clean = display(geo, truth, method)
    var = (rel_noise * clean) ** 2
    mean = clean + np.sqrt(var) * rng.standard_normal(clean.shape)
    return Dataset(key or f"{kind}_{target}", kind, scene if scene is not None else scene_params(truth), mean, var,
                   geometry=geo,
                   linear=target == "linear", perceptual=target == "perceptual")


def synthetic_probe(truth: HazeParams, rng: np.random.Generator, *, depths=None,
                    rel_noise: float = 0.02, key: str = "probe") -> Dataset:
    """Eq. (6) at ``depths`` [m] (default ``PROBE_DEPTHS_M``) with Gaussian noise."""
    depths = np.asarray(depths if depths is not None else C.PROBE_DEPTHS_M, dtype=np.float64)
    clean = light_profile(depths[:, None], truth.n0, truth.delta)[:, None, :]
    var = (rel_noise * clean) ** 2
    mean = clean + np.sqrt(var) * rng.standard_normal(clean.shape)
    return Dataset(key, "probe", scene_params(truth), mean, var, depths=depths)


def bench_problem(seed: int = 0, size: int = BENCH_SIZE_PX):
    """The default-sized problem: four 64x64 synthetic scenes (linear + perceptual) and a probe."""
    rng = np.random.default_rng(seed)
    truth = true_params()
    sets = []
    for kind in SYNTH_KINDS:
        geo = synthetic_geometry(kind, (size, size))
        clean = radiance(geo, truth, "paper")
        var = (SYNTH_REL_NOISE * clean) ** 2
        mean = clean + np.sqrt(var) * rng.standard_normal(clean.shape)
        sets.append(Dataset(kind, kind, scene_params(truth), mean, var, geometry=geo))
    sets.append(synthetic_probe(truth, rng))
    return sets, truth
