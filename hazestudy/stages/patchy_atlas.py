"""Stage: patchy haze in the failure atlas (issue 21; the preset's ``patchy_atlas`` block,
none: skipped): the sweep computed by :mod:`hazestudy.study.patchy_atlas` (fields,
path-traced references, scores net of the references' noise, render cost), cached as
results/cache/patchy_atlas.json by its settings, the kinds' scenes, the seed and the code,
the realistic field's images beside it (patchy_atlas_strip.npz); its figures (error against
CV per view, the realistic field's strip) drawn from them every run."""

from __future__ import annotations

import numpy as np

from analysis import figures
from analysis import patchy_score as PS
from analysis.jsonio import write_json

from hazestudy.infra import paths
from hazestudy.infra.digests import code_digest_of
from hazestudy.scenes import resolve
from hazestudy.study.patchy_atlas import REALISTIC, run, summary
from .cache import digest, reusable
from .context import Context

__all__ = ["REALISTIC", "patchy_atlas"]

#: The module whose import closure keys the stage's cache (not a :data:`~hazestudy.infra.digests.PRODUCTS`
#: entry: editing that table would re-key every product, the renders included).
CODE = "hazestudy.study.patchy_atlas"


def patchy_atlas(ctx: Context) -> None:
    """Stage: the patchy-haze sweeps (the preset's ``patchy_atlas`` block; none: skipped);
    cached by its settings, the kinds' scenes, the seed and the code; its figures drawn
    from the numbers and the cached strip images every run."""
    settings = ctx.study.patchy_atlas
    if not settings:
        ctx.progress.info("no patchy_atlas block in the preset: skipped")
        return
    key = digest({"settings": settings, "scenes": {k: resolve(k).digest() for k in settings["kinds"]},
                  "seed": ctx.study.seed, "code": code_digest_of(CODE), "laws": digest(ctx.numbers.get("laws") or {})})
    target = paths.cache_dir(ctx.out) / "patchy_atlas.json"
    strip_file = paths.cache_dir(ctx.out) / "patchy_atlas_strip.npz"
    result = reusable(target, "digest", key, ctx.progress, "the patchy-haze atlas")
    if result is None or not strip_file.is_file():
        result, strip = run(settings, ctx.out, ctx.study.seed, ctx.progress, laws=ctx.numbers.get("laws"))
        result["digest"] = key
        np.savez_compressed(strip_file, **{f"{k}|{n}": v for k, imgs in strip.items() for n, v in imgs.items()})
        write_json(target, result)
    result["summary"] = summary(result)
    ctx.numbers["patchy_atlas"] = result
    _figures(ctx, result, strip_file)


def _figures(ctx: Context, n: dict, strip_file) -> None:
    out = paths.report_dir(ctx.out)
    for kind in n["settings"]["kinds"]:
        rows = [r for r in n["rows"] if r["view"] == kind]
        path = figures.patchy_error_vs_cv(out / f"patchy_{kind}.png", f"Patchy haze, {kind}: error against CV",
                                          rows, list(PS.SCORED), n["tolerance"])
        ctx.figures[f"patchy_{kind}"] = (
            path, f"{kind}: rms error per pixel against the realisation rendered (its reference: "
                  + (f"the perturbation estimator's up to CV {n['settings']['perturbation'].get('max_cv', 'any')}, the path "
                     "tracer's above, so the grey noise band drops toward that CV" if n.get("check") else
                     "the path tracer's") + "), net of the reference's noise "
                  "(sqrt of the squared excess, analysis.patchy_score.noise_net), against the field's measured CV, "
                  "one panel per correlation-length class (CV 0 in each); grey band: the reference's median "
                  "per-pixel relative noise; dotted: the tolerance; open markers: undecided (the error within two "
                  "standard errors of the tolerance), filled: holds or breaks.", "analysis.figures.patchy_error_vs_cv")
    with np.load(strip_file) as z:
        for kind in n["settings"]["kinds"]:
            img = {k.split("|", 1)[1]: z[k] for k in z.files if k.startswith(f"{kind}|")}
            if not img:
                continue
            path = figures.side_by_side(out / f"patchy_strip_{kind}.png", f"Realistic field, {kind}: reference and "
                                        "methods", img["reference"], {m: img[m] for m in PS.SCORED},
                                        {m: img[f"rel_{m}"] for m in PS.SCORED},
                                        {m: img[f"de_{m}"] for m in PS.SCORED}, excluded=~img["mask"])
            ctx.figures[f"patchy_strip_{kind}"] = (
                path, f"The realistic field (Kolmogorov lognormal, CV {_realistic_cv(n, kind)}), {kind}: the path-traced "
                      "reference beside every method (mean-fed paper, table, twostream; effective; column), their "
                      "signed relative error and CIEDE2000; crossed: pixels not scored.", "analysis.figures.side_by_side")


def _realistic_cv(n: dict, kind: str) -> str:
    r = next((r for r in n["rows"] if r["view"] == kind and r["kind"] == REALISTIC), None)
    return f"{r['cv']:.2f}" if r else "?"
