"""Stage: converged references where the panels are (issue 22; the preset's
``panel_reference`` block, none: skipped).

A discrete-ordinates reference is exact on the sky and ground rays of a plane-parallel slab,
but the slab has no panels, so the light the panels shadow and reflect around them is
missing there, and on the panels themselves the reference is the disort engine's panel
formula (the estimator's zeroth order). Here each listed scene is rendered by the perturbation estimator (``L = L0 + dL``,
:mod:`hazestudy.engines.perturbation`, docs/PHYSICS.md 15) at the reference's own film, and

* **checked** per pixel against the path tracer on the study's path-traced scene (its film;
  both engines at the check's samples and passes; z-tests with both images' variances,
  :func:`analysis.agreement.compare`; panels included);
* **set beside the plane-parallel reference**: the relative difference per pixel, on the
  panels, on the sky and ground pixels next to them (within ``near_px``) and on all other
  sky and ground pixels, with the z-test of the plane-parallel reference against it there
  (a measured map of the panels' effect on the light field);
* **scored**: every method (the parameter set each shows in the scene figures) against both
  references, the 90th percentile CIEDE2000 over the haze pixels and the image verdict of
  the atlas's rule (:func:`analysis.metrics.image_verdict` at ``HOLDS_DE00``, the
  reference's noise included), overall and next to the panels.

The stage runs before the evaluation, which scores these scenes' images against the 3-D
references (:func:`hazestudy.stages.evaluation.converged_references`). The renders are the study's tasks (this process or the cluster, :mod:`hazestudy.study.tasks`),
cached by their digests (a rerun only scores, a few seconds); the numbers go to
``numbers["panel_reference"]``, the maps to ``panel_reference.png``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis import agreement as A, constants as C, figures, metrics, model
from analysis.exr import read_exr

from hazestudy.engines.renderfile import load_passes
from hazestudy.infra import paths
from hazestudy.study.cluster import Task
from hazestudy.study.tasks import render_key, render_task
from .atlas import HOLDS_DE00
from .context import Context
from .evaluation import evaluate_image, reference_noise
from .parameters import method_sets, parameter_sets, physics_params, shown_for, shown_set
from .pixels import exact_pixels, valid_pixels

#: The estimator's renders start this far above the study's seed, clear of the validation's
#: (1000), the 3-D check's (5000 and up) and the patchy atlas's (9000, 9500) [1].
SEED_OFFSET = 9800
#: The check renders' seeds, above the reference's: the estimator's and the path tracer's
#: apart, so that the two images' noise is independent (their z-test assumes it) [1].
CHECK_SEED_OFFSET, PATHTRACED_CHECK_SEED_OFFSET = 9900, 9950


def panel_reference(ctx: Context) -> None:
    """Stage: every scene of the preset's ``panel_reference`` block (none: skipped); the
    renders run as the study's tasks (this process or the cluster), then each is scored."""
    settings = ctx.study.panel_reference
    if not settings:
        ctx.progress.info("no panel_reference block in the preset: skipped")
        return
    tasks = render_tasks(ctx, settings)
    results = ctx.runner.run(list(tasks.values()), ctx.progress)
    files = {k: Path(results[t.key]) for k, t in tasks.items()}
    rows, maps = [], []
    for sid in settings["scenes"]:
        if (sid, "reference") not in files:
            ctx.progress.info(f"panel reference {sid}: no discrete-ordinates reference or geometry in this run: skipped")
            continue
        row, mp = scene_reference(ctx, sid, settings, files)
        rows.append(row)
        maps.append(mp)
    ctx.numbers["panel_reference"] = {"settings": settings, "rows": rows, "threshold_de00": HOLDS_DE00,
                                      "percentile": metrics.DECIDE_PERCENTILE, "noise_z": metrics.BIN_NOISE_Z,
                                      "alpha": A.ALPHA}
    if maps:
        _figure(ctx, rows, maps)


def _task(ctx: Context, spec, engine: str, spp: int, passes: int, seed: int) -> Task:
    threads = C.RENDER_THREADS
    args = (spec, engine, spp, passes, seed, threads, str(paths.renders_dir(ctx.out) / "panel_reference"),
            str(paths.cache_dir(ctx.out) / "partial"))
    return Task(render_key(spec, engine, spp, passes, seed, threads), render_task, args,
                f"panel reference {spec.kind} ({engine}, {spp} x {passes} spp)", threads=threads)


def render_tasks(ctx: Context, settings: dict) -> dict:
    """``{(scene, role): Task}``: per scene whose reference and geometry this run has, the
    estimator at the reference's film (``reference``), and, where the path-traced scene is in
    the run, the estimator and the path tracer on it at the check's samples (``check``,
    ``check_pathtraced``)."""
    chk = settings["check"]
    out = {}
    for sid in settings["scenes"]:
        ref_id, pt_id = f"scene/{sid}", f"mitsuba/{sid}"
        if ref_id not in ctx.renders or ref_id not in ctx.geometry:
            continue
        out[sid, "reference"] = _task(ctx, ctx.specs[ref_id], "perturbation", int(settings["spp"]),
                                      int(settings["passes"]), ctx.study.seed + SEED_OFFSET)
        if pt_id in ctx.specs and pt_id in ctx.geometry:
            for role, engine, offset in (("check", "perturbation", CHECK_SEED_OFFSET),
                                         ("check_pathtraced", "mitsuba", PATHTRACED_CHECK_SEED_OFFSET)):
                out[sid, role] = _task(ctx, ctx.specs[pt_id], engine, int(chk["spp"]), int(chk["passes"]),
                                       ctx.study.seed + offset)
    return out


def _lum(layers: dict):
    """Channel-mean image, the variance of its mean (channels correlated) and the pass count."""
    passes = load_passes(layers)
    return (np.nanmean(layers[""], -1), metrics.channel_mean_variance(layers["var"], passes),
            len(passes) if passes is not None else None)


def _dilate(mask: np.ndarray, px: int) -> np.ndarray:
    """``mask`` grown by ``px`` pixels (8-connected)."""
    out = mask.copy()
    for _ in range(px):
        grown = out.copy()
        grown[1:] |= out[:-1]
        grown[:-1] |= out[1:]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        grown[1:, 1:] |= out[:-1, :-1]
        grown[1:, :-1] |= out[:-1, 1:]
        grown[:-1, 1:] |= out[1:, :-1]
        grown[:-1, :-1] |= out[1:, 1:]
        out = grown
    return out


def _region(rel: np.ndarray, z: np.ndarray, sel: np.ndarray) -> dict:
    """The relative difference on the pixels ``sel``: mean, its standard error over the
    pixels, median, 5th and 95th percentile, and the fraction beyond 3 standard errors of
    the converged reference (its noise only: the plane-parallel one has none)."""
    ok = sel & np.isfinite(rel) & np.isfinite(z)
    n = int(np.count_nonzero(ok))
    if not n:
        return {"pixels": 0}
    r = rel[ok]
    return {"pixels": n, "mean": float(r.mean()), "mean_se": float(r.std(ddof=1) / np.sqrt(n)) if n > 1 else None,
            "median": float(np.median(r)), "p5": float(np.percentile(r, 5)), "p95": float(np.percentile(r, 95)),
            "frac_z_gt_3": float(np.mean(np.abs(z[ok]) > 3.0))}


def scene_reference(ctx: Context, sid: str, settings: dict, files: dict) -> tuple[dict, dict]:
    """One scene: its converged reference, the check against the path tracer, the
    plane-parallel reference against it and the methods against both (``(row, maps)``;
    ``files``: the renders of :func:`render_tasks` by ``(scene, role)``)."""
    ref_id = f"scene/{sid}"
    spec, geom = ctx.specs[ref_id], ctx.geometry[ref_id]
    path = files[sid, "reference"]
    layers, meta = read_exr(path)
    d_layers, d_meta = ctx.read(ref_id)
    ref_d = d_layers[""]
    m_p, var_p, k_p = _lum(layers)
    m_d = np.nanmean(ref_d, -1)
    valid = valid_pixels(ref_d, geom) & valid_pixels(layers[""], geom)
    exact = exact_pixels(geom)
    panel = valid & ~exact
    near = valid & exact & _dilate(~exact, int(settings["near_px"]))
    far = valid & exact & ~near
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = m_p / m_d - 1.0
        z = (m_p - m_d) / np.sqrt(var_p)
        noise_rel = np.sqrt(var_p) / m_p
    row = {"scene": sid, "kind": spec.kind, "file": _rel(ctx, path), "film": list(spec.film_size),
           "spp": int(settings["spp"]), "passes": int(settings["passes"]),
           "pass_wall_s": float(meta["wall_time_s"]), "table_build_s": float(meta.get("field_build_s", 0.0)),
           "noise_median": float(np.nanmedian(noise_rel[valid])), "noise_p90": float(np.nanpercentile(noise_rel[valid], 90)),
           "panel_pixels": int(np.count_nonzero(panel)),
           "plane_parallel": {"panels": _region(rel, z, panel), "near": _region(rel, z, near),
                              "far": _region(rel, z, far),
                              "test_off_panels": A.compare(m_d, 0.0, None, m_p, var_p, k_p, valid & exact).as_dict()}}
    row["check"] = _check(ctx, sid, settings, files) if (sid, "check") in files else None
    row["methods"] = _methods(ctx, sid, ref_d, layers, geom, d_meta, valid, near)
    return row, {"reference": ref_d, "converged": layers[""], "rel": np.where(valid, rel, np.nan), "panel": ~exact}


def _rel(ctx: Context, path) -> str:
    return str(path.relative_to(ctx.out)) if path.is_relative_to(ctx.out) else str(path)


def _check(ctx: Context, sid: str, settings: dict, files: dict) -> dict:
    """The estimator against the path tracer per pixel (panels included), on the study's
    path-traced scene at its film, both rendered at the check's settings (the study's own
    render has too few samples per pass for a z-test on the panels: a pass of few samples is
    skewed there and its variance estimate too low, PHYSICS 15.11)."""
    pt_id = f"mitsuba/{sid}"
    chk = settings["check"]
    path, pt_path = files[sid, "check"], files[sid, "check_pathtraced"]
    layers, pt_layers = read_exr(path)[0], read_exr(pt_path)[0]
    m_t, var_t, k_t = _lum(pt_layers)
    m_p, var_p, k_p = _lum(layers)
    geom = ctx.geometry[pt_id]
    use = valid_pixels(pt_layers[""], geom) & valid_pixels(layers[""], geom)
    res = A.compare(m_t, var_t, k_t, m_p, var_p, k_p, use).as_dict()
    exact = exact_pixels(geom)
    res["panels_only"] = A.compare(m_t, var_t, k_t, m_p, var_p, k_p, use & ~exact).as_dict()
    return {"file": _rel(ctx, path), "pathtraced_file": _rel(ctx, pt_path), "film": list(ctx.specs[pt_id].film_size),
            "spp": int(chk["spp"]), "passes": int(chk["passes"]), "scene": pt_id, **res}


def _methods(ctx: Context, sid: str, ref_d, layers, geom, meta, valid, near) -> dict:
    """Every method (its shown set) against the plane-parallel and the converged reference:
    the 90th-percentile CIEDE2000 over the haze pixels and next to the panels, and the image
    verdict of the atlas's rule with each reference's noise."""
    phys = model.physical_params(meta.get("params"))
    white = phys.n0
    sets = parameter_sets(ctx, sid, phys)
    sets["physics"] = physics_params(meta)
    shown = shown_set(sets)
    seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
    haze = valid & seg.entered
    refs = {"plane_parallel": (ref_d, np.zeros(ref_d.shape[:2]), np.zeros(ref_d.shape[:2])),
            "converged": (layers[""], *_noise(layers, white))}
    out = {}
    for method in model.ALL_METHODS:
        which = shown_for(method, shown)
        p = method_sets(method, sets, meta["params"])[which]
        out[method] = {"set": which}
        for name, (ref, lum_var, noise_de) in refs.items():
            ev = evaluate_image(ref, lum_var, geom, p, white, method)
            de = ev["de00"]
            out[method][name] = {
                "haze": metrics.image_verdict(de[haze], noise_de[haze], HOLDS_DE00),
                "near": metrics.image_verdict(de[near & seg.entered], noise_de[near & seg.entered], HOLDS_DE00),
                "rel_mean_haze": float(np.nanmean(np.nanmean(ev["rel"], -1)[haze])) if np.any(haze) else None}
    return out


def _noise(layers: dict, white):
    """The converged reference's channel-mean variance and the CIEDE2000 of one standard error."""
    nz = reference_noise(layers[""], layers["var"], white, load_passes(layers))
    return nz["lum_var"], nz["de00"]


def _figure(ctx: Context, rows: list[dict], maps: list[dict]) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(maps), 3, figsize=(10.5, 3.4 * len(maps)), squeeze=False)
    for ax_row, r, mp in zip(axes, rows, maps):
        scale = float(np.nanpercentile(np.nanmean(mp["reference"], -1), 90)) or 1.0
        for ax, img, title in ((ax_row[0], mp["reference"], f"{r['scene']}: discrete ordinates\n(plane-parallel slab, "
                                                              "panel formula on the panels)"),
                               (ax_row[1], mp["converged"], f"{r['scene']}: perturbation estimator\n"
                                                             f"({r['spp']} x {r['passes']} spp, median noise "
                                                             f"{r['noise_median']:.2%})")):
            ax.imshow(figures.tonemap(np.nan_to_num(img), 1.0 / scale))
            ax.set_title(title, fontsize=8)
        v = mp["rel"]
        lim = float(np.nanpercentile(np.abs(v), 98)) if np.isfinite(v).any() else 0.1
        im = ax_row[2].imshow(v, cmap="RdBu_r", vmin=-lim, vmax=lim)
        ax_row[2].contour(mp["panel"].astype(float), levels=[0.5], colors="k", linewidths=0.4)
        pp = r["plane_parallel"]
        ax_row[2].set_title(f"3-D / plane-parallel - 1 (black: panel edges)\nnear the panels "
                            f"{pp['near'].get('mean', float('nan')):+.2%}, on them {pp['panels'].get('mean', float('nan')):+.2%}",
                            fontsize=8)
        fig.colorbar(im, ax=ax_row[2], fraction=0.046)
        for ax in ax_row:
            ax.set_xticks([])
            ax.set_yticks([])
    path = paths.report_dir(ctx.out) / "panel_reference.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=figures.DPI, bbox_inches="tight")
    plt.close(fig)
    ctx.figures["panel_reference"] = (
        path, "Per scene (inside, above_down): its discrete-ordinates reference (plane-parallel slab; on the panels the disort "
              "engine's panel formula), the perturbation estimator's 3-D reference (what the atlas scores the scene against) "
              "(L = L0 + dL, docs/PHYSICS.md 15) at the same film, and their relative difference per pixel (pixels "
              "left out of every comparison blank). Common exposure per row (Reinhard tone map of radiance / its "
              "90th percentile, sRGB).", "hazestudy.stages.panel_reference._figure")
