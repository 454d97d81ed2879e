"""The slips' point fits: forms compared at equal freedom, and the 1/lambda weight as a
factor N0 absorbs where N0 lights nothing else in the view."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from analysis import model
from analysis.calibration.datasets import Dataset
from analysis.calibration.fit import map_fit
from analysis.slips import MODEL_WITH_VARIANTS, sign_test
from hazestudy import scenes

pytestmark = pytest.mark.filterwarnings("ignore::analysis.calibration.errors.CalibrationWarning")

TRUTH = model.HazeParams(mfp=[40.0] * 3, delta=0.03, n0=[0.25] * 3, a=0.1)


def _geometry(looking_up: bool) -> model.Geometry:
    """An eye 30 m below the top of a 100 m layer: looking up at bare sky only (nothing lit
    by N0 in view), or down at the ground (Lambertian, lit by N(z))."""
    n = 100
    s = np.linspace(0.05, 0.95, n)[:, None] * (1 if looking_up else -1)
    z_eye = 70.0
    dist = np.full((n, 1), np.inf) if looking_up else z_eye / -s
    return model.Geometry(layer_top=100.0, eye_z=z_eye, sin_phi=s, distance=dist,
                          surface_z=np.full((n, 1), np.nan) if looking_up else np.zeros((n, 1)),
                          albedo=np.zeros((n, 1, 3)) if looking_up else np.full((n, 1, 3), 0.3),
                          sky=np.full((n, 1), looking_up), sky_radiance=np.full(3, 0.05))


def _fit_both(geom):
    ref = model.radiance(geom, TRUTH, "exact")
    params = dict(scenes.resolve("inside_up").params)
    ds = Dataset("synthetic", "inside_up", params, ref, (1e-4 * ref) ** 2, geometry=geom, perceptual=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {form: map_fit([ds], method=form, seed=1, max_pixels=None, model=MODEL_WITH_VARIANTS,
                              starts=[TRUTH.as_dict() | {"n0": (TRUTH.n0 / (TRUTH.mfp if "no 1/" in form else 1)).tolist()}])
                for form in ("exact", "exact, no 1/lambda weight")}


@pytest.mark.parametrize("looking_up", [True, False])
def test_refits_have_equal_freedom(looking_up):
    fits = _fit_both(_geometry(looking_up))
    assert fits["exact"]["free"] == fits["exact, no 1/lambda weight"]["free"]
    assert fits["exact"]["pixels"] == fits["exact, no 1/lambda weight"]["pixels"]


def test_the_1_over_lambda_weight_is_absorbed_by_n0_where_n0_lights_nothing_else():
    fits = _fit_both(_geometry(looking_up=True))
    e, u = fits["exact"], fits["exact, no 1/lambda weight"]
    assert abs(e["log_like"] - u["log_like"]) < 1.0
    lam = np.mean(u["params"]["mfp"])
    assert np.mean(u["params"]["n0"]) * lam == pytest.approx(np.mean(e["params"]["n0"]), rel=1e-3)


def test_the_1_over_lambda_weight_shows_where_n0_also_lights_the_ground():
    fits = _fit_both(_geometry(looking_up=False))
    assert fits["exact, no 1/lambda weight"]["log_like"] < fits["exact"]["log_like"] - 1.0


def test_sign_test_p_values():
    assert sign_test(4, 4)["p_worse"] == pytest.approx(1 / 16)
    assert sign_test(3, 4)["p_worse"] == pytest.approx(5 / 16)
    assert sign_test(0, 4)["p_better"] == pytest.approx(1 / 16)


def test_slip_differences_are_tempered_by_the_scenes_effective_sample_size():
    """A scene's log-likelihood difference counts its pixels by their effective number, as the
    calibration does (section 2c): a difference of -64 at weight 0.01 is indistinguishable."""
    from hazestudy.stages.slips import misfit_weights, slip_verdicts

    rows = [{"scene": "s", "form": form, "variant": form, "refit": {"log_like": ll, "params": {}, "pixels": {"s": 600}},
             "rel_median_haze": 0.1}
            for form, ll in (("paper", 0.0), ("paper, printed sign", -64.0), ("exact", 0.0),
                             ("exact, no 1/lambda weight", 0.0))]
    fits = {"s": {"misfit": {"per_dataset": {"s": {"linear": {"area_px": 1000.0, "n_valid": 6000}}}}}}
    w = misfit_weights(rows, fits)
    assert w["s"] == 1.0 / (1.0 + 0.1 * 999.0)
    assert misfit_weights(rows, {}) == {"s": 1.0}  # no record: independent pixels
    raw = slip_verdicts(rows, {})[0]
    tempered = slip_verdicts(rows, {}, w)[0]
    assert raw["delta_log_like"]["s"] == -64.0 and "worse in 1" in raw["evidence"]
    assert abs(tempered["delta_log_like"]["s"]) < 1.0 and "worse in 0" in tempered["evidence"]
