"""3-D haze against an independent 3-D solver (issue 21): the field generators and their
statistics, the ``gridvolume`` lookup, the grid's sampling error, per-pixel agreement of
``haze`` on ``hazeslab`` with ``volpath`` on Mitsuba's C++ ``heterogeneous`` grid medium
(:mod:`hazestudy.checks.grid3d`) with its power to fail, and flux conservation
(:mod:`hazestudy.checks.flux3d`)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import agreement, fields
from hazestudy.checks import flux3d, grid3d
from hazestudy.scenes import resolve
from tolerances import FLOAT32, Z_MAX

#: Seeds of the generator tests; their grid (nz, ny, nx) and spacing [m].
SEEDS, SHAPE, SPACING = range(8), (32, 64, 64), (2.0, 2.0, 2.0)


# --- Field generators -------------------------------------------------------------------
def _over_seeds(make, measure):
    v = np.array([measure(make(s)) for s in SEEDS])
    return v.mean(), v.std(ddof=1) / np.sqrt(len(v))


@pytest.mark.parametrize("cv", [0.3, 1.0])
def test_lognormal_hits_its_cv_and_correlation_length(cv):
    """Over seeds, the measured CV and 1/e length scatter about their targets (the length's
    target as the finite array measures it, :func:`fields.expected_correlation_length`)."""
    length = 10.0
    make = lambda s: fields.lognormal(SHAPE, SPACING, cv, length, s)  # noqa: E731
    d = make(0)
    assert d.dtype == np.float32 and d.shape == SHAPE and d.min() > 0
    assert d.mean() == pytest.approx(1.0, rel=FLOAT32)
    assert np.array_equal(d, make(0)) and not np.array_equal(d, make(1))
    m, se = _over_seeds(make, fields.measured_cv)
    assert abs(m - cv) < Z_MAX * se, (m, se)
    target = fields.expected_correlation_length(fields.lognormal_autocorrelation(cv, length), SHAPE, SPACING)
    m, se = _over_seeds(make, lambda a: fields.correlation_length(a, SPACING))
    assert abs(m - target) < Z_MAX * se, (m, se, target)
    if cv == 1.0:  # clear gaps: the docstring's 6.5 % of the volume below 0.2
        assert 0.04 < np.mean(d < 0.2) < 0.09


def test_smooth_random_and_step_statistics():
    make = lambda s: fields.smooth_random(SHAPE, SPACING, 10.0, 0.6, s)  # noqa: E731
    d = make(0)
    assert d.mean() == pytest.approx(1.0, rel=FLOAT32)
    assert min(d.min() - 0.4, 1.6 - d.max()) == pytest.approx(0.0, abs=FLOAT32) and d.min() >= 0.4 - FLOAT32
    target = fields.expected_correlation_length(fields.smooth_random_autocorrelation(10.0), SHAPE, SPACING)
    m, se = _over_seeds(make, lambda a: fields.correlation_length(a, SPACING))
    assert abs(m - target) < Z_MAX * se, (m, se, target)
    s = fields.step((2, 3, 10), (1.0, 1.0, 1.0), 3.0, 0.5, 2.0)
    assert np.array_equal(s[1, 2], [0.5] * 3 + [2.0] * 7)


def test_bad_field_inputs_are_one_line_errors():
    with pytest.raises(ValueError, match="amplitude"):
        fields.smooth_random(SHAPE, SPACING, 10.0, 1.0, 0)
    with pytest.raises(ValueError, match="cv"):
        fields.lognormal(SHAPE, SPACING, -0.1, 10.0, 0)
    with pytest.raises(ValueError, match="spacing"):
        fields.step(SHAPE, (1.0, 0.0, 1.0), 1.0, 1.0, 2.0)


# --- The gridvolume convention ----------------------------------------------------------
@pytest.mark.parametrize("filt", fields.FILTERS)
@pytest.mark.parametrize("wrap", fields.WRAPS)
def test_numpy_lookup_is_mitsubas_gridvolume(mi, filt, wrap):
    """:func:`fields.grid_lookup` against Mitsuba's own ``gridvolume`` at random points in
    and around an off-centre box (float32 positions)."""
    rng = np.random.default_rng(1)
    grid = grid3d.Grid(rng.random((5, 6, 7)).astype(np.float32), (-3.0, -2.0, 1.0), (6.0, 5.0, 4.0), filt, wrap)
    vol = mi.load_dict({"type": "gridvolume", "grid": grid.volume_grid(), "to_world": grid.to_world(),
                        "filter_type": grid.filter_type, "wrap_mode": wrap})
    p = (np.array(grid.lo) - 2.0 + (np.array(grid.size) + 4.0) * rng.random((20000, 3))).astype(np.float32)
    it = mi.Interaction3f()
    it.p = mi.Point3f(*(mi.Float(p[:, i]) for i in range(3)))
    got = np.array(vol.eval_1(it), dtype=np.float64) * grid.scale
    assert np.max(np.abs(got - grid.eval(p.astype(np.float64)))) < FLOAT32


def _scene_params(kind="inside", **over):
    return resolve(kind, {"extent": 60.0, **over}).params


@pytest.mark.parametrize("period", [None, (30.0, 20.0)], ids=["box", "periodic"])
def test_file_grid_is_the_hazeslab_convention(period):
    """The C++ grid of a file field is ``sigma_t0 d`` looked up over the box, or with a period
    repeating in x-y from the box corner (the one wrapped cell each side makes the clamped
    lookup periodic up to the faces); z clamped."""
    params = _scene_params()
    d = fields.smooth_random((10, 8, 12), (10.0, (period or (120, 120))[1] / 8, (period or (120, 120))[0] / 12),
                             10.0, 0.5, 3)
    grid = grid3d.file_grid(d, params, period, "linear")
    rng = np.random.default_rng(2)
    lo, size = np.array([-60.0, -60.0, 0.0]), np.array([120.0, 120.0, 100.0])
    p = lo + size * rng.random((5000, 3))
    span = np.array([*(period or (120.0, 120.0)), 100.0])
    if period is None:
        ref = fields.grid_lookup(d, lo, span, p)
    else:  # repeat in x-y, clamp in z: compare where z lies between the outer centres
        p[:, 2] = 5.0 + 90.0 * rng.random(len(p))
        ref = fields.grid_lookup(d, lo, span, p, wrap="repeat")
    assert np.max(np.abs(grid.eval(p) - 0.1 * ref)) < FLOAT32 * 0.1
    with pytest.raises(ValueError, match="uniform"):
        grid3d.file_grid(d, _scene_params(profile="exponential"), period)


# --- The grid's sampling error ----------------------------------------------------------
def test_sampling_error_falls_as_the_spacing_squared():
    """Away from the faces trilinear lookup errs by O(h^2): halving the spacing divides the
    chords' optical-depth error by ~4 (between 3 and 5)."""
    params = _scene_params(**grid3d.NOISE_CASES["noise"])
    err = [grid3d.sampling_error(params, grid3d.procedural_grid(params, h * params["noise_scale"]))
           for h in (2 * grid3d.NOISE_SPACING_SCALES, grid3d.NOISE_SPACING_SCALES)]
    assert 3.0 < err[0]["tau_rel_rms"] / err[1]["tau_rel_rms"] < 5.0, err


def _assert_grid_error_below_resolution(case, res):
    """The grid's optical-depth error is below a tenth of what the test resolves: its mean
    (a bias) against the bias test's acceptance, its rms (squared, over the pixels' own
    relative variance: the chi^2 excess it could cause) against the chi^2 test's s.e."""
    e = grid3d.sampling_error(resolve(case.kind, case.overrides).params, case.grid)
    assert abs(e["tau_rel_mean"]) + Z_MAX * e["tau_rel_mean_se"] < 0.1 * res["bias_limit"] * res["mean_rel_diff_se"]
    assert e["tau_rel_rms"] ** 2 / res["pixel_rel_var_median"] < 0.1 * res["chi2_se"], (e, res)


# --- Agreement with the C++ grid medium, and its power ---------------------------------
@pytest.fixture(scope="module")
def inside_noise(mi):
    case = grid3d.noise_case("inside", "noise")
    return case, grid3d.render_haze(case), grid3d.render_cpp(case)


#: Every kind and both procedural cases, with every perturbation, are
#: :func:`grid3d.run_cases` (about 8 minutes at these settings: beyond the suite's budget
#: for this file, so the study runs them; docs/PHYSICS.md 8.13 has the figures). Here:
#: ``inside`` with the study's patchy haze.
@pytest.mark.slow
def test_noise_agrees_with_the_cpp_grid_medium(inside_noise):
    case, haze, cpp = inside_noise
    res = grid3d.result(case, haze, cpp)
    assert res["verdict"] == agreement.AGREE, res["text"]
    _assert_grid_error_below_resolution(case, res)


@pytest.mark.slow
@pytest.mark.parametrize("perturb", list(grid3d.PERTURBATIONS))
def test_the_agreement_test_fails_when_a_tracker_or_source_is_scaled(inside_noise, perturb):
    """Power: the C++ density (its tracker), the C++ sun or the haze side's albedo (source
    terms) scaled by 0.9, the other side's render reused: the test must fail."""
    case, haze, cpp = inside_noise
    if perturb.startswith("haze"):
        haze = grid3d.render_haze(case, perturb=perturb)
    else:
        cpp = grid3d.render_cpp(case, perturb=perturb)
    res = grid3d.result(case, haze, cpp, perturb)
    assert res["verdict"] == agreement.DISAGREE, res["text"]


# --- Flux conservation -----------------------------------------------------------------
@pytest.mark.slow
def test_flux_balance_closes_and_absorption_breaks_it(mi):
    """haze on hazeslab at low precision (1024 spp x 6 passes a meter): R + T + S = 1
    within 4 standard errors; with albedo 0.9 the absorbed flux is missing."""
    ok = flux3d.check("haze", spp=1024, passes=6)
    assert abs(ok["z"]) < Z_MAX, ok
    lossy = flux3d.check("haze", spp=1024, passes=6, albedo=0.9)
    assert lossy["z"] < -Z_MAX, lossy
