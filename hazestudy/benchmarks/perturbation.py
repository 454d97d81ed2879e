"""``hazestudy bench perturbation``: efficiency of the perturbation engine (``L0_d + dL``,
:mod:`hazestudy.engines.perturbation`) against the ``haze`` integrator on ``inside``:
without panels, patchy haze of amplitude 0.1 and 0.3, and with its panels (the default
target rows) at amplitude 0.3 (:data:`CASES`).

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

import time

import numpy as np

from hazestudy.checks import integrator_check as ic
from hazestudy.scenes import resolve

#: Cases benchmarked: (noise amplitude [1], target rows: 0 none, None the scene's default).
CASES = ((0.1, 0), (0.3, 0), (0.3, None))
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
    for a, rows in CASES:
        over = {"width": FILM, "height": FILM, "noise_amplitude": a}
        if rows is not None:
            over["target_rows"] = rows
        spec = resolve("inside", over)
        label = f"{a} {'panels' if spec.targets else 'no panels'}"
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
        out[label] = row
        s, n, pr = row["seconds"], row["noise_median"], row["projected_s"]
        print(f"amplitude {label}: perturbation/haze efficiency {row['efficiency_ratio']:.0f}x  "
              f"[haze {s['haze']:.1f} s, noise {n['haze']:.2%}; perturbation {s['perturbation']:.1f} s, "
              f"noise {n['perturbation']:.2%}; field build {s['field_build']:.1f} s]", flush=True)
        print(f"  to 1 % median noise at {PROJECT_PX}x{PROJECT_PX}: haze {pr['haze']:.0f} s, perturbation "
              f"{pr['perturbation']:.0f} s (+ {s['field_build']:.0f} s build)  |  {row['agreement']}", flush=True)
    return out
