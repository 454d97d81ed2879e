"""The parameter set the study recommends to a shader, with its validity per case."""

from __future__ import annotations

import math

import numpy as np

from analysis import metrics
from analysis.jsonio import write_json

from analysis.calibration.settings import CAL_SHIPPED_SET

from hazestudy.infra import paths
from .atlas import ATLAS_AXES, HOLDS_DE00
from .context import Context
from .parameters import SET_RULES, SHIPPED_SET_NAME


def recommended(ctx: Context) -> None:
    """Stage: :func:`recommended_set` into the run's numbers."""
    ctx.numbers["recommended"] = recommended_set(ctx)


#: The posterior quantiles of a nominal level, where a fit carries no recalibrated interval.
POSTERIOR_INTERVAL = {"68": ("p16", "p84"), "95": ("p2.5", "p97.5")}


def shipped(entry: dict, level: str) -> tuple[float, float]:
    """The interval a fit ships for one parameter (or ridge light) entry at ``level`` ("68",
    "95"): the posterior's at the level recalibrated on the coverage check
    (:mod:`analysis.calibration.recalibration`, ``calibrated``) where the calibration made one,
    else the posterior's own quantiles."""
    if entry.get("calibrated") and level in entry["calibrated"]:
        lo, hi = entry["calibrated"][level]
    else:
        lo, hi = (entry[q] for q in POSTERIOR_INTERVAL[level])
    return float(lo), float(hi)


def interval_basis(entries: dict) -> str:
    """What :func:`shipped` gives for the entries ``{label: entry}``, in words."""
    levels = {k: e["calibrated_level"] for k, e in entries.items() if e.get("calibrated_level")}
    if levels:
        return ("recalibrated on the coverage check: the posterior's interval about the MAP of probability "
                + "; ".join(f"{k} {float(lv['68']):.3g} (shipped as 68 %) and {float(lv['95']):.3g} (as 95 %)"
                            for k, lv in levels.items()))
    return "the posterior's own 16-84 % and 2.5-97.5 % quantiles (no recalibration in this study)"


def _ridge_light(ridge: dict, white: np.ndarray, n0_params: dict) -> dict | None:
    """The joint fit's light at its ridge's depth as a ratio to the white, per channel (the
    combination of N0 and delta the pixels fix best: ``analysis.calibration.summary.ridge_light``),
    with the relative half-width of its posterior's 16-84 % interval beside N0's (both at one
    probability; the shipped intervals' levels differ)
    (``n0_params``: the fit's N0 parameters by name); None where the fit had no ridge."""
    keys = [k for k in ("n0", "n0_r", "n0_g", "n0_b") if k in ridge]
    if not keys:
        return None

    def per_channel(values):
        v = [float(x) for x in values]
        return (np.asarray(v * 3 if len(v) == 1 else v, float) / white).tolist()

    depth = [float(ridge[k]["depth_m"]) for k in keys]

    def half(entry):  # half the posterior's 16-84 % interval relative to the median, channel mean
        return float(np.mean([0.5 * (entry[k]["p84"] - entry[k]["p16"]) / entry[k]["median"] for k in keys]))

    return {"depth_m": depth * 3 if len(depth) == 1 else depth,
            "half_width": half(ridge), "n0_half_width": half(n0_params),
            "over_white": {CAL_SHIPPED_SET: per_channel(ridge[k][CAL_SHIPPED_SET] for k in keys)}
                          | {f"{lv}_{end}": per_channel(shipped(ridge[k], lv)[i] for k in keys)
                             for lv in ("68", "95") for i, end in enumerate(("lo", "hi"))},
            "interval_basis": interval_basis({"ridge light": ridge[keys[0]]}),
            "definition": "N0 exp(-delta D) / W: the light at the depth D below the layer top where the pixels "
                          "fix the product of eq. (6) (N0 and delta trade along this ridge, so their own "
                          "intervals are wider than this one's)"}


def recommended_set(ctx: Context) -> dict:
    """The parameter set to ship (the joint fit on the converged references) with N0 as a
    ratio to the scene white (so it transfers to other lighting), its validity range per
    atlas axis and case (bins where the paper's method holds), and the laws that
    set it for another haze. Written to ``results/recommended.json``. The validity ranges
    are built from decided bins only (:func:`analysis.metrics.decided_ranges`); undecided
    bins are listed apart."""
    joint = (ctx.numbers.get("calibration") or {}).get("joint") or {}
    if not joint.get("map"):
        return {}
    white = np.asarray(joint["white"], float)  # the white the joint fit's scenes share
    # the shipped set (CAL_SHIPPED_SET) with its shipped 68 % and 95 % intervals (:func:`shipped`)
    jp = joint.get("params") or {}

    def channels(name, q):
        keys = [k for k in (name, f"{name}_r", f"{name}_g", f"{name}_b") if k in jp]
        v = [float(jp[k][q]) for k in keys]
        return v * 3 if len(v) == 1 else v

    m = {"mfp": channels("mfp", CAL_SHIPPED_SET), "delta": float(jp["delta"][CAL_SHIPPED_SET]),
         "a": float(jp["a"][CAL_SHIPPED_SET]), "n0": channels("n0", CAL_SHIPPED_SET)}
    def bounds(name, level, end):
        keys = [k for k in (name, f"{name}_r", f"{name}_g", f"{name}_b") if k in jp]
        v = [shipped(jp[k], level)[end] for k in keys]
        return v * 3 if len(v) == 1 else v

    interval = {f"{lv}_{tag}": {"mfp_m": bounds("mfp", lv, end), "delta_per_m": bounds("delta", lv, end)[0],
                                "a": bounds("a", lv, end)[0],
                                "n0_over_white": (np.asarray(bounds("n0", lv, end), float) / white).tolist()}
                for lv in ("68", "95") for end, tag in enumerate(("lo", "hi"))}
    first = lambda name: next((jp[k] for k in (name, f"{name}_g") if k in jp), {})  # noqa: E731
    interval["basis"] = interval_basis({"lambda": first("mfp"), "delta": first("delta"), "N0": first("n0")})
    # where the joint fit differs from the check the levels were set on: applied there untested
    interval["outside_check"] = ((ctx.numbers.get("recalibration_scope") or {}).get("outside_check") or {}).get("joint", [])
    validity = {}
    for quantity, label, bins, _ in ATLAS_AXES:
        by_case = {}
        for key, b in ctx.numbers["atlas"]["pixels"].get(f"atlas_de00_vs_{quantity}", {}).items():
            case, method = key.split(" | ")
            if method != "paper":
                continue
            verdicts = [v["verdict"] for v in b.get("verdict", [])]
            edges = b.get("edges") or [[x, x] for x in b["x"]]
            by_case[case] = {
                # ranges from decided bins only: an undecided bin ends a range, never joins one
                "holds_ranges": metrics.decided_ranges(edges, verdicts),
                "holds_bins": [e for e, v in zip(edges, verdicts) if v == metrics.HOLDS],
                "fails_bins": [e for e, v in zip(edges, verdicts) if v == metrics.FAILS],
                "undecided_bins": [e for e, v in zip(edges, verdicts) if v == metrics.BIN_UNDECIDED],
            }
        validity[quantity] = {"axis": label, "by_case": by_case}
    rule = ((ctx.numbers["atlas"]["pixels"].get("images") or {}).get("rule") or {}).get("text", "")
    prof = ctx.numbers.get("light_profile") or {}
    # delta of the diffuse field in the asymptotic regime (the light-profile stage's fit (iii))
    law = [{"probe": k, "albedo": f["albedo"], "g": f["g"], "delta": (f.get("asymptotic") or {}).get("delta"),
            "delta_over_sigma_tr": (f.get("asymptotic") or {}).get("delta_over_sigma_tr"),
            "delta_definition": (f.get("asymptotic") or {}).get("definition")} for k, f in prof.items()]
    phys = joint.get("physical") or {}
    out = {"method": ctx.study.calibration.get("method", "paper"),
           "params": {"mfp_m": m["mfp"], "delta_per_m": m["delta"], "a": m["a"],
                      "n0_over_white": (np.asarray(m["n0"], float) / white).tolist()},
           "params_statistic": f"{SHIPPED_SET_NAME} of the joint calibration",
           "params_interval": interval,
           # the parameters whose 95 % interval reaches a prior bound (its end is the prior's)
           "interval_at_prior_bound": sorted(k for k, v in jp.items() if v.get("interval_at_prior_bound")),
           "white": white.tolist(),
           "ridge_light": _ridge_light(joint.get("ridge_light") or {}, white, jp),
           "apply": {"scales_with_light": {"n0": "N0 = n0_over_white x W of the scene it is used in, per channel"},
                     "as_given": ["mfp_m", "delta_per_m", "a"], "rule": SET_RULES["joint"]},
           "a_note": ((joint.get("params") or {}).get("a") or {}).get("note", ""),
           "white_definition": "radiance of a white Lambertian surface under the scene's sun and sky above the "
                               "layer, (E_sun sin(elevation) + pi L_sky) / pi",
           "threshold_de00": HOLDS_DE00, "validity": validity,
           "validity_rule": f"{rule}; a range joins adjacent bins that hold (edges of the bins), an undecided or "
                            f"failing bin ends it",
           "laws": {"lambda_over_inv_sigma_t": float(np.mean(m["mfp"])) / float(np.mean(phys.get("inv_sigma_t", [np.nan]))),
                    "delta_over_sigma_tr_by_probe": law},
           "source": "the joint calibration on the converged references (results/calibration.json)"}
    # a shader author's file is strict JSON: an undefined ratio (delta / sigma_tr where sigma_tr
    # is 0 at albedo 1) is null, not NaN
    write_json(paths.results_dir(ctx.out) / "recommended.json", _strict(out))
    return out


def _strict(x):
    """``x`` with every non-finite float replaced by None (strict JSON)."""
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_strict(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
