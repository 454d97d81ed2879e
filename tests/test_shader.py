"""Exported GLSL shaders, executed on Mesa's llvmpipe through headless EGL, against numpy.

For every method of ``analysis.model.ALL_METHODS`` and geometries of every camera scene
kind (a 16x16 Mitsuba trace each) plus stiff synthetic rays, the shader's float32 output
must match numpy's float64 evaluation (on the same float32-rounded inputs) to
``FLOAT32`` wherever numpy's own float32 evaluation does (as tests/test_model.py treats
float32), and be finite everywhere. No EGL: the tests fail and say what to install.

The ``table`` shader interpolates by the sampler (LINEAR): Mesa's llvmpipe filters float
textures with float weights (3.5e-6 relative at most against float64 numpy, measured on
32x32 traces). Hardware that filters with 8-bit fractional weights differs by more:
emulated in numpy on 64x64 traces, median 4e-5 and max 2.1e-4 relative, CIEDE2000 at most
0.005, below the table's own error against the solver (~8e-4) but above FLOAT32 at a few
pixels: on such a GPU this comparison would fail there, by design of the filter.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from analysis import model as M
from analysis.glsl import EXPORTERS, export_shader
from analysis.glsl.runner import run_shader
from analysis.corrected.physics import ScenePhysics
from tolerances import FLOAT32

#: Camera scene kinds (the probe kind has no camera image).
KINDS = ("inside", "inside_up", "above_down", "above")
#: Trace size per kind [px].
TRACE_PX = 16
#: Least fraction of pixels that must be comparable (float32 numpy conditioned) [1].
MIN_COMPARABLE = 0.9



def _geometry_from_rays(d, dist, albedo, normal, eye_z, physics, dtype):
    """A :class:`~analysis.model.Geometry` of per-pixel rays in ``dtype``."""
    d, dist, albedo, normal = (np.asarray(a).astype(dtype) for a in (d, dist, albedo, normal))
    sky = ~np.isfinite(dist) | (dist >= 1e30)
    with np.errstate(invalid="ignore"):
        surf = np.where(sky, np.nan, dtype(eye_z) + np.where(sky, 0, dist) * d[..., 2])
    return M.Geometry(layer_top=dtype(physics.layer_top), eye_z=dtype(eye_z), sin_phi=np.clip(d[..., 2], -1, 1),
                      distance=np.where(sky, np.inf, dist).astype(dtype), surface_z=surf.astype(dtype),
                      albedo=np.where(sky[..., None], 0, albedo).astype(dtype), sky=sky,
                      sky_radiance=physics.sky_radiance.astype(dtype), view_dir=d, normal=normal,
                      sun_dir=physics.sun_dir)


def _params(method, physics, hp, dtype):
    if method in M.METHODS:
        return M.HazeParams(mfp=hp.mfp.astype(dtype), delta=dtype(hp.delta), n0=hp.n0.astype(dtype), a=dtype(hp.a))
    return physics


def _compare(ctx, method, physics, hp, rays):
    d, dist, albedo, normal, eye_z = rays
    f32 = np.float32
    d, dist, albedo, normal = (np.asarray(a, np.float64).astype(f32) for a in (d, dist, albedo, normal))
    eye_z = f32(eye_z)
    got = run_shader(export_shader(method, physics, hp), d, dist, albedo, eye_z, normal, physics.sun_dir, ctx=ctx)
    ref = M.radiance(_geometry_from_rays(d, dist, albedo, normal, eye_z, physics, np.float64),
                     _params(method, physics, hp, np.float64), method)
    single = M.radiance(_geometry_from_rays(d, dist, albedo, normal, eye_z, physics, f32),
                        _params(method, physics, hp, f32), method)
    assert np.all(np.isfinite(got)), f"{method}: non-finite shader output"
    tiny = 1e6 * float(np.finfo(f32).tiny)
    normal = np.abs(ref) > tiny  # clear of float32's subnormal range (light deep in a thick layer)
    ok = (np.abs(single - ref) <= FLOAT32 * np.abs(ref)) & normal
    frac = ok.sum() / max(normal.sum(), 1)
    assert normal.any() and frac >= MIN_COMPARABLE, f"{method}: only {frac:.0%} of values conditioned in float32"
    np.testing.assert_allclose(got[ok], ref[ok], rtol=FLOAT32, atol=0, err_msg=method)
    return got, ref


@pytest.fixture(scope="module")
def traced():
    """(physics, HazeParams, rays) of a 16x16 Mitsuba trace of each camera kind."""
    from hazestudy.engines.geometry import compute_geometry
    from hazestudy import scenes

    out = {}
    for kind in KINDS:
        spec = scenes.resolve(kind, {"width": TRACE_PX, "height": TRACE_PX})
        g = compute_geometry(spec, offsets=())
        physics = ScenePhysics.from_scene_params(spec.params)
        out[kind] = (physics, M.physical_params(spec.params), (g.view_dir, g.distance, g.albedo, g.normal, g.eye_z))
    return out


@pytest.mark.parametrize("method", sorted(M.ALL_METHODS))
@pytest.mark.parametrize("kind", KINDS)
def test_shader_matches_numpy_on_traced_scenes(ctx, traced, method, kind):
    physics, hp, rays = traced[kind]
    got, ref = _compare(ctx, method, physics, hp, rays)
    assert got.shape == ref.shape == (TRACE_PX, TRACE_PX, 3)


def _stiff_rays(physics, eye_z, n=16):
    """Rays that stress the closed forms: exactly horizontal (d = inf inside), straight up
    (k = 1/lambda - delta sin(phi) = 0 with delta = 1/lambda), grazing, distances of
    thousands of mean free paths, sky and surfaces, random directions."""
    rng = np.random.default_rng(7)
    v = rng.normal(size=(n, n, 3))
    v[0, :] = [1.0, 0.0, 0.0]  # horizontal
    v[1, :] = [0.0, 0.0, 1.0]  # straight up: k = 0 for delta = 1/lambda
    v[2, :] = [1.0, 0.3, -1e-7]  # grazing down
    v[3, :] = [0.2, -1.0, -1.0]  # down, toward the ground
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    mfp = float(physics.mfp[0])
    dist = mfp * 10.0 ** rng.uniform(-3, 3.5, size=(n, n))  # up to ~3000 mean free paths
    dist[::3] = np.inf
    dist[0, ::2] = np.inf
    # a surface cannot lie below the ground: stop downward rays there
    with np.errstate(divide="ignore"):
        ground = np.where(v[..., 2] < 0, eye_z / -np.minimum(v[..., 2], -1e-300), np.inf)
    dist = np.where(np.isinf(dist) & (v[..., 2] < 0), ground, np.minimum(dist, ground))
    normal = rng.normal(size=(n, n, 3))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    return v, dist, np.full((n, n, 3), 0.4), normal, eye_z


STIFF = {
    # name: (layer top [m], mfp [m], eye height as a fraction of the top, profile)
    "eye_at_top": (100.0, 10.0, 1.0, "uniform"),
    # 3 mfp below the top of a 3000-mfp layer: the segments of the near surfaces are tiny
    # differences of heights of 3 km (float32 ulp 2.4e-4 m); the table method takes them
    # from ScenePhysics.antiderivative_step (before that, float32 numpy agreed with float64
    # on 81 % of the values: T and the end depth came from z_end - z_eye)
    "deep_layer": (3000.0, 1.0, 0.999, "uniform"),
    "deep_exponential": (3000.0, 1.0, 0.999, "exponential"),
    "deep_soft_top": (3000.0, 1.0, 0.999, "soft_top"),
    "eye_above": (100.0, 10.0, 1.5, "uniform"),
    "eye_near_ground": (100.0, 10.0, 1e-3, "uniform"),
}


@pytest.mark.parametrize("method", sorted(M.ALL_METHODS))
@pytest.mark.parametrize("case", sorted(STIFF))
def test_shader_stiff_cases_are_finite_and_match(ctx, method, case):
    top, mfp, frac, profile = STIFF[case]
    physics = ScenePhysics(mfp=mfp, albedo=0.99, g=0.7, layer_top=top, sun_elevation_deg=45.0, sun_irradiance=1.0,
                           sky_radiance=0.05, ground_albedo=0.3, profile=profile, scale_height=0.3 * top,
                           edge_width=0.01 * top)
    hp = M.HazeParams(mfp=np.full(3, mfp), delta=1.0 / mfp, n0=np.full(3, 0.275), a=0.1)
    _compare(ctx, method, physics, hp, _stiff_rays(physics, frac * top))


def test_every_method_has_a_shader():
    assert set(EXPORTERS) == set(M.ALL_METHODS)


def test_export_names_missing_params():
    physics = ScenePhysics(mfp=10.0, albedo=0.99, g=0.7, layer_top=100.0, sun_elevation_deg=45.0,
                           sun_irradiance=1.0, sky_radiance=0.05, ground_albedo=0.3)
    with pytest.raises(ValueError, match="HazeParams"):
        export_shader("paper", physics, None)
    with pytest.raises(ValueError, match="no shader"):
        export_shader("nope", physics, None)


def test_cli_writes_files_and_names_bad_params(tmp_path, capsys):
    from hazestudy.cli import main

    assert main(["shader", "--method", "table", "--scene", "inside", "--out", str(tmp_path / "t")]) == 0
    tab = np.load(tmp_path / "t" / "haze_radiance_table.npy")
    assert tab.dtype == np.float32 and tab.ndim == 4 and tab.shape[-1] == 4
    assert (tmp_path / "t" / "README.md").read_text().count("haze_pixel") >= 1
    assert main(["shader", "--method", "paper", "--params", str(tmp_path / "none.json"), "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "c.json").write_text('{"scenes": {"inside": {"map": {"delta": 0.01}}}}')
    assert main(["shader", "--method", "paper", "--params", str(tmp_path / "c.json"), "--key", "zz",
                 "--out", str(tmp_path)]) == 2
    assert "--key 'zz': no such fit" in capsys.readouterr().err
    assert math.isfinite(float(replace(M.physical_params(), a=0.1).a))


def test_bench_shader_runs_and_reports(capsys):
    """``hazestudy bench shader`` at 32 px: every exported method, figures printed (not timed)."""
    from hazestudy.cli import main

    assert main(["bench", "shader", "--shader-px", "32", "--frames", "5"]) == 0
    out = capsys.readouterr().out
    assert all(f"  {m}" in out for m in EXPORTERS) and "paper's cost/px" in out
