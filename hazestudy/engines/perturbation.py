"""``--engine perturbation``: renders by the perturbation estimator ``L = L0_d + dL``
(docs/PHYSICS.md 15), for patchy haze with the target panels in the layer (uniform grey
profile, the ``hazeslab`` noise or a density file, eye inside or above; ``inside``'s panels, ``above_down``'s
ground targets; ``above``'s panels, above the layer, are refused).

The scene is loaded as for the path tracer; its ``hazeslab`` and sensor are kept, the
image is made by the ``perturbation`` integrator (:mod:`plugins.perturbation_integrator`,
registered here, not by :func:`plugins.register_all`, so the path tracer's code digest
does not see it), handed the tables of :func:`analysis.perturbation.field.build_field`
as Dr.Jit textures, and the panels (:func:`panel_constants`: a scene of the panels alone,
per normal the slab's irradiance in depth from ``Solution.irradiance``). The file has the path tracer's layout (:mod:`hazestudy.engines.pathtracer`:
mean, variance of the mean over ``K`` passes, the passes, the header) and its cache and
resume rules (its helpers are imported); the digest's code is this module's import
closure and the table resolution is part of the settings.
"""

from __future__ import annotations

import dataclasses
import datetime
import sys
import time
from pathlib import Path

import numpy as np

from analysis import constants as C, exr
from analysis.passes import mean_and_variance
from analysis.corrected.physics import ScenePhysics
from analysis.perturbation.field import FieldResolution, build_field, texture_fetch, textures
from analysis.perturbation.walk import RR_DEPTH

from hazestudy.engines.errors import EngineError
from hazestudy.engines.pathtracer import _claimed, _load_partial, _save_partial, check_settings
from hazestudy.engines.renderfile import PASS_LAYER, cached_digest, output_path
from hazestudy.infra import paths
from hazestudy.infra.digests import code_digest_of
from hazestudy.infra.floatmode import worker_float_mode
from hazestudy.infra.mitsuba_env import drjit, mitsuba, versions
from hazestudy.scenes import STUDY_INTEGRATOR, SceneSpec

#: Name of the integrator and of the engine.
INTEGRATOR = "perturbation"
#: Head-room of the walk's majorant ``(1 + a) sigma_t0`` against float32 rounding [1].
MAJORANT_SAFETY = 1e-5
#: Rate of the sun rays' residual ratio tracking in units of the residual's bound [1]:
#: weights in ``[1 - 1/kappa, 1 + 1/kappa]``, relative variance ``exp(int r^2 / (kappa
#: r_max)) - 1``; 2 keeps a residual at its bound from giving all-or-nothing weights.
RESIDUAL_RATE = 2.0
#: Kinds whose panels stand above the layer, where the walk does not go (refused with panels).
PANELS_OUTSIDE_LAYER = ("above",)
#: Uniform relative depths of the panels' irradiance tables over their height range [1]
#: (linear interpolation; docs/PHYSICS.md 15.11).
PANEL_IRRADIANCE_NODES = 33
#: Albedo of a panel's back face: the scene's ``diffuse`` BSDF is one-sided (Mitsuba's
#: diffuse reflects nothing seen from behind), so the back is black [1].
BACK_ALBEDO = (0.0, 0.0, 0.0)


def _mesh_quads(spec: SceneSpec) -> np.ndarray:
    """The panels' quads (P, 4, 3) as the scene's OBJ orders them (face normal toward the eye)."""
    v = [[float(c) for c in line.split()[1:4]] for line in spec.mesh.splitlines() if line.startswith("v ")]
    return np.asarray(v, dtype=np.float64).reshape(-1, 4, 3)


def _front_normals(quads: np.ndarray) -> np.ndarray:
    """The distinct unit front normals (K, 3) of the quads, Mitsuba's face normal
    ``(p1 - p0) x (p2 - p0)`` (each faces the eye: :func:`hazestudy.scenes.targets._facing`)."""
    out = []
    for q in quads:
        n = np.cross(q[1] - q[0], q[2] - q[0])
        n = n / np.linalg.norm(n)
        if not any(np.dot(n, m) > 1.0 - 1e-9 for m in out):
            out.append(n)
    return np.array(out)


def panel_constants(mi, spec: SceneSpec, phys: ScenePhysics, sols: list, nodes: int = PANEL_IRRADIANCE_NODES):
    """The ``panels`` entry of :meth:`PerturbationIntegrator.set_field` (None without panels):
    a scene of the panels alone, their albedos, the faces' normals (fronts, backs) and, per normal, the slab's
    diffuse irradiance ``Solution.irradiance - E T0 max(0, n . s)`` at ``nodes`` uniform
    relative depths over the panels' height range (the normal turned into the solver's
    frame: x toward the sun's azimuth)."""
    import tempfile

    if not spec.targets:
        return None
    quads = _mesh_quads(spec)
    h = float(phys.layer_top)
    z = quads[..., 2]
    x_lo, x_hi = (float(np.clip((h - v) / h, 0.0, 1.0)) for v in (z.max(), z.min()))
    x = np.linspace(x_lo, x_hi, nodes)
    s = np.asarray(phys.sun_dir, dtype=np.float64)
    horiz = np.hypot(s[0], s[1])
    hx = s[:2] / horiz if horiz > 0 else np.array([1.0, 0.0])
    front = _front_normals(quads)
    normals = np.concatenate([front, -front])  # each face's own normal: the fronts, then the backs
    tables = []
    for n in normals:
        n_sol = np.array([n[0] * hx[0] + n[1] * hx[1], -n[0] * hx[1] + n[1] * hx[0], n[2]])
        rows = []
        for sol in sols:
            tau = x * sol.slab.tau
            direct = sol.slab.sun_irradiance * np.exp(-tau / sol.slab.mu0) * max(0.0, float(np.dot(n, s)))
            rows.append(sol.irradiance(tau, np.broadcast_to(n_sol, tau.shape + (3,))) - direct)
        tables.append(rows)
    with tempfile.TemporaryDirectory(prefix="hazestudy-perturbation-") as tmp:
        mesh = Path(tmp) / "targets.obj"
        mesh.write_text(spec.mesh)
        scene = mi.load_dict({"type": "scene", "panels": {"type": "obj", "filename": str(mesh), "face_normals": True}})
    return {"scene": scene, "albedo": tuple(float(a) for a in spec.params["target_albedo"]),
            "back_albedo": BACK_ALBEDO, "normals": [tuple(float(c) for c in n) for n in normals],
            "x_lo": x_lo, "x_hi": x_hi, "irradiance": tables}


def check_scene(spec: SceneSpec) -> ScenePhysics:
    """The scene's physics, if the estimator covers it (else EngineError in one line)."""
    p = spec.params
    if spec.kind in PANELS_OUTSIDE_LAYER and spec.targets:
        raise EngineError(f"--engine perturbation: scene {spec.kind!r} has panels above the layer (the walk "
                          f"tracks the layer only; --set target_rows=0)")
    phys = ScenePhysics.from_scene_params(p)
    if phys.profile != "uniform" or len(set(np.asarray(phys.mfp).tolist())) != 1:
        raise EngineError("--engine perturbation: a uniform, grey haze profile only")
    if spec.kind == "probe":
        raise EngineError("--engine perturbation: the probe scene is not supported")
    return phys


def field_constants(mi, phys: ScenePhysics, resolution: FieldResolution, medium, spec: SceneSpec | None = None) -> dict:
    """What :meth:`PerturbationIntegrator.set_field` needs: textures, fetch, constants."""
    from analysis import disort

    fld = build_field(phys, resolution)
    tex = textures(mi, fld)
    sols = [disort.solve(phys.slab(c)) for c in range(3)]
    s = np.asarray(phys.sun_dir, dtype=np.float64)
    horiz = np.hypot(s[0], s[1])
    sig0 = 1.0 / float(phys.mfp[0])
    scene_sig = float(medium.sigma_t0[0])
    density = getattr(medium, "field", None)
    if density is not None:  # the density file's voxels bound the trilinear lookup
        hi, lo = scene_sig * density.max, scene_sig * float(density.data.min())
    else:
        a = float(medium.noise_amplitude)
        hi, lo = scene_sig * (1.0 + a), scene_sig * (1.0 - a)
    residual = max(hi - sig0, sig0 - lo)
    return {
        "smooth": tex["smooth"], "source": tex["source"],
        "fetch": lambda t, x, mu, phi: texture_fetch(mi, t, resolution, x, mu, phi),
        "medium": medium, "h": float(phys.layer_top), "sigma_t0": sig0, "sigma_scene": scene_sig,
        "majorant": max(hi, sig0) * (1.0 + MAJORANT_SAFETY), "residual_bar": RESIDUAL_RATE * (residual if residual > 0 else sig0),
        "albedo": tuple(float(v) for v in phys.albedo), "g": float(phys.g),
        "ground_albedo": tuple(float(v) for v in phys.ground_albedo),
        "E": float(phys.sun_irradiance), "sun_dir": tuple(float(c) for c in s),
        "sun_h": (float(s[0] / horiz), float(s[1] / horiz)) if horiz > 0 else (1.0, 0.0),
        "tau_total": tuple(float(t) for t in fld.tau_total),
        "shrink": tuple(float(1.0 - sol.f * sol.slab.albedo) for sol in sols),
        "sky": tuple(float(sol.slab.sky_radiance) for sol in sols),
        "ground": tuple(float(sol.ground_radiance) for sol in sols),
        "build_s": fld.build_s,
        "panels": panel_constants(mi, spec, phys, sols) if spec is not None else None,
    }


def make_integrator(mi, spec: SceneSpec, scene, resolution: FieldResolution = FieldResolution(),
                    rr_depth: int = RR_DEPTH, slab: SceneSpec | None = None, **debug):
    """The ``perturbation`` integrator for a loaded ``scene`` of ``spec``, tables handed in
    (``debug``: ``volume_scale``, ``sun_scale``, ``surface_scale``, ``zeroth_order``); ``slab``
    another scene whose slab gives ``L0`` (default ``spec``'s; the exact check: a thinner one);
    the panels are ``spec``'s."""
    from plugins import perturbation_integrator
    from plugins.haze_integrator import find_slab

    medium = find_slab(scene)
    phys = reference_physics(check_scene(spec), medium) if slab is None else check_scene(slab)
    perturbation_integrator.register(mi)
    integ = mi.load_dict({"type": INTEGRATOR, "rr_depth": int(rr_depth), **{k: float(v) for k, v in debug.items()}})
    integ.set_field(field_constants(mi, phys, resolution, medium, spec))
    return integ


def reference_physics(phys: ScenePhysics, medium) -> ScenePhysics:
    """The slab whose field is ``L0``: the scene's, where the medium has a density file its
    extinction times the field's voxel mean (the plane-parallel slab of the field's mean:
    the perturbation has zero mean over the field; the per-height mean of PHYSICS 15.2 would
    also zero it at each height, not done). Any slab gives an unbiased estimate; this one a
    smaller perturbation."""
    density = getattr(medium, "field", None)
    if density is None:
        return phys
    mean = float(density.data.mean())
    if not mean > 0.0:
        raise EngineError("--engine perturbation: the density field's mean is 0: no slab to perturb")
    return dataclasses.replace(phys, mfp=np.asarray(phys.mfp, dtype=np.float64) / mean)


def render_pass(mi, scene, integrator, seed: int, spp: int) -> np.ndarray:
    """One independent pass as float64 (H, W, 3), in the worker threads' float mode."""
    with worker_float_mode():
        return np.array(mi.render(scene, integrator=integrator, seed=seed, spp=spp), dtype=np.float64)[..., :3]


def render_settings(spp: int, passes: int, seed: int, threads: int = C.RENDER_THREADS,
                    resolution: FieldResolution = FieldResolution()) -> dict:
    """Everything besides the scene that determines the image (part of the digest)."""
    return {"spp": int(spp), "passes": int(passes), "seed": int(seed), "threads": int(threads),
            "integrator": {"type": INTEGRATOR, "rr_depth": RR_DEPTH, "field": resolution.__dict__},
            "code": code_digest_of(__name__)}


def render(spec: SceneSpec, spp: int = C.SPP, passes: int = C.PASSES, seed: int = C.BASE_SEED, out=None,
           force: bool = False, partial_dir=None, stream=None, threads: int = C.RENDER_THREADS,
           resolution: FieldResolution = FieldResolution()) -> Path:
    """Render ``spec`` by the perturbation estimator; write the EXR, return its path (cached)."""
    w, h = spec.film_size
    check_settings(spp, passes, seed, pixels=w * h)
    check_scene(spec)
    stream = stream if stream is not None else sys.stderr
    settings = render_settings(spp, passes, seed, threads, resolution)
    digest = spec.digest(settings)
    path = output_path(spec, digest, out, prefix="perturbation-")
    if path.is_file() and not force and cached_digest(path, stream) == digest:
        print(f"render {spec.kind}: reusing {path} (same digest {digest[:12]})", file=stream, flush=True)
        return path
    partial = Path(partial_dir) if partial_dir is not None else paths.cache_dir() / "partial"
    partial_file = partial / f"perturbation-{spec.kind}-{digest}.npz"
    mi = mitsuba()
    with _claimed(partial_file, spec.kind, stream):
        state = _load_partial(partial_file, digest, passes, stream) if not force else None
        drjit().set_thread_count(int(threads))
        t_start = time.perf_counter()
        scene = spec.load(STUDY_INTEGRATOR, spp=spp, max_depth=C.MAX_DEPTH, rr_depth=C.RR_DEPTH)
        integ = make_integrator(mi, spec, scene, resolution)
        build_s = time.perf_counter() - t_start
        state = state or {"images": [], "pass_times": []}
        resumed = len(state["pass_times"])
        for k in range(resumed, passes):
            t0 = time.perf_counter()
            state["images"].append(render_pass(mi, scene, integ, seed + k, spp))
            state["pass_times"].append(time.perf_counter() - t0)
            _save_partial(partial_file, digest, state)
            print(f"render {spec.kind} (perturbation): pass {k + 1}/{passes} {state['pass_times'][-1]:.1f} s",
                  file=stream, flush=True)
        stack = np.stack(state["images"])
        mean, var = mean_and_variance(stack)
        meta = spec.metadata()
        meta.update({
            "engine": INTEGRATOR, "spp": spp, "passes": passes, "seeds": [seed + k for k in range(passes)],
            "threads": int(threads), "integrator": settings["integrator"], "variant": mi.variant(),
            "wall_time_s": float(np.sum(state["pass_times"])), "pass_times_s": state["pass_times"],
            "field_build_s": build_s, "versions": versions(), "digest": digest, "resumed_after_passes": resumed,
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        })
        meta.update({k: meta["versions"][k] for k in ("mitsuba", "drjit", "llvm")})
        meta["load_and_write_s"] = time.perf_counter() - t_start - float(np.sum(state["pass_times"][resumed:]))
        exr.write_exr(path, {"": mean, "var": var, **{f"{PASS_LAYER}.{k}": im for k, im in enumerate(stack)}},
                      meta)
        partial_file.unlink(missing_ok=True)
    print(f"render {spec.kind}: wrote {path} ({meta['wall_time_s']:.1f} s)", file=stream, flush=True)
    return path
