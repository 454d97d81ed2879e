"""``hazestudy bench perturbation``: efficiency of the perturbation engine (``L0_d + dL``,
:mod:`hazestudy.engines.perturbation`) against the ``haze`` integrator on ``inside``:
without panels, patchy haze of amplitude 0.1 and 0.3, with its panels (the default target
rows) at amplitude 0.3, and periodic lognormal density files of CV 0.3 and 1 without panels
(:data:`CASES`; the walk's majorant is the file's maximum, printed with it).

Both render the same scene at :data:`FILM` px, :data:`PASSES` x :data:`SPP`, the same
seeds; efficiency per pixel is ``1 / (variance of one pass x CPU time of one pass)``
(:func:`hazestudy.checks.integrator_check.efficiency`), its ratio the median over pixels.
The projected time to a 1 % median per-pixel noise at :data:`PROJECT_PX` px scales the
measured CPU time per sample by the pixels and by the samples that median relative
variance needs (the perturbation engine's field build, once per scene, is printed
apart). The tables are the default :class:`~analysis.perturbation.field.FieldResolution`.
Process CPU seconds, one run: printed, not tested. The bench command's ``--width``,
``--spp``, ``--passes`` are not used (this benchmark's film is fixed by the issue).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from hazestudy.checks import integrator_check as ic
from hazestudy.scenes import resolve

#: Cases benchmarked: (noise amplitude [1] or None, target rows: 0 none, None the scene's
#: default, density file's CV or None): the procedural noise, and periodic lognormal files.
CASES = ((0.1, 0, None), (0.3, 0, None), (0.3, None, None), (None, 0, 0.3), (None, 0, 1.0))
#: The density files' correlation length [m] (~ the transport mean free path of the default
#: layer), period (in correlation lengths), cells (nz, ny, nx) and seed.
FILE_ELL, FILE_PERIODS, FILE_CELLS, FILE_SEED = 25.0, 12, (16, 24, 24), 7
#: Film [px], samples per pass, passes, first seed; the image side of the projection [px].
FILM, SPP, PASSES, SEED, PROJECT_PX = 32, 64, 8, 101, 128
#: The target median per-pixel relative noise (standard deviation of the mean / mean) [1].
TARGET_NOISE = 0.01


def _perturbation_passes(spec) -> tuple:
    """(:class:`~hazestudy.checks.integrator_check.Passes` of the perturbation engine, field build s)."""
    from analysis import constants as C
    from hazestudy.engines import perturbation as P
    from hazestudy.infra.mitsuba_env import mitsuba

    mi = mitsuba()
    scene = spec.load("haze", spp=SPP, max_depth=C.MAX_DEPTH, rr_depth=C.RR_DEPTH)
    t0 = time.process_time()
    integ = P.make_integrator(mi, spec, scene)
    build = time.process_time() - t0
    P.render_pass(mi, scene, integ, max(SEED - 1, 0), SPP)  # warm-up: the kernel's compilation
    out, t0 = [], time.process_time()
    for k in range(PASSES):
        out.append(P.render_pass(mi, scene, integ, SEED + k, SPP).mean(-1))
    return ic.Passes(np.stack(out), time.process_time() - t0), build


def _projected_s(p: ic.Passes) -> float:
    """CPU seconds to a median per-pixel relative noise of TARGET_NOISE at PROJECT_PX^2 px."""
    rel_var = np.median(p.passes.var(0, ddof=1) / np.maximum(p.mean, 1e-300) ** 2)  # one pass
    passes_needed = rel_var / TARGET_NOISE**2
    return float(passes_needed * p.seconds / len(p.passes) * (PROJECT_PX / FILM) ** 2)


def bench_perturbation(args) -> dict:
    """Run the benchmark; print and return ``{"amplitude panels|no panels": row}``."""
    print(f"efficiency = 1 / (variance x CPU time) per pixel, median over pixels; inside, "
          f"{FILM} px, {PASSES} x {SPP} spp, seeds {SEED}..{SEED + PASSES - 1}")
    out = {}
    with tempfile.TemporaryDirectory(prefix="hazestudy-bench-") as tmp:
        for a, rows, cv in CASES:
            over = {"width": FILM, "height": FILM}
            if a is not None:
                over["noise_amplitude"] = a
            if rows is not None:
                over["target_rows"] = rows
            if cv is not None:
                over.update(_density_file(Path(tmp), cv))
            spec = resolve("inside", over)
            label = (f"{a}" if cv is None else f"file CV {cv:g}") + f" {'panels' if spec.targets else 'no panels'}"
            out[label] = _case(spec, label)
    return out


def _density_file(tmp: Path, cv: float) -> dict:
    """The scene settings of a periodic lognormal file of ``cv`` (unit mean) written to ``tmp``."""
    from analysis import fields

    period = FILE_PERIODS * FILE_ELL
    nz, ny, nx = FILE_CELLS
    data = fields.lognormal(FILE_CELLS, (100.0 / nz, period / ny, period / nx), cv, FILE_ELL, FILE_SEED)
    path = tmp / f"lognormal-{cv:g}.npy"
    np.save(path, data)
    print(f"  file CV {cv:g}: measured CV {fields.measured_cv(data):.2f}, max {data.max():.1f} x the mean, "
          f"ell {FILE_ELL:g} m, period {period:g} m", flush=True)
    return {"density_file": str(path), "density_period": f"{period:g},{period:g}"}


def _case(spec, label: str) -> dict:
    """One case: both engines, the row printed and returned."""
    haze = ic.render_spec(spec, "haze", PASSES, SPP, SEED)
    pert, build = _perturbation_passes(spec)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ic.efficiency(pert) / ic.efficiency(haze)
    r = r[np.isfinite(r) & (r > 0)]
    row = {"seconds": {"haze": haze.seconds, "perturbation": pert.seconds, "field_build": build},
           "efficiency_ratio": float(np.median(r)),
           "noise_median": {"haze": float(np.median(np.sqrt(haze.var) / haze.mean)),
                            "perturbation": float(np.median(np.sqrt(pert.var) / pert.mean))},
           "projected_s": {"haze": _projected_s(haze), "perturbation": _projected_s(pert)},
           "agreement": str(ic.compare(haze, pert))}
    s, n, pr = row["seconds"], row["noise_median"], row["projected_s"]
    print(f"{label}: perturbation/haze efficiency {row['efficiency_ratio']:.0f}x  "
          f"[haze {s['haze']:.1f} s, noise {n['haze']:.2%}; perturbation {s['perturbation']:.1f} s, "
          f"noise {n['perturbation']:.2%}; field build {s['field_build']:.1f} s]", flush=True)
    print(f"  to 1 % median noise at {PROJECT_PX}x{PROJECT_PX}: haze {pr['haze']:.0f} s, perturbation "
          f"{pr['perturbation']:.0f} s (+ {s['field_build']:.0f} s build)  |  {row['agreement']}", flush=True)
    return row
