"""The 3-D checks as a study runs them (the preset's ``grid3d`` block): per pixel, the
``haze`` integrator on ``hazeslab`` against ``volpath`` on Mitsuba's C++ grid medium for
every kind x case asked (:func:`hazestudy.checks.grid3d.run_cases`), the test's power under
each perturbation on the kinds and cases asked, the grid's sampling error of each
procedural case set against what its own test resolves, and the flux balance of a
conservative patchy slab with both engines (:mod:`hazestudy.checks.flux3d`), with its
absorbing control if asked.

What the grid's sampling error is compared with (:func:`resolution_shares`, the
criterion tests/test_grid3d.py asserts below a tenth): the chords' mean optical-depth error
(a bias) as a share of the smallest bias the bias test would reject, ``bias_limit x
mean_rel_diff_se``; and the chi^2 excess its rms could cause, ``tau_rel_rms^2 / (median
per-pixel relative variance)``, in standard errors of the chi^2 ratio. A file case's C++
grid holds the file's own values with ``hazeslab``'s lookup, so it has no sampling error
to measure.

Seeds: the ``haze`` side's passes ``seed + k``, the C++ side's ``seed + grid3d.CPP_SEED_OFFSET
+ k`` (the same for every kind and case: they are different scenes), the flux meters'
``seed + FLUX_SEED_OFFSET + ...`` (:func:`hazestudy.checks.flux3d.tally`).
"""

from __future__ import annotations

from analysis.agreement import AGREE, DISAGREE
from hazestudy.checks import flux3d, grid3d

#: The flux meters' seeds start this far above the haze side's [1].
FLUX_SEED_OFFSET = 2000
#: The flux balance closes when ``|sum - 1| < FLUX_Z_MAX`` standard errors, and the
#: absorbing control must fall below ``1 - FLUX_Z_MAX`` of them (two-sided p ~ 6e-5) [1].
FLUX_Z_MAX = 4.0
#: Every case :func:`grid3d.run_cases` knows, in its order.
CASES = tuple(grid3d.NOISE_CASES) + tuple(grid3d.FILE_CASES)


def resolution_shares(sampling: dict, res: dict) -> dict:
    """The grid's sampling error (:func:`grid3d.sampling_error`) against what the test of
    ``res`` (:func:`grid3d.result`) resolves: ``bias`` = |mean optical-depth error| over
    ``bias_limit x mean_rel_diff_se``, ``chi2`` = ``tau_rel_rms^2 / pixel_rel_var_median``
    over ``chi2_se`` [1]."""
    return {"bias": abs(sampling["tau_rel_mean"]) / (res["bias_limit"] * res["mean_rel_diff_se"]),
            "chi2": sampling["tau_rel_rms"] ** 2 / res["pixel_rel_var_median"] / res["chi2_se"]}


def _line(res: dict) -> str:
    lo, hi = res["chi2_band"]
    return (f"{res['verdict']} (R {res['chi2_dof']:.3f}, accepted {lo:.3f}-{hi:.3f}; haze / C++ - 1 = "
            f"{res['mean_rel_diff']:+.2%} +- {res['mean_rel_diff_se']:.2%}); haze {res['seconds']['haze']:.0f} s, "
            f"C++ {res['seconds']['cpp']:.0f} s")


def flux_balance(flux: dict, seed: int, progress=None) -> dict:
    """The flux balance with both engines at ``flux`` ``spp`` x ``passes`` a meter (and the
    ``haze`` engine at ``control_albedo``, if given); each with ``closes``."""
    out = {}
    runs = [("haze", "haze", 1.0), ("cpp", "cpp", 1.0)]
    if flux.get("control_albedo") is not None:
        runs.append(("control", "haze", float(flux["control_albedo"])))
    for name, engine, albedo in runs:
        b = flux3d.check(engine, spp=int(flux["spp"]), passes=int(flux["passes"]), seed=seed, albedo=albedo)
        b["closes"] = bool(abs(b["z"]) < FLUX_Z_MAX)
        out[name] = b
        if progress:
            progress(f"flux balance, {engine} (albedo {albedo:g}): R {b['R']:.4f} + T {b['T']:.4f} + S {b['S']:.4f} = "
                     f"{b['sum']:.4f} +- {b['sum_se']:.4f} (z {b['z']:+.1f}); {b['seconds']:.0f} s")
    return out


def validate(settings: dict, seed: int, progress=None) -> dict:
    """Every ``settings["kinds"]`` x ``settings["cases"]`` at ``spp`` x ``passes`` (film
    ``film`` or grid3d's own per kind), each perturbation of ``perturbations`` on
    ``perturb_kinds`` x ``perturb_cases`` (default: all asked), and the flux balance if
    ``settings["flux"]``; ``progress`` gets one line a case. Returns ``rows`` (the
    unperturbed comparisons, procedural ones with their ``sampling_error`` and
    ``resolution_shares``), ``power`` (the perturbed ones), ``flux``, and the verdicts in
    all (``all_agree``, ``all_power``, ``flux_ok``)."""
    kinds, cases = list(settings["kinds"]), list(settings["cases"])
    perts = list(settings.get("perturbations") or [])
    pk, pc = set(settings.get("perturb_kinds") or kinds), set(settings.get("perturb_cases") or cases)
    spp, passes, film = int(settings["spp"]), int(settings["passes"]), settings.get("film")
    rows, power = [], []
    todo = [(k, c) for k in kinds for c in cases]
    for i, (kind, case) in enumerate(todo, 1):
        asked = perts if kind in pk and case in pc else []
        out = grid3d.run_cases(kinds=(kind,), cases=(case,), film=film, spp=spp, passes=passes, seed=seed,
                               file_fields=case in grid3d.FILE_CASES or None, perturbations=asked, sampling=True)
        base, perturbed = out[0], out[1:]
        if base.get("sampling_error"):
            base["resolution_shares"] = resolution_shares(base["sampling_error"], base)
        rows.append(base)
        power += perturbed
        if progress:
            progress(f"[{i}/{len(todo)}] {kind} / {case}: {_line(base)}"
                     + ("; power: " + ", ".join(f"{r['perturb']} {r['verdict']}" for r in perturbed) if perturbed
                        else ""))
    flux = flux_balance(settings["flux"], seed + FLUX_SEED_OFFSET, progress) if settings.get("flux") else {}
    return {"settings": settings, "seeds": {"haze": seed, "cpp": seed + grid3d.CPP_SEED_OFFSET,
                                            "flux": seed + FLUX_SEED_OFFSET if flux else None},
            "rows": rows, "power": power, "flux": flux,
            "perturbation_factor": grid3d.PERTURBATION, "perturbations": dict(grid3d.PERTURBATIONS),
            "all_agree": all(r["verdict"] == AGREE for r in rows),
            "all_power": all(r["verdict"] == DISAGREE for r in power),
            "flux_ok": all(b["closes"] != (name == "control") for name, b in flux.items()),
            "flux_z_max": FLUX_Z_MAX}
