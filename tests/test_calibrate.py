"""Calibration (analysis/calibration/) and its perceptual side (analysis/perception.py).

Synthetic problems (analysis/calibration/synthetic.py): the model at known parameters plus
Gaussian noise of known size. Fixed seeds; statistical tolerances from the posterior.
"""

from __future__ import annotations

import json
import warnings

import colour
import numpy as np

from analysis.calibration.settings import CAL_SHIPPED_SET
import pytest
from scipy import optimize, stats

from analysis import calibration as cal
from analysis.calibration import likelihood, summary
from analysis.calibration import settings as S
from analysis import constants as C, model, perception
from analysis.calibration.synthetic import (SYNTH_KINDS, scene_params, synthetic_dataset, synthetic_geometry, synthetic_probe,
                                      true_params)
from analysis.exr import write_exr
from tolerances import ALPHA, DETERMINISTIC

#: Small chains for tests that do not need convergence.
SHORT = dict(burn=30, max_steps=120, check_every=60)


def _warned(records, text):
    return any(text in str(r.message) for r in records)


def _lighting(white) -> dict:
    """Scene parameters whose scene white ``(E_sun sin(elev) + pi L_sky)/pi`` is ``white``:
    an overhead sun of irradiance ``pi * white``, no sky."""
    return {"sun_elevation": 90.0, "sun_irradiance": (np.pi * np.asarray(white, float)).tolist(),
            "sky_radiance": 0.0}


#: Relative noise of the known-answer perceptual dataset (see _known_answer_sets) [1].
PERCEPTUAL_REL_NOISE = 0.02


def _known_answer_sets(seed=1, shape=(12, 12)):
    """A linear and a perceptual dataset of the truth, in a scene lit so that its white W
    equals the true N0 (the model's light at the top is then the scene's light)."""
    rng = np.random.default_rng(seed)
    truth = true_params(a=C.SIMULATOR_A)  # the fit holds a there (a display preference)
    lit = scene_params(truth) | _lighting(truth.n0)
    lin = synthetic_dataset("inside", truth, rng, shape=shape, target="linear", scene=lit)
    # The perceptual term's variance is a stated tolerance (1 CIELAB unit + t), not the
    # reference's noise: with 5 % noise drawn per channel the a*, b* noise of these dark
    # pixels is 1.1-1.2 units while L*'s is 0.5 (measured), which no single t absorbs, and the
    # perceptual posterior came out too narrow (truth at chi^2 p = 0.002 on this problem). At 2 % the noise lies
    # inside the tolerance in every component, as the tolerance assumes.
    perc = synthetic_dataset("inside", truth, rng, shape=shape, target="perceptual", scene=lit,
                             rel_noise=PERCEPTUAL_REL_NOISE)
    return truth, lin, perc


@pytest.fixture(scope="module")
def known_answer():
    truth, lin, perc = _known_answer_sets()
    result = cal.fit([lin, perc], seed=5, max_pixels=None, name="known")
    return truth, result


# ------------------------------------------------------------------ perception


def test_lab_matches_colour_science():
    rng = np.random.default_rng(0)
    rgb = rng.uniform(0.0, 1.5, (50, 3))
    rgb[:5] *= 0.002  # the linear segment of the lightness function
    cs = colour.RGB_COLOURSPACES["sRGB"]
    xyz = colour.RGB_to_XYZ(rgb, cs, apply_cctf_decoding=False)
    # white: rgb = (1, 1, 1) (N0), the matrix's own D65 (its rounded entries move it by 1e-4)
    expected = colour.XYZ_to_Lab(xyz, colour.XYZ_to_xy(perception.WHITE_XYZ))
    np.testing.assert_allclose(perception.lab_from_relative_rgb(rgb), expected, atol=1e-7)


def test_lightness_inverse():
    lstar = np.linspace(0.0, 120.0, 61)
    y = perception.luminance_from_lightness(lstar)
    np.testing.assert_allclose(colour.colorimetry.lightness_CIE1976(100 * y), lstar, atol=1e-9)


@pytest.mark.parametrize("kind", sorted(SYNTH_KINDS))
@pytest.mark.parametrize("method", sorted(model.METHODS))
def test_one_display_model_scores_equal_radiance_zero(kind, method):
    # Old behaviour: the display was decoded as L* = 100 v, the transmitted direct term
    # included, while the reference went through the CIELAB cube root: a clear-sky pixel
    # with relative error 0 scored CIEDE2000 25.6 in the study's `above` scene. Under the one
    # display model a method whose pixels equal the reference's radiance scores 0 (here the
    # reference is the method's own radiance), except where the factor (9) is clamped.
    geo = synthetic_geometry(kind, (12, 12))
    p = true_params(a=C.SIMULATOR_A)
    white = perception.scene_white({})
    ref = model.radiance(geo, p, method)
    shown = model.display(geo, p, method)
    de = perception.delta_e_map(ref, shown, white)
    clamped = np.any(shown != ref, axis=-1) & ~np.isclose(shown, ref, rtol=1e-12, atol=0).all(-1)
    assert np.all(de[~clamped] < 1e-6), float(np.max(de[~clamped]))
    # sky and other pixels outside the haze are shown as their radiance whatever a is
    outside = ~model.ray_segments(geo).entered.reshape(geo.sin_phi.shape)
    np.testing.assert_array_equal(shown[outside], ref[outside])


def test_cielab_log_slope_is_the_cube_roots():
    # the a a log law needs to follow CIE lightness at Y: d(L*/L*(Y)) / d ln Y
    y = np.array([0.2, 0.5, 1.0])
    h = 1e-6
    lstar = lambda v: colour.colorimetry.lightness_CIE1976(100 * v)  # noqa: E731
    numeric = (lstar(y * np.exp(h)) - lstar(y * np.exp(-h))) / (2 * h) / lstar(y)
    np.testing.assert_allclose(perception.cielab_log_slope(y), numeric, rtol=1e-6)
    assert perception.cielab_log_slope(1.0) == pytest.approx(116.0 / 300.0)


def test_reference_white_is_100_and_delta_e():
    white = np.array([0.3, 0.4, 0.5])
    np.testing.assert_allclose(perception.reference_lab(white, white), [100.0, 0.0, 0.0], atol=1e-9)
    lab = perception.reference_lab(np.array([[0.1, 0.2, 0.3], [0.3, 0.4, 0.5]]), white)
    np.testing.assert_allclose(perception.delta_e_2000(lab, lab), 0.0, atol=DETERMINISTIC)
    assert np.all(perception.delta_e_2000(lab, lab + [1.0, 0.0, 0.0]) > 0)
    assert np.isnan(perception.reference_lab(np.array([np.nan, 0.1, 0.1]), white)).any()


def test_scene_white_is_the_white_lambertian_radiance():
    p = {"sun_elevation": 30.0, "sun_irradiance": 2.0, "sky_radiance": 0.1}
    expected = (2.0 * 0.5 + np.pi * 0.1) / np.pi
    np.testing.assert_allclose(perception.scene_white(p), [expected] * 3, rtol=DETERMINISTIC)
    np.testing.assert_allclose(perception.scene_white(p), model.physical_params(p).n0, rtol=DETERMINISTIC)
    np.testing.assert_allclose(perception.scene_white(_lighting([0.3, 0.32, 0.35])), [0.3, 0.32, 0.35], rtol=DETERMINISTIC)


def _theta(space, **values):
    """A parameter vector (sampled coordinates) at the reference, with ``values`` (natural units) set."""
    th = space.reference_theta()
    for name, v in values.items():
        p = space.params[space.index[name]]
        th[space.index[name]] = np.log(v) if p.log else v
    return th


def test_perceptual_frame_does_not_move_with_n0():
    # Old behaviour: the reference's white and the display's decoding were each walker's N0,
    # so raising N0 raised the white with it. Measured on this dataset: the perceptual
    # log-likelihood, maximised over lambda, delta and a, rose from -462 at the true N0 to
    # -450 at 3 N0 and -446 at 28 N0 (a fit can move the white instead of matching the
    # image). With the scene's white W as the one frame it must fall instead.
    truth = true_params(mfp=(10.0, 10.0, 10.0), n0=tuple(perception.scene_white({})))
    perc = synthetic_dataset("inside", truth, np.random.default_rng(1), shape=(12, 12), target="perceptual")
    space = cal.Space([perc], False, {}, {perc.key: perc.key})
    term = likelihood.Term(perc, np.flatnonzero(perc.valid_mask().ravel()), space, "paper", model)
    np.testing.assert_allclose(term.white, perception.scene_white(perc.params), rtol=DETERMINISTIC)
    free = [space.index[n] for n in ("mfp", "delta")]

    def profile(k):
        base = _theta(space, mfp=10.0, delta=truth.delta, a=truth.a, **{f"t[{perc.key}]": 0.5})
        base[space.n0_idx] = np.log(truth.n0 * k)

        def nll(x):
            th = base.copy()
            th[free] = x
            v = term(th[None])[0]
            return -v if np.isfinite(v) else 1e30

        starts = [base[free], base[free] + [0.0, 1.0], base[free] + [0.0, 2.0]]
        return -min(optimize.minimize(nll, x, method="Nelder-Mead",
                                      options={"maxfev": 2000, "xatol": 1e-6, "fatol": 1e-6}).fun for x in starts)

    at_truth = profile(1.0)
    for k in (3.0, 28.0):
        assert profile(k) < at_truth, k


def test_fit_records_the_scene_white(known_answer):
    truth, result = known_answer
    np.testing.assert_allclose(result["white"], truth.n0, rtol=DETERMINISTIC)  # the scene is lit so that W = N0_true
    names = ["n0_r", "n0_g", "n0_b"]
    np.testing.assert_allclose(result["n0_over_white"],
                               [result["params"][n][CAL_SHIPPED_SET] / w for n, w in zip(names, result["white"])],
                               rtol=DETERMINISTIC)
    # the truth N0 / W = 1 inside the posterior's 99.9 % interval (the interval says how
    # well N0 is measured: N0 and delta trade off in this view, |rho| ~ 0.999)
    lo, hi = (np.asarray(result["n0_over_white_interval"][q]) for q in ("p16", "p84"))
    z = (np.asarray(result["n0_over_white"]) - 1.0) / (0.5 * (hi - lo))
    assert np.all(np.abs(z) < stats.norm.isf(ALPHA / 2)), z


# ------------------------------------------------------------------ grey scenes


def _grey_probe(rng, *, n0=0.275, delta=0.04, depths=None, cols=10, rel_noise=0.02, key="grey_probe"):
    """A probe-like grey dataset: eq. (6) at ``depths`` (rows) x ``cols``, one Gaussian draw
    of sd ``rel_noise * N`` per pixel, copied to R, G and B (a grey render's channels)."""
    depths = np.linspace(2.0, 80.0, 60) if depths is None else np.asarray(depths, float)
    clean = n0 * np.exp(-delta * depths)[:, None] * np.ones((1, cols))
    sigma = rel_noise * clean
    mean = clean + sigma * rng.standard_normal(clean.shape)
    params = {"h": 100.0, "mfp": 10.0, "albedo": 0.99, "g": 0.7}
    ds = cal.Dataset(key, "probe", params, np.repeat(mean[..., None], 3, 2), np.repeat(sigma[..., None] ** 2, 3, 2),
                     depths=depths)
    return ds, clean, sigma


def test_grey_posterior_width_matches_the_noise():
    # Old behaviour: the three identical channels counted as three observations, so the
    # posterior was too narrow (measured on this problem: sd / analytic sd 0.68 for ln N0,
    # 0.54 for ln delta; 1/sqrt(3) = 0.58).
    delta = 0.04
    ds, clean, sigma = _grey_probe(np.random.default_rng(21), delta=delta)
    assert ds.is_grey
    with pytest.warns(cal.CalibrationWarning):  # lambda and a fixed: a probe sees neither
        res = cal.fit([ds], seed=3, name="grey", max_pixels=None)
    assert res["convergence"]["converged"], res["convergence"]
    p = res["params"]
    assert "n0" in p and "n0_g" not in p  # one shared N0 for a grey fit
    assert res["map"]["n0"] == [p["n0"]["map"]] * 3  # the file format keeps three numbers
    assert res["likelihood"]["n_values"] == ds.radiance[..., 0].size  # one value per pixel
    # analytic (Fisher) sd in the sampled coordinates (ln N0, ln delta), one channel
    dz = np.repeat(ds.depths, clean.shape[1])
    mu, sd_pix = clean.ravel(), sigma.ravel()
    jac = np.stack([mu, -mu * delta * dz], axis=1)
    sd_analytic = np.sqrt(np.diag(np.linalg.inv(jac.T @ (jac / sd_pix[:, None] ** 2))))
    _, sd = _posterior_stats(res, ["n0", "delta"])
    np.testing.assert_allclose(sd / sd_analytic, 1.0, atol=0.15)


def test_grey_residuals_are_one_standard_normal_per_pixel():
    # many pixels: the fraction of |z| > 3 is 0.27 % +- its binomial error
    truth = true_params(mfp=(10.0, 10.0, 10.0), n0=tuple(perception.scene_white({})))
    geo = synthetic_geometry("inside", (300, 300))
    clean = model.radiance(geo, truth, "paper")
    sigma = 0.05 * clean[..., :1]
    rng = np.random.default_rng(31)
    mean = clean + sigma * rng.standard_normal(sigma.shape)  # the same draw in R, G, B
    ds = cal.Dataset("grey", "inside", {"mfp": 10.0}, mean, np.broadcast_to(sigma**2, clean.shape), geometry=geo)
    assert ds.is_grey and not synthetic_dataset("inside", truth, rng, shape=(4, 4)).is_grey
    flat = np.flatnonzero(ds.valid_mask().ravel())
    space = cal.Space([ds], False, {ds.key: ds.key}, {ds.key: ds.key}, grey=True)
    term = likelihood.Term(ds, flat, space, "paper", model)
    th = _theta(space, mfp=10.0, delta=truth.delta, n0=float(truth.n0[0]), a=truth.a,
                **{f"s[{ds.key}]": 1e-4, f"t[{ds.key}]": 0.01})
    res = term.residuals(th[None])
    lin, var = res["linear"]
    assert lin.shape == (1, flat.size, 1) and res["perceptual"][0].shape == (1, flat.size, 1)  # L* only
    assert term.n_values == 2 * flat.size
    z = (lin / np.sqrt(var)).ravel()
    p3 = 2 * stats.norm.sf(3.0)
    frac = np.mean(np.abs(z) > 3)
    assert abs(frac - p3) < 3 * np.sqrt(p3 * (1 - p3) / z.size), (frac, p3, z.size)
    # a grey reference under a grey white: a* = b* = 0, no information beyond L*
    np.testing.assert_allclose(perception.reference_lab(mean.reshape(-1, 3)[flat], term.white)[:, 1:], 0.0, atol=1e-9)


def test_coloured_dataset_keeps_three_channels():
    _, lin, perc = _known_answer_sets(shape=(6, 6))
    assert not lin.is_grey
    space = cal.Space([lin, perc], True, {lin.key: lin.key}, {perc.key: perc.key})
    assert [n for n in space.names if n.startswith("n0")] == ["n0_r", "n0_g", "n0_b"]
    term = likelihood.Term(perc, np.arange(36), space, "paper", model)
    assert term.residuals(space.reference_theta()[None])["perceptual"][0].shape == (1, 36, 3)


# ------------------------------------------------------------------ batched model


@pytest.mark.parametrize("method", sorted(model.METHODS))
@pytest.mark.parametrize("kind", sorted(SYNTH_KINDS))
def test_batch_model_equals_model(kind, method):
    geo = synthetic_geometry(kind, (8, 8))
    ps = [true_params(), true_params(mfp=(3.0, 4.0, 5.0), delta=0.1, a=0.05)]
    batch = likelihood.Batch(mfp=np.array([p.mfp for p in ps])[:, None], delta=np.array([p.delta for p in ps])[:, None, None],
                       n0=np.array([p.n0 for p in ps])[:, None], a=np.array([p.a for p in ps])[:, None, None])
    lin, disp = cal.BatchModel(geo, method, model).images(batch, True, True)
    for i, p in enumerate(ps):
        np.testing.assert_allclose(lin[i], model.radiance(geo, p, method).reshape(-1, 3), rtol=DETERMINISTIC, atol=1e-15)
        np.testing.assert_allclose(disp[i], model.display(geo, p, method).reshape(-1, 3), rtol=DETERMINISTIC, atol=1e-15)


# ------------------------------------------------------------------ known answer


def _posterior_stats(result, names):
    """Posterior mean/sd per parameter in log space (the sampled coordinates) from the quantiles."""
    med = np.log([result["params"][n]["median"] for n in names])
    sd = 0.5 * (np.log([result["params"][n]["p84"] for n in names]) - np.log([result["params"][n]["p16"] for n in names]))
    return med, sd


def test_known_answer_recovered(known_answer):
    truth, result = known_answer
    assert result["convergence"]["converged"], result["convergence"]
    assert result["fixed"] == ["a"]  # a display preference: never fitted
    assert result["map"]["a"] == C.SIMULATOR_A
    names = ["mfp_r", "mfp_g", "mfp_b", "delta", "n0_r", "n0_g", "n0_b"]
    values = np.concatenate([truth.mfp, [truth.delta], truth.n0])
    med, sd = _posterior_stats(result, names)
    # joint test with the posterior correlation: chi^2 of the truth (log space)
    corr_names = result["correlation"]["names"]
    idx = [corr_names.index(n) for n in names]
    corr = np.asarray(result["correlation"]["matrix"])[np.ix_(idx, idx)]
    z = (np.log(values) - med) / sd
    chi2 = float(z @ np.linalg.solve(corr, z))
    assert stats.chi2.sf(chi2, len(names)) > ALPHA, (chi2, dict(zip(names, z)))
    # every parameter inside its 99.9 % interval on its own, and MAP ~ median
    assert np.all(np.abs(z) < stats.norm.isf(ALPHA / 2)), dict(zip(names, z))
    map_ = np.log([result["params"][n]["map"] for n in names])
    assert np.all(np.abs(map_ - med) < sd), dict(zip(names, (map_ - med) / sd))
    assert result["map"]["mfp"] == pytest.approx([result["params"][n]["map"] for n in names[:3]])


def test_known_answer_output_layout(known_answer):
    _, result = known_answer
    for key in ("kind", "inputs", "params", "map", "correlation", "convergence", "physical",
                "log_prob_evals_per_s", "wall_time_s"):
        assert key in result
    for entry in result["params"].values():
        assert set(cal.QUANTILES) | {"map", "fixed", "note"} <= set(entry)
        assert entry["p2.5"] <= entry["p16"] <= entry["median"] <= entry["p84"] <= entry["p97.5"]
    conv = result["convergence"]
    assert conv["n_steps"] >= S.CAL_N_TAU * max(conv["tau"])
    assert S.CAL_ACCEPTANCE_RANGE[0] <= conv["acceptance"] <= S.CAL_ACCEPTANCE_RANGE[1]
    m = np.asarray(result["correlation"]["matrix"])
    np.testing.assert_allclose(np.diag(m), 1.0, atol=DETERMINISTIC)
    json.dumps({k: v for k, v in result.items() if k != "samples"})  # JSON-ready (samples: plots)


def test_subsampling_keeps_the_result(known_answer):
    _, full = known_answer
    _, lin, perc = _known_answer_sets()
    sub = cal.fit([lin, perc], seed=6, max_pixels=48, name="sub")
    assert sub["pixels"]["inside_linear"]["used"] == 48 < full["pixels"]["inside_linear"]["used"]
    names = ["mfp_g", "delta", "n0_g"]
    med_f, sd_f = _posterior_stats(full, names)
    med_s, sd_s = _posterior_stats(sub, names)
    # the subsample's data are part of the full data: their difference has sd <= sd_sub
    z = (med_s - med_f) / sd_s
    assert np.all(np.abs(z) < stats.norm.isf(ALPHA / 2)), dict(zip(names, z))
    assert np.all(sd_s >= 0.9 * sd_f)  # fewer pixels never sharpen the posterior


# ------------------------------------------------------------------ degeneracies


def test_fixed_parameters_are_not_reported_as_measured():
    # Old behaviour: delta fixed at sigma_tr was reported as "ratio_delta_to_sigma_tr = 1".
    rng = np.random.default_rng(3)
    above = synthetic_dataset("above", true_params(), rng, shape=(8, 8))
    with pytest.warns(cal.CalibrationWarning):
        res = cal.fit([above], seed=2, name="above", **SHORT)
    phys = res["physical"]
    assert res["params"]["delta"]["fixed"] and phys["fixed"]["delta"] and phys["fixed"]["mfp"]
    for key in ("ratio_mfp", "ratio_delta_to_sigma_tr", "ratio_delta_to_inv_mfp", "ratio_delta_to_sigma_t"):
        assert phys[key] is None and "fixed" in phys["not_measured"][key], key
    probe = synthetic_probe(true_params(), np.random.default_rng(8))
    with pytest.warns(cal.CalibrationWarning):
        res = cal.fit([probe], seed=2, name="probe", **SHORT)
    phys = res["physical"]
    assert not phys["fixed"]["delta"] and phys["fixed"]["mfp"]
    assert phys["ratio_delta_to_sigma_tr"] == pytest.approx(res["params"]["delta"][CAL_SHIPPED_SET] / phys["sigma_tr"])
    assert phys["ratio_mfp"] is None and phys["ratio_delta_to_inv_mfp"] is None
    assert "ratio_delta_to_sigma_tr" not in phys["not_measured"]
    # against the physical lambda 1/sigma_t, measured even where the fit fixes its own lambda
    assert phys["ratio_delta_to_sigma_t"] == pytest.approx(res["params"]["delta"][CAL_SHIPPED_SET]
                                                           * np.mean(phys["inv_sigma_t"]))


def test_degenerate_pairs_are_reported():
    # a probe seen only 60-62 m deep: N0 and delta trade off (ln N(61 m) is what is measured)
    ds, _, _ = _grey_probe(np.random.default_rng(5), depths=np.linspace(60.0, 62.0, 20), key="deep")
    with pytest.warns(cal.CalibrationWarning):
        res = cal.fit([ds], seed=2, name="deep", **SHORT)
    pairs = {frozenset(d["params"]): d["rho"] for d in res["degenerate"]}
    assert abs(pairs[frozenset(("n0", "delta"))]) > S.CAL_DEGENERATE_RHO
    assert "delta" in res["params"]["n0"]["degenerate_with"] and "n0" in res["params"]["delta"]["degenerate_with"]
    assert all(abs(r) > S.CAL_DEGENERATE_RHO for r in pairs.values())


def test_discrepancy_scales_at_their_floor_are_flagged():
    # Old behaviour: only physical parameters were checked against their prior bounds.
    _, lin, perc = _known_answer_sets(shape=(6, 6))
    space = cal.Space([lin, perc], True, {lin.key: lin.key}, {perc.key: perc.key})
    post = cal.Posterior([], space, {})
    rng = np.random.default_rng(0)
    chain = space.reference_theta()[None] + 1e-3 * rng.standard_normal((400, len(space.names)))
    t, s_ = space.index[f"t[{perc.key}]"], space.index[f"s[{lin.key}]"]
    chain[:, t] = np.log(0.0101) + 1e-3 * rng.standard_normal(400)  # t on its 0.01 floor
    summ = summary.summaries(space, post, chain, np.median(chain, axis=0), {})
    assert summ[f"t[{perc.key}]"]["at_prior_bound"] and "floor" in summ[f"t[{perc.key}]"]["note"]
    assert "at_prior_bound" not in summ[f"s[{lin.key}]"]  # s at 0.05: well inside
    chain[:, s_] = np.log(1.02e-4)
    summ = summary.summaries(space, post, chain, np.median(chain, axis=0), {})
    assert summ[f"s[{lin.key}]"]["at_prior_bound"]


def test_reference_n0_is_the_scene_white():
    # Old behaviour: the probe's shallowest value or the image's 90th percentile.
    probe = synthetic_probe(true_params(), np.random.default_rng(8))
    _, lin, _ = _known_answer_sets(shape=(6, 6))
    for ds in (probe, lin):
        space = cal.Space([ds], True, {ds.key: ds.key}, {})
        refs = [space.params[i].ref for i in space.n0_idx]
        np.testing.assert_allclose(refs, perception.scene_white(ds.params), rtol=DETERMINISTIC)


def test_a_cancels_where_the_radiances_agree():
    # The finding behind holding a fixed: under the one display model the perceptual
    # likelihood does not move with a while the factor (9) is unclamped (here every pixel:
    # N_stray / N0 >= e^-4 at delta 0.04 and depth <= 100 m; the floor e^(-1/a) lies below
    # for every a < 0.25), and moves once a is large enough for the floor to bite.
    truth, _, perc = _known_answer_sets(shape=(8, 8))
    space = cal.Space([perc], True, {}, {perc.key: perc.key})
    term = likelihood.Term(perc, np.flatnonzero(perc.valid_mask().ravel()), space, "paper", model)
    th = [_theta(space, mfp_r=12.0, mfp_g=10.0, mfp_b=8.0, delta=truth.delta, n0_r=0.3, n0_g=0.32, n0_b=0.35,
                 a=a, **{f"t[{perc.key}]": 0.5}) for a in (0.02, 0.1, 0.2, 0.9)]
    ll = term(np.array(th))
    np.testing.assert_allclose(ll[:3], ll[1], rtol=1e-12)
    assert ll[3] < ll[1] - 1.0


def test_perceptual_alone_fits_delta_and_holds_a():
    # Old behaviour: a and delta entered the decoded display only as a * delta, so
    # perceptual data alone fixed delta and fitted a "conditional on it".
    truth, _, perc = _known_answer_sets(shape=(8, 8))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        res = cal.fit([perc], seed=2, name="perc", **SHORT)
    assert not _warned(rec, "display preference")  # held by design, not for want of data
    assert not res["params"]["delta"]["fixed"]
    a = res["params"]["a"]
    assert a["fixed"] and a["map"] == C.SIMULATOR_A and "display preference" in a["note"]
    assert "a_delta" not in res["params"]


def test_scene_outside_haze_fixes_haze_parameters():
    rng = np.random.default_rng(3)
    ds = synthetic_dataset("above", true_params(), rng, shape=(8, 8))
    assert not ds.enters_haze()
    with pytest.warns(cal.CalibrationWarning) as rec:
        res = cal.fit([ds], seed=2, name="above", **SHORT)
    assert _warned(rec, "no pixel enters the haze")
    for n in ("mfp_r", "mfp_g", "mfp_b", "delta", "a"):
        assert res["params"][n]["fixed"], n
    assert not res["params"]["n0_g"]["fixed"]  # the panels above the layer show N0


def test_fisher_information_flags_what_structure_misses():
    # a probe with every depth at the top says nothing about delta: exp(-delta * 0)
    truth = true_params()
    probe = synthetic_probe(truth, np.random.default_rng(4), depths=[0.0, 0.0, 0.0])
    with pytest.warns(cal.CalibrationWarning):
        res = cal.fit([probe], seed=2, name="flat probe", **SHORT)
    # not fixed at a reference value (a zero-width interval at a value that is not the truth):
    # flagged, sampled over its prior, so its 95 % interval spans most of the prior
    d = res["params"]["delta"]
    assert not d["fixed"] and d["identified"] is False and "delta" in res["not_identified"]
    assert "Fisher" in d["note"] and "not identified" in d["note"]
    span = np.log(d["p97.5"] / d["p2.5"]) / np.log(S.CAL_DELTA_PRIOR_PER_M[1] / S.CAL_DELTA_PRIOR_PER_M[0])
    assert span > 0.8, span
    assert res["params"]["mfp_g"]["fixed"] and "probe" in res["params"]["mfp_g"]["note"]
    assert not res["params"]["n0_g"]["fixed"] and res["params"]["n0_g"]["identified"]
    phys = res["physical"]
    assert phys["ratio_delta_to_sigma_tr"] is None and "not identified" in phys["not_measured"]["ratio_delta_to_sigma_tr"]


def test_probe_recovers_delta():
    truth = true_params()
    probe = synthetic_probe(truth, np.random.default_rng(8))
    with pytest.warns(cal.CalibrationWarning, match="probe"):  # lambda and a fixed
        res = cal.fit([probe], seed=2, name="probe", max_steps=2000)
    d = res["params"]["delta"]
    sd = 0.5 * (d["p84"] - d["p16"])
    assert abs(d["median"] - truth.delta) < stats.norm.isf(ALPHA / 2) * sd


# ------------------------------------------------------------------ convergence and seeds


def test_short_chain_flagged_not_converged():
    _, lin, _ = _known_answer_sets(shape=(8, 8))
    with pytest.warns(cal.CalibrationWarning) as rec:
        res = cal.fit([lin], seed=2, name="short", burn=10, max_steps=40, check_every=40)
    assert _warned(rec, "not converged")
    conv = res["convergence"]
    assert conv["converged"] is False and conv["n_tau"] < S.CAL_N_TAU and conv["n_steps"] == 40


def test_same_seed_same_result():
    _, lin, _ = _known_answer_sets(shape=(6, 6))
    with pytest.warns(cal.CalibrationWarning):
        a = cal.fit([lin], seed=11, name="a", burn=10, max_steps=30, check_every=30)
        b = cal.fit([lin], seed=11, name="b", burn=10, max_steps=30, check_every=30)
        c = cal.fit([lin], seed=12, name="c", burn=10, max_steps=30, check_every=30)
    assert a["params"]["delta"]["median"] == b["params"]["delta"]["median"]
    assert a["convergence"]["emcee_seed"] == b["convergence"]["emcee_seed"] != c["convergence"]["emcee_seed"]


# ------------------------------------------------------------------ calibrate(), files, bad input


def test_calibrate_writes_json_and_corner_plots(tmp_path):
    truth = true_params()
    rng = np.random.default_rng(9)
    lin = synthetic_dataset("inside", truth, rng, shape=(6, 6), key="inside")
    other = synthetic_dataset("inside_up", true_params(mfp=(5.0, 5.0, 5.0)), rng, shape=(6, 6), key="up")
    with pytest.warns(cal.CalibrationWarning):
        res = cal.calibrate([lin, other], seed=3, figures_dir=tmp_path / "calibration", **SHORT)
    assert "mfp" in res["joint"]["skipped"]  # different haze: no joint fit
    assert (tmp_path / "calibration" / "corner_inside.png").is_file()
    path = cal.write_calibration(res, tmp_path / "calibration.json")
    doc = json.loads(path.read_text())
    assert doc["seed"] == 3 and set(doc["scenes"]) == {"inside", "up"}
    assert set(doc["scenes"]["up"]["map"]) == {"mfp", "delta", "n0", "a"}


def test_bad_pixels_and_shapes():
    _, lin, _ = _known_answer_sets(shape=(6, 6))
    bad = lin.radiance.copy()
    bad[2, 3, 1] = np.nan
    with pytest.raises(cal.BadPixelsError) as err:
        cal.Dataset("x", "inside", lin.params, bad, lin.variance, geometry=lin.geometry)
    assert err.value.data["pixels"] == [[2, 3]]
    with pytest.raises(cal.ShapeMismatchError):
        cal.Dataset("x", "inside", lin.params, lin.radiance[:5], lin.variance[:5], geometry=lin.geometry)
    with pytest.raises(cal.BadPixelsError):
        cal.Dataset("x", "inside", lin.params, lin.radiance, -lin.variance, geometry=lin.geometry)
    with pytest.raises(cal.MixedScenesError):
        cal.calibrate([lin, lin], seed=0)


def test_renders_of_different_scenes_under_one_key(tmp_path):
    _, lin, _ = _known_answer_sets(shape=(6, 6))
    layers = {"": lin.radiance, "var": lin.variance}
    meta = {"scene": "inside", "params": lin.params, "spp": 4, "passes": 2}
    a = write_exr(tmp_path / "a.exr", layers, meta)
    b = write_exr(tmp_path / "b.exr", layers, meta | {"scene": "inside_up"})
    c = write_exr(tmp_path / "c.exr", layers, meta | {"params": lin.params | {"h": 50.0}})
    with pytest.raises(cal.MixedScenesError, match="different scenes"):
        cal.load_dataset("k", [a, b], geometry=lin.geometry)
    with pytest.raises(cal.MixedScenesError, match=r"\['h'\]"):
        cal.load_dataset("k", [a, c], geometry=lin.geometry)
    with pytest.raises(cal.MissingRenderError):
        cal.load_dataset("k", [tmp_path / "missing.exr"], geometry=lin.geometry)
    # two renders of the same scene: sample-weighted mean, variance of that mean halves
    ds = cal.load_dataset("k", [a, a], geometry=lin.geometry)
    np.testing.assert_allclose(ds.radiance, lin.radiance, rtol=1e-6)
    np.testing.assert_allclose(ds.variance, lin.variance / 2, rtol=1e-6)


def test_cli_turns_input_errors_into_usage_errors(tmp_path):
    from hazestudy.cli import main

    assert main(["calibrate", "--scenes", f"x={tmp_path / 'none.exr'}", "--out", str(tmp_path)]) == 2
    assert main(["calibrate", "--scenes", "nofile", "--out", str(tmp_path)]) == 2
    assert main(["calibrate", "--out", str(tmp_path)]) == 2  # no renders at all


def test_median_at_a_prior_bound_is_flagged():
    from analysis.calibration.identifiability import at_prior_bound
    from analysis.calibration.parameters import Param

    p = Param("n0_r", True, 1e-6, 1e3, 0.2)
    assert at_prior_bound(p, 999.0)
    assert at_prior_bound(p, 1.1e-6)
    assert not at_prior_bound(p, 0.2)
    lin = Param("a", False, 0.0, 1.0, 0.1)
    assert at_prior_bound(lin, 0.995) and not at_prior_bound(lin, 0.3)
