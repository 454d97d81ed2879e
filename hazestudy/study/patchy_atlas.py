"""The computation of the patchy-haze atlas (issue 21; the stage is
:mod:`hazestudy.stages.patchy_atlas`): where ``paper``, ``table`` and ``twostream``
fed the mean extinction break as the haze becomes patchy, and whether ``effective`` and
``column`` (:mod:`analysis.corrected.patchy`) recover it, on path-traced references of
density fields specified by what they measurably are: coefficient of variation and
correlation length (the preset's ``patchy_atlas`` block; none: skipped).

The sweep: a uniform field (CV 0) once, then lognormal fields (:func:`analysis.fields.lognormal`)
at every CV of ``cvs`` x every correlation length of ``lengths`` (each a factor times one of
the scene's scales, :data:`SCALES`: the mean free path, the transport mean free path, the
diffusion length ``1/sigma_tr``, the layer height), and the realistic field
(:func:`analysis.power_law_field.power_law_lognormal`, Kolmogorov's law between an outer scale and
the grid). Each field tiles the medium box horizontally with period
:data:`PERIOD_LENGTHS` correlation lengths on :data:`HORIZONTAL_CELLS` cells a side and spans
its height on cells no taller than the horizontal ones (at least :data:`MIN_VERTICAL_CELLS`,
at most :data:`MAX_VERTICAL_CELLS`); field ``i``'s seed is the study's seed +
:data:`FIELD_SEED_OFFSET` + ``i``, its ``.npy`` kept in the results cache. Every field is
rendered on each of ``kinds`` (the kind's default scene: its mfp, albedo, g, h) by the
study's path tracer (:func:`hazestudy.engines.pathtracer.render`, the ``haze`` integrator
tracking the field) at ``film`` px, ``spp`` x ``passes``, seeds from the study's seed +
:data:`RENDER_SEED_OFFSET`; with a ``perturbation`` entry, also by the perturbation estimator
(:func:`hazestudy.engines.perturbation.render`: the field's mean slab plus a walk in the
field, seeds from :data:`PERTURBATION_SEED_OFFSET`), whose render is then the reference and
the path tracer's its per-pixel check (:func:`_check`); CV and correlation length are measured on the field as placed
(:func:`hazestudy.scenes.patchy.patchy_physics`; the correlation length horizontally,
:func:`field_statistics`).

The paper's parameters are those its users ship, from the study's laws at the mean state
(:func:`paper_params`; its physical set where there are no laws), ``table`` and ``twostream``
take the mean slab's physics.

Scores (:mod:`analysis.patchy_score`): per pixel and on means over ``block_px`` blocks,
median and p90 |rel| and CIEDE2000, and, net of the reference's noise, the rms excess, the
mean bias and a verdict within ``tolerance`` that only the reference can decide
(:func:`analysis.patchy_score.noise_net`). Each block's width is given in correlation lengths
at the scored pixels' median distance, so a reader sees where area means are not many
correlation lengths wide. Cost: process CPU seconds per reference (:func:`render_cost`), and the CPU seconds a
reference would need for :data:`CONVERGED_NOISE` median per-pixel noise at
:data:`CONVERGED_SIDE` px (noise ~ 1/sqrt(spp), cost ~ pixels x spp). :func:`run` returns the numbers and the
realistic field's images for the report's strip; the stage caches them.
"""

from __future__ import annotations

import math
import time

import numpy as np

from analysis import fields, metrics, perception, power_law_field
from analysis import patchy_score as PS
from analysis.agreement import compare
from analysis.calibration.parameters import sigma_tr
from analysis.corrected.physics import ScenePhysics
from analysis.exr import read_exr
from analysis.jsonio import read_json, write_json
from analysis.laws.evaluate import LawsError, evaluate as evaluate_laws
from analysis.model import HazeParams

from hazestudy.engines.geometry import compute_geometry, with_box_cut
from hazestudy.engines.pathtracer import render
from hazestudy.engines.perturbation import render as perturbation_render
from hazestudy.engines.renderfile import load_passes
from hazestudy.infra import paths
from hazestudy.scenes import resolve
from hazestudy.scenes.patchy import patchy_physics
from hazestudy.infra.digests import digest

#: The scales a correlation length is given in (``lengths: {name: {scale, factor}}``).
SCALES = ("mfp", "transport_mfp", "diffusion_length", "h")
#: Field seeds and render seeds start this far above the study's seed, clear of the
#: validation's (1000) and the 3-D check's (5000 and up) [1].
FIELD_SEED_OFFSET, RENDER_SEED_OFFSET = 9000, 9500
#: The perturbation estimator's render seeds (its passes' seeds independent of the path
#: tracer's, whose render checks it; clear of the panel references' 9800 and up) [1].
PERTURBATION_SEED_OFFSET = 9700
#: A swept field's horizontal period, in correlation lengths, and its cells a side [1].
PERIOD_LENGTHS, HORIZONTAL_CELLS = 12, 24
#: A field's vertical cells: no taller than its horizontal ones, within these bounds (the
#: upper one keeps the tracking affordable: a finer field costs its renders ~3 x at ell 0.3 mfp) [1].
MIN_VERTICAL_CELLS, MAX_VERTICAL_CELLS = 8, 32
#: The converged reference the cost is extrapolated to: median per-pixel relative
#: standard error, image side [px].
CONVERGED_NOISE, CONVERGED_SIDE = 0.01, 128
#: The name of the realistic field in the rows.
REALISTIC = "realistic"


def scales(p: dict) -> dict:
    """The scene's length scales [m] (channel means): mean free path, transport mean free path
    ``mfp / (1 - albedo g)``, diffusion length ``1 / sigma_tr``, layer height."""
    mfp, albedo = float(np.mean(p["mfp"])), float(np.mean(p["albedo"]))
    str_ = float(np.mean(sigma_tr(p["mfp"], p["albedo"], p["g"])))
    return {"mfp": mfp, "transport_mfp": mfp / (1.0 - albedo * float(p["g"])),
            "diffusion_length": 1.0 / str_ if str_ > 0 else math.inf, "h": float(p["h"])}


def field_plan(settings: dict, sc: dict) -> list[dict]:
    """The fields of the sweep, in order: ``name``, ``kind`` (``uniform``, ``lognormal``,
    ``realistic``), target ``cv`` and ``length_m`` (None for the realistic field), the
    length's class, the array's ``shape`` (nz, ny, nx) and ``period_m``."""
    out = [{"name": "cv 0", "kind": "uniform", "cv": 0.0, "length_m": None, "length_class": None}]
    for cls, spec in settings["lengths"].items():
        ell = float(spec["factor"]) * sc[spec["scale"]]
        out += [{"name": f"cv {cv:g}, {cls}", "kind": "lognormal", "cv": float(cv), "length_m": ell,
                 "length_class": cls} for cv in settings["cvs"]]
    re = settings["realistic"]
    out.append({"name": REALISTIC, "kind": REALISTIC, "cv": float(re["cv"]), "length_m": None, "length_class": None,
                "outer_scale_m": float(re["outer_scale_m"]), "slope": float(re.get("slope", power_law_field.KOLMOGOROV_SLOPE))})
    return out


def _grid(period: float, cells: int, height: float) -> tuple:
    dx = period / cells
    nz = int(np.clip(math.ceil(height / dx), MIN_VERTICAL_CELLS, MAX_VERTICAL_CELLS))
    return (nz, cells, cells), (height / nz, dx, dx)


def make_field(f: dict, settings: dict, height: float, seed: int) -> tuple[np.ndarray, float]:
    """``(array, period [m])`` of the planned field ``f`` over a medium ``height`` [m] high."""
    if f["kind"] == REALISTIC:
        re = settings["realistic"]
        shape, spacing = _grid(float(re["period_m"]), int(re["cells"]), height)
        return power_law_field.power_law_lognormal(shape, spacing, f["cv"], f["outer_scale_m"], seed, f["slope"]), \
            float(re["period_m"])
    ell = f["length_m"] or PERIOD_LENGTHS  # the uniform field: any grid
    period = PERIOD_LENGTHS * ell
    shape, spacing = _grid(period, HORIZONTAL_CELLS, height)
    if f["kind"] == "uniform":
        return np.ones((MIN_VERTICAL_CELLS, 4, 4), np.float32), period
    return fields.lognormal(shape, spacing, f["cv"], ell, seed), period


def field_statistics(p: dict) -> tuple[float, float]:
    """``(CV, correlation length [m])`` of the scene's field, the length measured along the
    horizontal axes (:func:`analysis.fields.correlation_length`; 0 for a uniform field): the
    lateral scale is the one the methods' assumptions are about, and the vertical axis spans
    only the layer."""
    data = np.load(p["density_file"])
    cv = fields.measured_cv(data)
    if cv < 1e-6:
        return 0.0, 0.0
    nz, ny, nx = data.shape
    px, py = p["density_period"]
    return cv, fields.correlation_length(data, (1.0, py / ny, px / nx), axes=(1, 2))


def _pixel_angle(geom) -> float:
    """Mean angle [rad] between horizontally adjacent pixels' view directions."""
    v = np.asarray(geom.view_dir, np.float64)
    return float(np.mean(np.arccos(np.clip(np.sum(v[:, 1:] * v[:, :-1], -1), -1.0, 1.0))))


def paper_params(laws: dict | None, p: dict) -> tuple:
    """``(params, record)``: the paper's parameters for the mean slab of scene parameters ``p``
    from the study's laws (:func:`analysis.laws.evaluate.evaluate`: the rule a shader author
    ships, "paper with the laws"), or, without laws or where they do not cover the state's
    regime, its physical set (:func:`analysis.patchy_score.mean_fed_params`: ``lambda`` the
    mean free path, ``delta = 1/lambda``); ``record`` says which, with the values and the
    variables outside the laws' domain."""
    if laws:
        try:
            lp = evaluate_laws(laws, p)
        except LawsError as exc:
            why = str(exc)
        else:
            hp = HazeParams.from_dict(lp.haze_params())
            return hp, {"source": "laws", "regime": lp.regime, **hp.as_dict(), "outside": lp.outside}
    else:
        why = "the study has no laws"
    return None, {"source": "physical", "why": why}


def _score_one(spec, path, settings: dict, with_images: bool, paper=None) -> dict:
    layers, meta = read_exr(path)
    ref, var = layers[""], layers["var"]
    geom, _ = with_box_cut(spec, compute_geometry(spec), path_traced=True)
    pp = patchy_physics(spec.params, *field_statistics(spec.params))
    white = perception.scene_white(spec.params)
    images = PS.method_images(geom, pp, paper_params=paper)
    block = int(settings["block_px"])
    s = PS.score(ref, geom, pp, white, block, images=images)
    mask = PS.scored_mask(ref, geom)
    net = PS.noise_net(images, ref, var, mask, block, float(settings["tolerance"]))
    dist = np.asarray(geom.distance, np.float64)[mask]
    dist = dist[np.isfinite(dist)]
    median_distance = float(np.median(dist)) if dist.size else float(geom.layer_top)  # sky pixels: the layer
    out = {"score": s, "net": net, "cv": float(pp.cv), "length_m": float(pp.correlation_length),
           "mean_density": float(pp.mean_density), "median_distance_m": median_distance,
           "block_width_m": block * _pixel_angle(geom) * median_distance,
           "noise_median": float(np.nanmedian((np.sqrt(PS.channel_mean_variance(var)) / np.mean(ref, -1))[mask])),
           "spp": meta.get("spp"), "passes": meta.get("passes"), "wall_time_s": meta.get("wall_time_s")}
    if with_images:
        out["_images"] = {"reference": ref, "mask": mask, **images,
                          **{f"rel_{m}": metrics.relative_error(img, ref) for m, img in images.items()},
                          **{f"de_{m}": perception.delta_e_2000(perception.reference_lab(img, white),
                                                                  perception.reference_lab(ref, white))
                             for m, img in images.items()}}
    return out


def uses_perturbation(settings: dict, f: dict) -> bool:
    """Whether field ``f``'s reference is the perturbation estimator's: the block has a
    ``perturbation`` entry and the field's target CV is at most its ``max_cv`` (absent: every
    field). Its walk's majorant is the field's maximum, so its cost grows with the field's
    peaks (``hazestudy bench perturbation`` measures it on files of CV 0.3 and 1)."""
    ps = settings.get("perturbation")
    return bool(ps) and float(f["cv"]) <= float(ps.get("max_cv", math.inf))


def _rel(path, out) -> str:
    return str(path.relative_to(out)) if path.is_relative_to(out) else str(path)


def _check(spec, pt_path, ref_path) -> dict:
    """The perturbation estimator's render against the path tracer's of the same field, per
    pixel on the scored pixels (:func:`analysis.agreement.compare`, both images' variances),
    with the path tracer's median per-pixel noise there."""
    (pt, _), (ref, _) = read_exr(pt_path), read_exr(ref_path)
    geom, _ = with_box_cut(spec, compute_geometry(spec), path_traced=True)
    mask = PS.scored_mask(ref[""], geom)
    m_t, v_t = np.mean(pt[""], -1), PS.channel_mean_variance(pt["var"])
    m_p, v_p = np.mean(ref[""], -1), PS.channel_mean_variance(ref["var"])
    res = compare(m_t, v_t, len(load_passes(pt)), m_p, v_p, len(load_passes(ref)), mask).as_dict()
    with np.errstate(divide="ignore", invalid="ignore"):
        noise = float(np.nanmedian((np.sqrt(v_t) / m_t)[mask]))
    return {"agreement": res, "noise_median": noise}


def render_cost(cache, path, cpu: float, wall: float, started: float) -> tuple[float, float, str]:
    """``(CPU seconds, wall seconds, source)`` of the render at ``path``: measured now
    (``process``, kept beside the field as ``cost-<render>.json``) if the file was written
    since ``started`` [epoch s]; else the kept measurement; else (a render reused from an
    older run) its header's wall seconds x threads (``header``; more than the CPU seconds on
    a loaded machine)."""
    side = cache / f"cost-{path.stem}.json"
    if path.stat().st_mtime >= started:
        write_json(side, {"cpu_s": cpu, "wall_s": wall})
        return cpu, wall, "process"
    if side.is_file():
        kept = read_json(side, "a render's cost")
        return float(kept["cpu_s"]), float(kept["wall_s"]), "process"
    _, meta = read_exr(path)
    return float(meta["wall_time_s"]) * int(meta["threads"]), float(meta["wall_time_s"]), "header"


def converged_cost(cpu_s: float, noise: float, pixels: int) -> float:
    """CPU seconds for :data:`CONVERGED_NOISE` median noise at :data:`CONVERGED_SIDE`^2 px from a
    render of ``pixels`` px at median noise ``noise`` that took ``cpu_s`` (noise ~ 1/sqrt(spp))."""
    return cpu_s * (noise / CONVERGED_NOISE) ** 2 * CONVERGED_SIDE**2 / pixels


def run(settings: dict, out, seed: int, progress=None, laws: dict | None = None) -> tuple[dict, dict]:
    """Every field x kind of ``settings``: ``(numbers, strip images)``; the paper's parameters
    from ``laws`` (the study's laws document) where they cover the view (:func:`paper_params`)."""
    cache = paths.cache_dir(out) / "patchy_atlas"
    cache.mkdir(parents=True, exist_ok=True)
    film = int(settings["film"])
    rows, strip = [], {}
    sets = dict(settings.get("set", {}))
    base = {k: resolve(k, sets).params for k in settings["kinds"]}
    papers = {k: paper_params(laws, base[k]) for k in base}
    for kind in settings["kinds"]:
        p = base[kind]
        sc = scales(p)
        height = ScenePhysics.from_scene_params(p).box_top
        for i, f in enumerate(field_plan(settings, sc)):
            data, period = make_field(f, settings, height, seed + FIELD_SEED_OFFSET + i)
            npy = cache / f"field-{kind}-{i}-{digest({'f': f, 'seed': seed, 'h': height})[:12]}.npy"
            np.save(npy, data)
            spec = resolve(kind, {**sets, "width": film, "height": film, "density_file": str(npy),
                                  "density_period": f"{period:g},{period:g}"})
            estimator = uses_perturbation(settings, f)
            # the path tracer's render: the reference, or the estimator's check at the check's samples
            pt_set = settings["perturbation"].get("check", settings) if estimator else settings
            t0, w0, started = time.process_time(), time.perf_counter(), time.time()
            path = render(spec, spp=int(pt_set["spp"]), passes=int(pt_set["passes"]),
                          seed=seed + RENDER_SEED_OFFSET, out=paths.renders_dir(out) / "patchy_atlas",
                          partial_dir=paths.cache_dir(out) / "partial", stream=progress and progress.stream)
            cpu, wall, cost_source = render_cost(cache, path, time.process_time() - t0, time.perf_counter() - w0,
                                                 started)
            check = None
            if estimator:  # the estimator's render is the reference, the path tracer's its check
                pt = {"file": _rel(path, out), "cpu_s": cpu, "render_wall_s": wall, "cost_source": cost_source,
                      "spp": int(pt_set["spp"]), "passes": int(pt_set["passes"])}
                t0, w0, started = time.process_time(), time.perf_counter(), time.time()
                ps = settings["perturbation"]
                pt_path, path = path, perturbation_render(
                    spec, spp=int(ps["spp"]), passes=int(ps["passes"]), seed=seed + PERTURBATION_SEED_OFFSET,
                    out=paths.renders_dir(out) / "patchy_atlas", partial_dir=paths.cache_dir(out) / "partial",
                    stream=progress and progress.stream)
                cpu, wall, cost_source = render_cost(cache, path, time.process_time() - t0, time.perf_counter() - w0,
                                                     started)
                check = {**pt, **_check(spec, pt_path, path)}
            r = _score_one(spec, path, settings, with_images=f["kind"] == REALISTIC, paper=papers[kind][0])
            if check is not None:
                check["converged_cpu_s"] = converged_cost(check["cpu_s"], check["noise_median"], film * film)
                r["pathtraced"] = check
            r["reference_engine"] = "perturbation" if check is not None else "mitsuba"
            images = r.pop("_images", None)
            if images is not None:
                strip[kind] = images
            pix = film * film
            r.update({**{k: f[k] for k in ("name", "kind", "length_class")}, "view": kind, "target_cv": f["cv"],
                      "target_length_m": f["length_m"], "period_m": period, "shape": list(data.shape),
                      "box_periods": 2.0 * float(spec.params["extent"]) / period if f["kind"] != "uniform" else None,
                      "field_seed": seed + FIELD_SEED_OFFSET + i, "cpu_s": cpu, "render_wall_s": wall, "cost_source": cost_source,
                      "converged_cpu_s": converged_cost(cpu, r["noise_median"], pix),
                      "length_in": {k: r["length_m"] / v for k, v in sc.items()},
                      "block_lengths": r["block_width_m"] / r["length_m"] if r["length_m"] > 0 else None,
                      "file": _rel(path, out), "field_file": _rel(npy, out)})
            if f["kind"] == REALISTIC:
                r["outer_scale_m"], r["slope"] = f["outer_scale_m"], f["slope"]
            rows.append(r)
            if progress:
                best = min(PS.SCORED, key=lambda m: r["net"]["pixel"][m]["rms_excess"])
                progress.info(f"[{len(rows)}] {kind} / {f['name']}: CV {r['cv']:.2f}, ell {r['length_m']:.3g} m, noise "
                              f"{r['noise_median']:.3f}, best {best} (rms excess "
                              f"{r['net']['pixel'][best]['rms_excess']:.3f}); {cpu:.0f} CPU-s")
    cost = {kind: {"cpu_s_median": float(np.median([r["cpu_s"] for r in rows if r["view"] == kind])),
                   "converged_cpu_s_median": float(np.median([r["converged_cpu_s"] for r in rows if r["view"] == kind])),
                   "converged_cpu_s_max": float(np.max([r["converged_cpu_s"] for r in rows if r["view"] == kind]))}
            for kind in settings["kinds"]}
    checks = [r["pathtraced"] for r in rows if r.get("pathtraced")]
    for kind in settings["kinds"] if checks else ():  # the estimator against the path tracer, same fields
        both = [r for r in rows if r["view"] == kind and r.get("pathtraced")]
        if both:
            cost[kind]["checked"] = {
                "n": len(both),
                **{k: float(np.median([r[k] for r in both])) for k in ("cpu_s", "converged_cpu_s", "noise_median")},
                **{f"pathtraced_{k}": float(np.median([r["pathtraced"][k] for r in both]))
                   for k in ("cpu_s", "converged_cpu_s", "noise_median")}}  # medians over the fields
    check = None
    if checks:
        verdicts = [c["agreement"]["verdict"] for c in checks]
        check = {"n": len(checks), "verdicts": {v: verdicts.count(v) for v in sorted(set(verdicts))},
                 "chi2_dof_median": float(np.median([c["agreement"]["chi2_dof"] for c in checks])),
                 "disagree": [{"view": r["view"], "field": r["name"], **r["pathtraced"]["agreement"]}
                              for r in rows if r.get("pathtraced") and r["pathtraced"]["agreement"]["verdict"] == "DISAGREE"]}
    engine = ("perturbation" if len(checks) == len(rows) else "mixed") if checks else "mitsuba"
    return ({"settings": settings, "rows": rows, "cost": cost, "check": check, "reference_engine": engine,
             "scales": {k: scales(base[k]) for k in base},
             "scene": {k: {n: base[k][n] for n in ("mfp", "albedo", "g", "h", "eye_z", "sun_elevation", "extent")
                           if n in base[k]} for k in base},
             "render_cpu_s": float(sum(r["cpu_s"] for r in rows)),
             "cost_sources": sorted({r["cost_source"] for r in rows}),
             "render_wall_s": float(sum(r["render_wall_s"] for r in rows)),
             "tolerance": float(settings["tolerance"]), "verdict_z": PS.VERDICT_Z,
             "converged": {"noise": CONVERGED_NOISE, "side_px": CONVERGED_SIDE},
             "seeds": {"fields": seed + FIELD_SEED_OFFSET, "renders": seed + RENDER_SEED_OFFSET,
                       **({"perturbation": seed + PERTURBATION_SEED_OFFSET} if checks else {})},
             "methods": list(PS.SCORED), "paper_params": {k: v[1] for k, v in papers.items()}}, strip)


def _clearly_below(a: dict, b: dict) -> bool:
    """Whether score ``a``'s squared excess is below ``b``'s by more than
    :data:`~analysis.patchy_score.VERDICT_Z` standard errors of the difference."""
    return a["e2"] + PS.VERDICT_Z * math.hypot(a["e2_se"], b["e2_se"]) < b["e2"]


def summary(n: dict) -> dict:
    """Per view, scope (``pixel``, ``area``), method and correlation-length class (and
    ``realistic``): the smallest measured CV at which the method breaks (None: nowhere), the
    largest at which it holds, and the counts of each verdict; per view and scope, on how many
    patchy fields each patchy method's squared excess is below twostream's (``n``) and above it
    (``worse``) by more than :data:`analysis.patchy_score.VERDICT_Z` standard errors of their
    difference (both standard errors combined as if independent: conservative, their noise
    being the same reference's), the rest within noise; the CV-0 verdicts."""
    out = {}
    for kind in n["settings"]["kinds"]:
        rows = [r for r in n["rows"] if r["view"] == kind]
        classes = list(dict.fromkeys(r["length_class"] for r in rows if r["length_class"])) + [REALISTIC]
        for scope in ("pixel", "area"):
            for m in n["methods"]:
                for cls in classes:
                    group = [r for r in rows if (r["length_class"] or r["kind"]) == cls and r["net"][scope][m]]
                    v = {w: [r["cv"] for r in group if r["net"][scope][m]["verdict"] == w]
                         for w in (PS.HOLDS, PS.BREAKS, PS.UNDECIDED)}
                    out.setdefault(kind, {}).setdefault(scope, {}).setdefault(m, {})[cls] = {
                        "breaks_from_cv": min(v[PS.BREAKS]) if v[PS.BREAKS] else None,
                        "holds_to_cv": max(v[PS.HOLDS]) if v[PS.HOLDS] else None,
                        **{f"n_{w}": len(c) for w, c in v.items()}}
        patchy = [r for r in rows if r["cv"] > 0]
        for scope in ("pixel", "area"):
            ok = [r for r in patchy if r["net"][scope]["twostream"]]
            out[kind][scope]["better_than_twostream"] = {
                m: {"n": sum(_clearly_below(r["net"][scope][m], r["net"][scope]["twostream"]) for r in ok),
                    "worse": sum(_clearly_below(r["net"][scope]["twostream"], r["net"][scope][m]) for r in ok),
                    "of": len(ok)} for m in PS.PATCHY}
        uniform = next((r for r in rows if r["kind"] == "uniform"), None)
        out[kind]["uniform"] = {m: uniform["net"]["pixel"][m]["verdict"] for m in n["methods"]} if uniform else {}
    return out
