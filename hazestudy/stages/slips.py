"""The paper's known slips, each measured: the printed form against the corrected one."""

from __future__ import annotations

import numpy as np

from analysis import metrics, model
from analysis.model import HazeParams
from analysis.slips import VARIANTS

from .context import Context

#: Rays within this sine of the horizon (about 3 deg) count as neither looking up nor
#: down when the sign slip is measured [1].
LEVEL_SIN_PHI = 0.05


def slips(ctx: Context) -> None:
    """Evidence on the paper's printed sign and normalisation, and on the profile shape."""
    rows = []
    for job in ctx.study.scene_jobs():
        if job.id not in ctx.geometry:
            continue
        layers, _ = ctx.read(job.id)
        ref = layers[""]
        e = ctx.numbers["evaluation"][job.id]
        p = HazeParams.from_dict(e[e["shown"]])
        geom = ctx.geometry[job.id]
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        if not seg.entered.any():
            continue
        up = seg.entered & (geom.sin_phi > LEVEL_SIN_PHI)
        down = seg.entered & (geom.sin_phi < -LEVEL_SIN_PHI)
        for name, img in (("paper (physical sign)", model.radiance(geom, p, "paper")),
                          ("exact (with 1/lambda)", model.radiance(geom, p, "exact")),
                          *((n, model.method_radiance(v, geom, p)) for n, v in VARIANTS.items())):
            rel = np.nanmean(metrics.relative_error(img, ref), -1)
            rows.append({"scene": job.label, "variant": name,
                         "rel_median_up": metrics.robust_summary(rel, up)["median"],
                         "rel_median_down": metrics.robust_summary(rel, down)["median"],
                         "rel_median_haze": metrics.robust_summary(rel, seg.entered)["median"]})
    ctx.numbers["slips"] = {"variants": rows, "verdicts": slip_verdicts(rows, ctx.numbers.get("light_profile") or {})}


#: The paper's slips: (name, the variant that fixes it, the printed variant).
SLIPS = (("sign of dz along the ray (section 4)", "paper (physical sign)", "paper, printed sign"),
         ("1/lambda weight of (7)", "exact (with 1/lambda)", "exact, no 1/lambda weight"))


def slip_verdicts(rows: list[dict], profiles: dict) -> list[dict]:
    """A verdict per slip from the numbers: the printed form is 'confirmed' a slip where it
    is worse than the corrected form (median |relative error| over the haze pixels) in
    every scene, 'refuted' where better in every scene, else 'mixed'; the profile shape of
    (5)/(6) from the probes' fits (albedo 1 should give a linear profile)."""
    out = []
    for name, fixed, printed in SLIPS:
        pairs = [(r["rel_median_haze"], q["rel_median_haze"]) for r in rows if r["variant"] == fixed
                 for q in rows if q["variant"] == printed and q["scene"] == r["scene"]]
        pairs = [(a, b) for a, b in pairs if np.isfinite(a) and np.isfinite(b)]
        worse = sum(b > a for a, b in pairs)
        verdict = ("no evidence" if not pairs else "confirmed" if worse == len(pairs) else
                   "refuted" if worse == 0 else "mixed")
        out.append({"slip": name, "verdict": verdict,
                    "evidence": f"the printed form is worse in {worse} of {len(pairs)} scenes"})
    for key, f in profiles.items():
        alb = np.atleast_1d(np.asarray(f["albedo"], float))
        if np.all(alb >= 1.0):
            verdict = {"linear": "confirmed", "exponential": "refuted"}.get(f["better"], "undecided")
            out.append({"slip": f"(5) gives a linear, not exponential, profile at albedo 1 ({key})", "verdict": verdict,
                        "evidence": f"{f['better']} ({f['fit_test']})"})
    return out
