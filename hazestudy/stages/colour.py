"""Chromatic haze: lambda per channel against one grey lambda, and whether a channel's fitted
lambda follows its own optical thickness.

The states are the non-zero values of the study's ``angstrom`` sweeps (``sweeps:`` entries
whose ``param`` is ``angstrom``; a study without one has no colour states) on
:data:`COLOUR_SCENES`, the views
without target panels, solved by discrete ordinates at the maps' size (noise-free, so each
state's fit is a point fit: :func:`analysis.calibration.fit.map_fit`, the calibration's
likelihood and MAP, no emcee). Per state two fits of the study's calibrated method:

(a) per-channel lambda (``mfp_r, mfp_g, mfp_b``; the calibration's own choice wherever the
    scene's mfp differs per channel), delta and a shared;
(b) one grey lambda for the three channels (``map_fit(grey_mfp=True)``), as a grey shader
    would ship it; N0 stays per channel in both.

Each is scored as the report's display model scores images (:mod:`analysis.perception`):
CIEDE2000 of what the display shows against the reference in the scene white's frame, and
its lightness, chroma and hue terms (:func:`analysis.perception.delta_e_2000_terms`),
median and p90 of their magnitudes over the valid pixels.

The law question: a chromatic state's channel c is, physically, the grey state of mean
free path lambda_c (albedo, g, sun, sky and ground are grey; each channel's transfer is
solved on its own), so if the per-channel fit's ``lambda_fit_c / lambda_c`` equals the
grey state's ``lambda_fit / lambda`` at the same ``tau_c = h / lambda_c``, the channel's
own optical thickness carries the colour and the Angstrom exponent needs no law variable
of its own; what could break it is the fit's shared delta and a. Each channel is fitted
as that grey state (grey data: one lambda) and the two ratios are compared; and the image
made of each channel's own grey-state set (c) (``from_grey_states``: what a law in
``tau_c`` alone would give, channel by channel, with that state's delta) is scored beside
(a) and (b).

The study's agreement cases with a non-zero ``angstrom`` are also compared per channel
(path tracer against its discrete-ordinates twin, z-scores as the agreement stage forms
them for the channel mean).
"""

from __future__ import annotations

import time

import numpy as np

from analysis import model, perception, report as R
from analysis.calibration import settings as CS
from analysis.calibration.datasets import Dataset
from analysis.calibration.fit import map_fit
from analysis.metrics import robust_summary
from analysis.model import HazeParams

from hazestudy.engines import disort as disort_render
from hazestudy.engines.geometry import compute_geometry
from hazestudy.engines.renderfile import load_passes
from hazestudy.infra import paths
from hazestudy.scenes import resolve
from .agreement import pixel_statistics
from .context import Context
from .pixels import exact_pixels, valid_pixels

#: The views fitted: (label, kind, overrides); no target panels, so every pixel is exact
#: for the discrete-ordinates engine and the geometry is the same for every haze.
COLOUR_SCENES = (("inside, no panels", "inside", {"target_rows": 0}),
                 ("above_down, no panels", "above_down", {"target_rows": 0}))
#: Largest image side of a state [px] (the maps' size where smaller).
MAX_SIDE_PX = 48
#: Pixels per fit (at most; the calibration's stratified subsample) [1].
COLOUR_MAX_PIXELS = CS.CAL_MAX_PIXELS
#: The terms of :func:`analysis.perception.delta_e_2000_terms` that are reported.
TERMS = ("total", "lightness", "chroma", "hue")
#: The parameter sets scored per state, as the report names them.
SET_LABELS = {"per_channel": "(a) per channel", "grey": "(b) one grey lambda",
              "from_grey_states": "(c) each channel's grey state"}


def colour(ctx: Context) -> None:
    """Stage: ``numbers["colour"]`` (see the module docstring)."""
    t0 = time.perf_counter()
    study = ctx.study
    angstroms = sweep_angstroms(study)
    side = min(MAX_SIDE_PX, study.map_settings.width, study.map_settings.height)
    method = str(study.calibration.get("method") or "paper")
    max_pixels = min(int(study.calibration.get("max_pixels") or COLOUR_MAX_PIXELS), COLOUR_MAX_PIXELS)
    states = []
    for label, kind, over in COLOUR_SCENES:
        for i, a in enumerate(angstroms):
            ctx.progress.info(f"colour: {label}, angstrom {a:g} ({i + 1}/{len(angstroms)})")
            states.append(colour_state(ctx, label, kind, {**over, "width": side, "height": side, "angstrom": a},
                                       method, study.seed, max_pixels))
    ctx.numbers["colour"] = {
        "states": states, "summary": summarise(states), "agreement": chromatic_agreement(ctx), "method": method,
        "side_px": side,
        "max_pixels": max_pixels, "wall_s": time.perf_counter() - t0,
        "how": ("discrete-ordinates references; per state the MAP of the calibration's likelihood "
                "(no emcee) with lambda per channel and with one grey lambda (N0 per channel, delta and a "
                "shared in both); CIEDE2000 of the display model against the reference in the scene white's "
                "frame, split into its lightness, chroma and hue terms (Sharma et al. 2005), |term| median and "
                "p90 over the valid pixels; each channel also fitted as the grey state of its own mean free "
                "path")}


def summarise(states: list[dict]) -> dict:
    """Per scene: the range over the states of each set's median and p90 |term|, and the
    largest |relative difference| of a channel's chromatic ratio from its grey state's."""
    out = {}
    for scene in dict.fromkeys(s["scene"] for s in states):
        ss = [s for s in states if s["scene"] == scene]
        out[scene] = {
            "angstrom": [s["angstrom"] for s in ss],
            "scores": {k: {t: {q: [min(s["scores"][k][t][q] for s in ss), max(s["scores"][k][t][q] for s in ss)]
                               for q in ("median", "p90")} for t in TERMS} for k in SET_LABELS},
            "max_abs_ratio_difference": max(abs(c["ratio_difference"]) for s in ss for c in s["channels"]),
            "ratio_chromatic": [min(c["ratio_chromatic"] for s in ss for c in s["channels"]),
                                max(c["ratio_chromatic"] for s in ss for c in s["channels"])],
            "tau": [min(c["tau"] for s in ss for c in s["channels"]), max(c["tau"] for s in ss for c in s["channels"])]}
    return out


def sweep_angstroms(study) -> list[float]:
    """The non-zero Angstrom exponents of the study's ``angstrom`` sweeps, sorted (0 is
    grey, where (a) and (b) are one fit)."""
    values = sorted({float(v) for sw in study.sweeps.values() if sw["param"] == "angstrom" for v in sw["values"]})
    return [v for v in values if v != 0.0]


def _dataset(ctx: Context, key: str, kind: str, over: dict):
    """(spec, Dataset) of the discrete-ordinates image of ``kind`` with ``over``."""
    spec = resolve(kind, over)
    geom = compute_geometry(spec, cache_dir=paths.cache_dir(ctx.out))
    ref = disort_render.image(spec)
    return spec, Dataset(key, kind, spec.params, ref, np.zeros_like(ref), geometry=geom)


def shown_image(geom, params: HazeParams, method: str) -> np.ndarray:
    """What the display shows of ``method`` at ``params`` (the report's display model)."""
    return model.radiance(geom, params, method) if method in model.CORRECTED_METHODS else \
        model.display(geom, params, method)


def score(ds: Dataset, shown: np.ndarray) -> dict:
    """CIEDE2000 and its terms (:data:`TERMS`) of the ``shown`` image against ``ds``, as
    the report scores images: median and p90 of |term| over the valid pixels."""
    geom, ref = ds.geometry, ds.radiance
    white = perception.scene_white(ds.params)
    terms = perception.delta_e_2000_terms(perception.shown_lab(shown, white), perception.reference_lab(ref, white))
    mask = valid_pixels(ref, geom)
    return {k: {q: robust_summary(terms[k], mask)[q] for q in ("median", "p90")} for k in TERMS}


def colour_state(ctx: Context, label: str, kind: str, over: dict, method: str, seed: int, max_pixels: int) -> dict:
    """One chromatic state: its per-channel and grey-lambda fits and their colour errors,
    and each channel's fit beside the grey state of its own mean free path."""
    spec, ds = _dataset(ctx, f"{label}, angstrom {over['angstrom']:g}", kind, over)
    mfp = np.asarray(spec.params["mfp"], float)
    h = float(spec.params["h"])
    fits = {"per_channel": map_fit([ds], method=method, seed=seed, max_pixels=max_pixels),
            "grey": map_fit([ds], method=method, seed=seed, max_pixels=max_pixels, grey_mfp=True)}
    scores = {k: score(ds, shown_image(ds.geometry, HazeParams.from_dict(f["params"]), method))
              for k, f in fits.items()}
    lam_c = np.asarray(fits["per_channel"]["params"]["mfp"], float)
    channels, from_grey = [], np.empty_like(ds.radiance)
    for c, name in enumerate("rgb"):
        grey_over = {**{k: v for k, v in over.items() if k != "angstrom"}, "mfp": float(mfp[c])}
        _, gds = _dataset(ctx, f"{label}, grey at lambda_{name}", kind, grey_over)
        gfit = map_fit([gds], method=method, seed=seed, max_pixels=max_pixels)
        # the model's channels are independent: channel c shown with the grey state's own set
        from_grey[..., c] = shown_image(ds.geometry, HazeParams.from_dict(gfit["params"]), method)[..., c]
        channels.append({"channel": name, "mfp_m": float(mfp[c]), "tau": h / float(mfp[c]),
                         "ratio_chromatic": float(lam_c[c] / mfp[c]),
                         "ratio_grey_state": float(np.mean(gfit["params"]["mfp"]) / mfp[c]),
                         "delta_grey_state": float(gfit["params"]["delta"]),
                         "grey_state_params": gfit["params"]})
    scores["from_grey_states"] = score(ds, from_grey)
    for ch in channels:
        ch["ratio_difference"] = ch["ratio_chromatic"] / ch["ratio_grey_state"] - 1.0
    return {"scene": label, "kind": kind, "angstrom": float(over["angstrom"]), "mfp_m": mfp.tolist(),
            "tau": (h / mfp).tolist(), "fits": {k: {"params": f["params"], "log_like": f["log_like"],
                                                      "free": f["free"]} for k, f in fits.items()},
            "scores": scores, "channels": channels}


def chromatic_agreement(ctx: Context) -> list[dict]:
    """Per channel, the path tracer against its discrete-ordinates twin for the study's
    agreement cases with a non-zero ``angstrom``, on the pixels where the twin is exact."""
    rows = []
    for twin in ctx.study.twins():
        src = twin.twin_of
        if not src.startswith("agreement/") or twin.id not in ctx.renders or src not in ctx.renders:
            continue
        layers, meta = ctx.read(src)
        if not float(meta["params"].get("angstrom") or 0.0):
            continue
        det = ctx.read(twin.id)[0][""]
        passes = load_passes(layers)
        K = len(passes) if passes is not None else int(meta.get("passes") or 2)
        geom = ctx.geometry.get(src)
        exact = np.isfinite(layers[""]).all(-1) if geom is None else valid_pixels(layers[""], geom) & exact_pixels(geom)
        for c, name in enumerate("rgb"):
            st = pixel_statistics(layers[""][..., c], det[..., c], layers["var"][..., c], exact, K)
            rows.append({"case": src, "channel": name, "mfp_m": float(meta["params"]["mfp"][c]), **st})
    return rows


# ------------------------------------------------------------------ the report section
#: A scene's fits leave lambda unidentified when their images agree to this fraction of the
#: total CIEDE2000 while their lambdas differ by more than LAMBDA_SPREAD [1].
SAME_IMAGE_FRACTION, LAMBDA_SPREAD = 0.02, 0.2


def _identified_note(scene: str, states: list) -> str:
    """A warning where the scene's images do not pin lambda: the three fits of a state score the
    same (within SAME_IMAGE_FRACTION) while their lambdas spread by more than LAMBDA_SPREAD."""
    spreads = []
    for s in (st for st in states if st["scene"] == scene):
        totals = [s["scores"][k]["total"]["median"] for k in SET_LABELS]
        lams = [float(np.mean(s["fits"][k]["params"]["mfp"])) if k in s["fits"] else
                float(np.mean([np.mean(c["grey_state_params"]["mfp"]) for c in s["channels"]])) for k in SET_LABELS]
        lams += [float(np.mean(c["grey_state_params"]["mfp"])) for c in s["channels"]]
        if max(totals) - min(totals) <= SAME_IMAGE_FRACTION * max(np.mean(totals), 1e-12):
            spreads.append(max(lams) / min(lams) - 1.0)
    if not spreads or max(spreads) <= LAMBDA_SPREAD:
        return ""
    return (f" <b>Here lambda is not identified</b>: at {len(spreads)} state(s) the fits' images score the same "
            f"(within {SAME_IMAGE_FRACTION:.0%}) while their lambdas differ by up to {R.fmt(100 * max(spreads))} %, "
            f"so the ratios of this view in the table below are not measurements (lambda trades off against delta).")


def colour_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """The report's section on chromatic haze, from ``numbers["colour"]`` only."""
    col = n.get("colour") or {}
    if not col.get("states"):
        return ("colour", "8c. Chromatic haze: lambda per channel",
                "<p>Not run in this study (it sweeps no non-zero Angstrom exponent).</p>")
    body = (f"<p>Haze whose extinction follows an Angstrom exponent (mfp per channel at the channels' effective "
            f"wavelengths), discrete-ordinates references at {col['side_px']}² px, the {R.esc(col['method'])} "
            f"method fitted per state: {R.esc(col['how'])}.</p>")
    rows = []
    for s in col["states"]:
        for k in SET_LABELS:
            sc = s["scores"][k]
            lam = (s["fits"][k]["params"]["mfp"] if k in s["fits"]
                   else [np.mean(c["grey_state_params"]["mfp"]) for c in s["channels"]])
            rows.append([s["scene"], s["angstrom"], SET_LABELS[k], ", ".join(R.fmt(v) for v in lam)]
                        + [sc[t][q] for t in TERMS for q in ("median", "p90")])
    body += R.table(["scene", "Angstrom", "lambda", "fitted lambda r, g, b [m]"]
                    + [f"{t} {q}" for t in TERMS for q in ("median", "p90")], rows, left=3)
    body += ("<p class=small>CIEDE2000 (total) and the magnitudes of its lightness dL'/S_L, chroma dC'/S_C and "
             "hue dH'/S_H terms, median and p90 over the pixels, of the display model against the reference. (c): "
             "each channel shown with the set fitted to the grey haze of that channel's own mean free path.</p>")
    items = []
    for scene, sm in (col.get("summary") or {}).items():
        rng = lambda k, t: "–".join(R.fmt(v) for v in sm["scores"][k][t]["median"])  # noqa: E731
        items.append(f"<li><b>{R.esc(scene)}</b> (Angstrom {', '.join(R.fmt(a) for a in sm['angstrom'])}): median "
                     f"chroma term {rng('per_channel', 'chroma')} with lambda per channel, {rng('grey', 'chroma')} "
                     f"with one grey lambda, {rng('from_grey_states', 'chroma')} from the grey states; hue term "
                     f"{rng('per_channel', 'hue')}, {rng('grey', 'hue')}, {rng('from_grey_states', 'hue')}; "
                     f"lightness term {rng('per_channel', 'lightness')}, {rng('grey', 'lightness')}, "
                     f"{rng('from_grey_states', 'lightness')}. A channel's lambda_fit_c/lambda_c "
                     f"({'–'.join(R.fmt(v) for v in sm['ratio_chromatic'])} over tau_c "
                     f"{'–'.join(R.fmt(v) for v in sm['tau'])}) differs from the grey state's at its tau_c by at "
                     f"most {R.fmt(100 * sm['max_abs_ratio_difference'])} %."
                     + _identified_note(scene, col["states"]) + "</li>")
    if items:
        body += "<p>Over the states (ranges of the medians):</p><ul>" + "".join(items) + "</ul>"
    rows = [[s["scene"], s["angstrom"], c["channel"], c["tau"], c["ratio_chromatic"], c["ratio_grey_state"],
             c["ratio_difference"]] for s in col["states"] for c in s["channels"]]
    body += R.table(["scene", "Angstrom", "channel", "tau_c = h/lambda_c", "lambda_fit_c/lambda_c (chromatic fit)",
                     "lambda_fit/lambda (grey state at tau_c)", "relative difference"], rows, left=3)
    agr = col.get("agreement") or []
    if agr:
        body += "<p>Path tracer against discrete ordinates per channel on the chromatic agreement cases:</p>"
        body += R.table(["case", "channel", "mfp [m]", "pixels", "χ²/dof ÷ ν/(ν−2)", "|z| > 3", "mean rel. diff.",
                         "± s.e.", "verdict"],
                        [[r["case"], r["channel"], r["mfp_m"], r.get("pixels"), r.get("chi2_dof"),
                          r.get("frac_z_gt_3"), r.get("mean_rel_diff"), r.get("mean_rel_diff_se"), r.get("verdict")]
                         for r in agr], left=2)
    return ("colour", "8c. Chromatic haze: lambda per channel", body)
