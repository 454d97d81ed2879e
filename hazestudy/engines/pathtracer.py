"""The path tracer: reference renders to EXR (mean, variance of the mean, metadata).

A render is ``K`` independent passes of the scene's integrator (``haze`` by default, or
Mitsuba's ``volpath``; ``max_depth``, ``rr_depth`` from :mod:`analysis.constants`), pass
``k`` with seed ``seed + k``, accumulated in float64 (one huge float32 accumulation biases
low: docs/PHYSICS.md). The file (:mod:`hazestudy.engines.renderfile`) holds the mean
(layer ``""``), the variance of that mean, ``var = s^2 / K`` with ``s^2`` the sample
variance across passes (layer ``"var"``; :func:`analysis.passes.mean_and_variance`), and
the passes. Renders are cached by
:meth:`hazestudy.scenes.SceneSpec.digest` (scene file, plugins, parameters, render
settings): a file with the same digest is reused unless ``force``. Finished passes are
kept in a partial file (``paths.cache_dir()/partial``), so an interrupted render resumes;
the output file is written atomically only when every pass is done.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import os
import sys
import time
from pathlib import Path

import numpy as np

from analysis import constants as C, exr
from analysis.passes import mean_and_variance
from analysis.atomic import atomic_path
from analysis.damaged import read_cached

from hazestudy.engines.errors import EngineError
from hazestudy.engines.renderfile import PASS_LAYER, cached_digest, output_path, read_partial
from hazestudy.infra import paths
from hazestudy.infra.digests import product_code
from hazestudy.infra.errors import interrupted
from hazestudy.infra.floatmode import worker_float_mode
from hazestudy.infra.mitsuba_env import drjit, mitsuba, versions
from hazestudy.scenes import STUDY_INTEGRATOR, SceneSpec, check_integrator

#: Largest ``spp`` and ``passes`` accepted (a pass's samples, spp x pixels, must
#: also stay below 2^32: MAX_PASS_SAMPLES).
MAX_SPP = 2**24
MAX_PASSES = 10_000
#: Most samples in one pass, ``spp x width x height``.
MAX_PASS_SAMPLES = 2**32 - 1


def check_settings(spp: int, passes: int, seed: int, pixels: int = 1) -> None:
    if not 1 <= spp <= MAX_SPP:
        raise EngineError(f"--spp {spp}: must lie in [1, {MAX_SPP}]")
    if spp * pixels > MAX_PASS_SAMPLES:
        raise EngineError(f"--spp {spp}: {spp} x {pixels} pixels is more than {MAX_PASS_SAMPLES} samples in one "
                         f"pass; lower --spp and raise --passes")
    if passes < 2:
        raise EngineError(f"--passes {passes}: must be >= 2 (the variance image needs two passes)")
    if not 0 <= seed <= 2**32 - 1 - passes:
        raise EngineError(f"--seed {seed}: must lie in [0, 2^32 - 1 - passes]")


def render_settings(spp: int, passes: int, seed: int, threads: int = C.RENDER_THREADS,
                    integrator: str = STUDY_INTEGRATOR) -> dict:
    """Everything besides the scene that determines the image (part of the digest), the
    code of the engine and of all it imports (plugins, scene layer) included."""
    return {"spp": int(spp), "passes": int(passes), "seed": int(seed), "threads": int(threads),
            "integrator": {"type": check_integrator(integrator), "max_depth": C.MAX_DEPTH, "rr_depth": C.RR_DEPTH},
            "code": product_code("render")}


def render(spec: SceneSpec, spp: int = C.SPP, passes: int = C.PASSES, seed: int = C.BASE_SEED, out=None,
           force: bool = False, partial_dir=None, stream=None, threads: int = C.RENDER_THREADS,
           integrator: str = STUDY_INTEGRATOR) -> Path:
    """Render ``spec`` (``passes`` x ``spp`` on ``threads`` Dr.Jit threads with
    ``integrator``), write the EXR, return its path (reused if cached)."""
    w, h = spec.film_size
    check_settings(spp, passes, seed, pixels=w * h)
    stream = stream if stream is not None else sys.stderr
    settings = render_settings(spp, passes, seed, threads, integrator)
    digest = spec.digest(settings)
    path = output_path(spec, digest, out)
    if path.is_file() and not force and cached_digest(path, stream) == digest:
        print(f"render {spec.kind}: reusing {path} (same digest {digest[:12]})", file=stream, flush=True)
        return path

    partial = Path(partial_dir) if partial_dir is not None else paths.cache_dir() / "partial"
    partial_file = partial / f"{spec.kind}-{digest}.npz"
    mitsuba()  # no rendering here: said before any file or folder is made
    with _claimed(partial_file, spec.kind, stream):
        # another process may have finished this very render while this one waited
        if path.is_file() and not force and cached_digest(path, stream) == digest:
            print(f"render {spec.kind}: reusing {path} (rendered by another process meanwhile)", file=stream,
                  flush=True)
            return path
        return _render_claimed(spec, spp, passes, seed, path, force, partial_file, stream, threads, integrator,
                               settings, digest)


@contextlib.contextmanager
def _claimed(partial_file: Path, kind: str, stream):
    """Hold an exclusive lock (``fcntl``) on ``<partial>.lock`` for the render: a second
    identical render waits here, then reuses the first's file or resumes its partial."""
    partial_file.parent.mkdir(parents=True, exist_ok=True)
    lock_path = partial_file.with_suffix(".lock")
    said = False
    while True:
        lock = open(lock_path, "a+b")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not said:
                print(f"render {kind}: the same render is running in another process; waiting for it "
                      f"({lock_path})", file=stream, flush=True)
                said = True
            fcntl.flock(lock, fcntl.LOCK_EX)
        try:  # the holder before removed the lock file on its way out: lock the new one
            if os.stat(lock_path).st_ino == os.fstat(lock.fileno()).st_ino:
                break
        except FileNotFoundError:
            pass
        lock.close()
    try:
        yield
    finally:
        lock_path.unlink(missing_ok=True)
        lock.close()


def _render_claimed(spec, spp, passes, seed, path, force, partial_file, stream, threads, integrator, settings,
                    digest) -> Path:
    state = _load_partial(partial_file, digest, passes, stream) if not force else None
    mi = mitsuba()
    drjit().set_thread_count(int(threads))  # the image depends on it (RENDER_THREADS)
    t_start = time.perf_counter()
    scene = spec.load(integrator, spp=spp, max_depth=C.MAX_DEPTH, rr_depth=C.RR_DEPTH)
    if state is None:
        state = {"images": [], "pass_times": []}
    elif state["done"]:
        print(f"render {spec.kind}: resuming after {state['done']}/{passes} passes ({partial_file})",
              file=stream, flush=True)
    resumed = len(state["pass_times"])
    for k in range(resumed, passes):
        t0 = time.perf_counter()
        try:
            image = _render_pass(mi, scene, seed + k, spp)
        except BaseException as exc:
            if interrupted(exc):
                done = len(state["pass_times"])
                kept = f"{done} finished pass(es) kept in {partial_file} (the same command resumes)" if done \
                    else "no pass had finished"
                print(f"render {spec.kind}: interrupted in pass {k + 1}/{passes}; {kept}", file=stream, flush=True)
                raise KeyboardInterrupt from None
            raise
        state["images"].append(image)
        state["pass_times"].append(time.perf_counter() - t0)
        _save_partial(partial_file, digest, state)
        done = len(state["pass_times"])
        eta = np.mean(state["pass_times"]) * (passes - done)
        print(f"render {spec.kind}: pass {done}/{passes} (seed {seed + k}) {state['pass_times'][-1]:.1f} s, "
              f"ETA {eta:.0f} s", file=stream, flush=True)

    stack = np.stack(state["images"])
    mean, var = mean_and_variance(stack)
    meta = spec.metadata()
    meta.update({
        "spp": spp, "passes": passes, "seeds": [seed + k for k in range(passes)], "threads": int(threads),
        "integrator": settings["integrator"], "variant": mi.variant(),
        "wall_time_s": float(np.sum(state["pass_times"])), "pass_times_s": state["pass_times"],
        "load_and_write_s": None, "versions": versions(), "digest": digest,
        "resumed_after_passes": resumed,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    })
    meta.update({k: meta["versions"][k] for k in ("mitsuba", "drjit", "llvm")})
    # this process's time besides its own passes (passes of an earlier, interrupted run are not in it)
    meta["load_and_write_s"] = time.perf_counter() - t_start - float(np.sum(state["pass_times"][resumed:]))
    # the passes themselves are kept (layers pass.k): error against render time uses them; on a full
    # disk the partial file stays (every pass is in it: a rerun only writes the image)
    exr.write_exr(path, {"": mean, "var": var, **{f"{PASS_LAYER}.{k}": im for k, im in enumerate(stack)}}, meta)
    partial_file.unlink(missing_ok=True)
    print(f"render {spec.kind}: wrote {path} ({meta['wall_time_s']:.1f} s)", file=stream, flush=True)
    return path


def _render_pass(mi, scene, seed: int, spp: int) -> np.ndarray:
    """One independent pass as float64 (H, W, 3), in the worker threads' float mode on every
    thread (the same bits at 1 thread as at 2: docs/PHYSICS.md 8.11)."""
    with worker_float_mode():
        return np.array(mi.render(scene, seed=seed, spp=spp), dtype=np.float64)[..., :3]


def _load_partial(path: Path, digest: str, passes: int, stream=None) -> dict | None:
    """The finished passes of an interrupted render, or None (a damaged file is reported
    in one line and removed; one of other settings is ignored)."""
    z = read_cached(path, "partial render", read_partial, stream)
    if z is None or str(z["digest"]) != digest:
        return None
    times = [float(t) for t in z["pass_times"]]
    if len(z["images"]) != len(times) or len(times) > passes:
        return None
    return {"images": list(z["images"]), "pass_times": times, "done": len(times)}


def _save_partial(path: Path, digest: str, state: dict) -> None:
    needed = sum(np.asarray(im).nbytes for im in state["images"]) + 1024
    with atomic_path(path, needed) as tmp:
        np.savez(tmp, digest=np.array(digest), images=np.asarray(state["images"]),
                 pass_times=np.array(state["pass_times"], dtype=np.float64))
