"""The patchy-haze methods (:mod:`analysis.corrected.patchy`): the effective transmittance's
closed forms and limits, ``effective`` and ``column`` against ``twostream`` where they must
agree, the column table against quadrature, their shaders on llvmpipe against numpy
(the comparison of tests/test_shader.py), ``hazestudy model`` and the scorer."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import fields, model as M, patchy_score
from analysis.corrected import patchy as P
from analysis.corrected.physics import ScenePhysics
from plugins.density_field import field_for_box
from test_shader import _compare, _geometry_from_rays, _stiff_rays
from tolerances import EXACT

PHYS = ScenePhysics(mfp=10.0, albedo=0.99, g=0.7, layer_top=100.0, sun_elevation_deg=45.0, sun_irradiance=1.0,
                    sky_radiance=0.05, ground_albedo=0.3)
#: The test field: lognormal, CV 1, correlation length 15 m, on a 100 m box of 16 x 24 x 24 voxels.
FIELD_SHAPE, FIELD_CV, FIELD_ELL = (16, 24, 24), 1.0, 15.0



def _field(period=None, filter="linear", extent=50.0):
    span = period or (2 * extent, 2 * extent)
    d = fields.lognormal(FIELD_SHAPE, (100.0 / FIELD_SHAPE[0], span[1] / FIELD_SHAPE[1], span[0] / FIELD_SHAPE[2]),
                         FIELD_CV, FIELD_ELL, 5).astype(np.float64)
    return field_for_box(d, extent, 0.0, PHYS.box_top, period, filter)


def _patchy(field, cv=FIELD_CV, ell=FIELD_ELL, physics=PHYS):
    return P.PatchyPhysics(physics, field, cv, ell, float(field.data.mean()) if field is not None else 1.0)


def _rays(eye_frac=0.5, physics=PHYS):
    rays = _stiff_rays(physics, eye_frac * physics.layer_top)
    return rays, _geometry_from_rays(*rays[:4], rays[4], physics, np.float64)


# ----------------------------------------------------------------- the closed forms
def test_path_variance_factor_limits_and_series():
    """g(0) = 1, x g(x) -> 2 (the variance 2 CV^2 t ell sigma of a long path), 0 at inf; the
    series and the closed form meet at G_SERIES; against the double integral by quadrature."""
    from scipy import integrate

    x = np.array([0.0, 1e-6, P.G_SERIES * (1 - 1e-12), P.G_SERIES, 2.0, 1e3, np.inf])
    g = P.path_variance_factor(x)
    assert g[0] == 1 and g[-1] == 0 and abs(g[-2] * x[-2] - 2) < 3e-3
    assert abs(g[2] - g[3]) < 2e-10  # the series' truncation, 2 x^9 / 11! = 1e-10 at x = 0.5
    for xi in (0.3, 2.0, 7.0):
        want = 2 * integrate.quad(lambda r: (xi - r) * np.exp(-r), 0, xi)[0] / xi ** 2
        assert abs(P.path_variance_factor(np.array(xi)) - want) < 1e-12


def test_effective_transmittance_is_the_gamma_mean_and_exceeds_the_mean_fields():
    """exp(-tau_e) is E[exp(-tau)] for tau ~ gamma of mean t and variance CV^2 t^2 g (quadrature
    of scipy's gamma density in y = ln x, where the integrand is smooth), >= exp(-t)
    everywhere, equal at CV 0 or ell 0, increasing with t."""
    from scipy import integrate, stats

    t = np.geomspace(1e-4, 300, 60)
    checked = 0
    for cv, ell, s in ((0.3, 10.0, 5.0), (1.0, 15.0, 40.0), (2.0, 3.0, 1e3)):
        e = P.effective_depth(t, s, cv, ell)
        var = cv * cv * t * t * P.path_variance_factor(np.array(s / ell))
        for ti, vi, ei in list(zip(t, var, e))[::6]:
            a, theta = ti * ti / vi, vi / ti
            if not 0.2 <= a <= 50:
                continue
            pdf = stats.gamma(a, scale=theta)
            mid = np.log(ti)
            f = lambda y: np.exp(-np.exp(y) + pdf.logpdf(np.exp(y)) + y)  # noqa: E731
            total = sum(integrate.quad(f, lo, hi, epsabs=0, epsrel=1e-12, limit=200)[0]
                        for lo, hi in ((-400.0, mid - 3), (mid - 3, mid + 3), (mid + 3, mid + 8)))
            log_mean = np.log(total)
            assert abs(log_mean + ei) < 1e-8 * max(1, ei), (cv, ti, log_mean, -ei)
            checked += 1
        assert np.all(e <= t) and np.all(np.diff(e) > 0)
    assert checked >= 6
    np.testing.assert_array_equal(P.effective_depth(t, 5.0, 0.0, 10.0), t)
    np.testing.assert_array_equal(P.effective_depth(t, 5.0, 1.0, 0.0), t)


# ----------------------------------------------------------------- limits against twostream
@pytest.mark.parametrize("cv, ell", [(0.0, 15.0), (1.0, 0.0)])
def test_effective_without_variability_is_twostream(cv, ell):
    _, g = _rays()
    pp = P.PatchyPhysics(PHYS, None, cv, ell, 2.0)
    np.testing.assert_allclose(M.radiance(g, pp, "effective"), M.radiance(g, pp.mean_physics, "twostream"),
                               rtol=EXACT)


def test_effective_is_brighter_through_patchy_haze_and_converges_in_its_nodes():
    """A black-sky view of a surface through patchy haze transmits more (T_e >= e^-t); the
    default node rule against 8x finer nodes over the same span (41 pieces): measured max
    relative difference 4e-3 on these rays (asserted below 1 %)."""
    _, g = _rays()
    pp = _patchy(None)
    base = M.radiance(g, pp.mean_physics, "twostream")
    eff = P.effective_radiance(g, pp)
    fine = P.effective_radiance(g, pp, segments=41, ratio=4.0 ** 0.125)
    rel = np.abs(eff - fine) / fine
    assert np.all(np.isfinite(eff)) and rel.max() < 1e-2, rel.max()
    assert not np.allclose(eff, base)


@pytest.mark.parametrize("c, period, filt", [(1.0, None, "linear"), (0.5, (60.0, 40.0), "nearest")])
def test_column_of_a_constant_field_is_twostream(c, period, filt):
    """A constant field c: the march, the column table (ratio c) and the tail give twostream's
    mean slab exactly, up to rounding."""
    _, g = _rays()
    f = field_for_box(np.full((4, 5, 6), c), 50.0, 0.0, PHYS.box_top, period, filt)
    pp = P.PatchyPhysics(PHYS, f, 0.0, 0.0, c)
    np.testing.assert_allclose(M.radiance(g, pp, "column"), M.radiance(g, pp.mean_physics, "twostream"),
                               rtol=1e-11)


def test_column_table_against_quadrature():
    """The table's column depth at random points against the column integral of the field's
    own lookup (trapezoids of 1 cm): measured median 1e-3, max 2e-2 relative (the table's linear
    interpolation between nodes of a piecewise-quadratic integral; at the nodes it is the
    sub-step rule's); asserted at 3x."""
    f = _field(period=(100.0, 100.0))
    pp = _patchy(f)
    table = P.column_table(pp)
    rng = np.random.default_rng(3)
    pts = rng.uniform([-50, -50, 0], [150, 50, 95], size=(40, 3))
    got = table.lookup(np, pts[:, 0], pts[:, 1], pts[:, 2])
    want = []
    for x, y, z0 in pts:
        z = np.linspace(z0, 100.0, int((100.0 - z0) / 0.01) + 2)
        want.append(np.trapezoid(f.lookup(np, np.full(z.shape, x), np.full(z.shape, y), z), z) / (100.0 - z0))
    want = np.array(want)
    rel = np.abs(got - want) / want
    assert np.median(rel) < 3e-3 and rel.max() < 6e-2, (np.median(rel), rel.max())


# ----------------------------------------------------------------- shaders against numpy
@pytest.mark.parametrize("method", ["effective", "column"])
@pytest.mark.parametrize("case", ["spanning", "periodic_nearest", "eye_above"])
def test_patchy_shader_matches_numpy(ctx, method, case):
    """float32 shader against float64 numpy on the stiff rays of tests/test_shader.py, to
    FLOAT32 where float32 numpy is conditioned. Measured max relative difference 5e-7
    (effective) and 3e-6 (column)."""
    f = _field(period=(100.0, 100.0), filter="nearest") if case == "periodic_nearest" else _field()
    rays, _ = _rays(1.5 if case == "eye_above" else 0.5)
    _compare(ctx, method, _patchy(f), None, rays)


def test_patchy_shaders_on_a_traced_scene(ctx):
    from hazestudy import scenes
    from hazestudy.engines.geometry import compute_geometry

    spec = scenes.resolve("inside", {"width": 16, "height": 16})
    g = compute_geometry(spec, offsets=())
    physics = ScenePhysics.from_scene_params(spec.params)
    f = field_for_box(_field().data, spec.params["extent"], 0.0, physics.box_top, (100.0, 100.0), "linear")
    for method in P.PATCHY_METHODS:
        _compare(ctx, method, _patchy(f, physics=physics), None, (g.view_dir, g.distance, g.albedo, g.normal, g.eye_z))


def test_export_refuses_without_a_field_and_names_the_params():
    from analysis.glsl import export_shader

    with pytest.raises(ValueError, match="density field"):
        export_shader("column", _patchy(None))
    with pytest.raises(ValueError, match="PatchyPhysics"):
        export_shader("effective", PHYS)
    ex = export_shader("column", _patchy(_field((100.0, 100.0))))
    assert ex.sampler("haze_density").repeat == (True, True, False) and "haze_eff_cv" not in ex.library
    assert "uniform float haze_eff_ell" in export_shader("effective", _patchy(None)).library


# ----------------------------------------------------------------- the command and the scorer
def test_model_command_images_the_patchy_methods(tmp_path, capsys):
    from analysis import exr
    from hazestudy.cli import main

    np.save(tmp_path / "d.npy", _field().data.astype(np.float32))
    sets = ["--set", "width=8", "--set", "height=8", "--set", f"density_file={tmp_path / 'd.npy'}"]
    assert main(["model", "inside", *sets, "--method", "effective", "--param", "ell=12",
                 "--out", str(tmp_path / "e.exr")]) == 0
    _, meta = exr.read_exr(tmp_path / "e.exr")
    assert meta["model_params"]["correlation_length"] == 12 and meta["param_sources"]["cv"] == "measured on the field"
    assert main(["model", "inside", *sets, "--method", "column", "--out", str(tmp_path / "c.exr")]) == 0
    assert main(["model", "inside", *sets, "--method", "column", "--param", "lambda=3", "--out", str(tmp_path)]) == 2
    assert "unknown for the patchy-haze methods" in capsys.readouterr().err


def test_shader_command_exports_the_patchy_methods(tmp_path, capsys):
    """``hazestudy shader`` writes effective's and column's GLSL (column with its two 3-D
    textures), the statistics from ``--param`` or the field; refusals in one line."""
    from hazestudy.cli import main

    np.save(tmp_path / "d.npy", _field().data.astype(np.float32))
    field = ["--set", f"density_file={tmp_path / 'd.npy'}"]
    assert main(["shader", "--method", "column", *field, "--out", str(tmp_path / "c")]) == 0
    assert {p.name for p in (tmp_path / "c").iterdir()} >= {"haze_column.glsl", "haze_density.npy",
                                                            "haze_column_ratio.npy", "README.md"}
    assert main(["shader", "--method", "effective", "--param", "cv=0.8", "--param", "ell=20",
                 "--out", str(tmp_path / "e")]) == 0
    text = (tmp_path / "e" / "haze_effective.glsl").read_text()
    assert "0.8" in text and "20" in text
    assert main(["shader", "--method", "column", "--out", str(tmp_path / "n")]) == 2
    assert "needs a density field" in capsys.readouterr().err
    assert main(["shader", "--method", "table", "--param", "cv=1", "--out", str(tmp_path / "t")]) == 2
    assert "only the patchy-haze methods" in capsys.readouterr().err


def test_score_is_zero_for_the_method_that_made_the_reference():
    """The scorer on a reference that is ``column``'s own image: column scores 0 per pixel and
    on area means; the mean-fed twostream does not; the blocks count only scored pixels."""
    from analysis import perception

    _, g = _rays()
    pp = _patchy(_field())
    images = patchy_score.method_images(g, pp)
    ref = images["column"]
    out = patchy_score.score(ref, g, pp, perception.scene_white({}), block=4, images=images)
    assert out["pixel"]["column"]["de00"]["p90"] == 0 and out["area"]["column"]["abs_rel"]["median"] == 0
    assert out["pixel"]["twostream"]["abs_rel"]["median"] > 0 and set(out["pixel"]) == set(patchy_score.SCORED)
    assert 0 < out["blocks"] <= 16


def test_shader_cost_times_the_patchy_methods_on_a_field(tmp_path):
    """The shader-cost measurement takes the patchy methods when given a field (their
    shaders agree with numpy there as everywhere), and the report says when it was not."""
    from analysis.glsl.timing import measure_methods
    from hazestudy.engines.geometry import float32_trace
    from hazestudy.scenes.patchy import patchy_physics
    from hazestudy.stages.report_patchy import shader_text

    spec, g = float32_trace("inside", 16)
    np.save(tmp_path / "d.npy", _field().data.astype(np.float32))
    pp = patchy_physics({**spec.params, "density_file": str(tmp_path / "d.npy"), "density_period": "100,100"})
    out = measure_methods(g, spec.params, 3, 1, lambda *_: None, patchy=pp)["methods"]
    assert set(P.PATCHY_METHODS) <= set(out)
    assert all(out[m]["max_rel_vs_numpy"] < 1e-4 and out[m]["shader_cost_vs_paper"] > 0 for m in P.PATCHY_METHODS)
    assert "not measured" in shader_text({"methods": {k: v for k, v in out.items() if k not in P.PATCHY_METHODS}})
    assert "× the paper's cost" in shader_text({"methods": out, "patchy_field": {"shape": [8, 16, 16]}})
