"""The report's 3-D check (:mod:`hazestudy.checks.suite3d`, numbers ``grid3d``): its tables
beside the adding-doubling comparison (section 1) and its sentence at a glance; every
figure read from the numbers."""

from __future__ import annotations

from analysis import report as R
from analysis.agreement import AGREE, DISAGREE

#: The flux balance's engines in words.
FLUX_ENGINES = {"haze": "haze on hazeslab", "cpp": "volpath on the C++ grid"}

def flux_sum(v: float) -> str:
    """A flux balance's R + T + S with four decimals (the report's three significant digits
    would print 0.9995 as 1, as if exact)."""
    return f"{v:.4f}"


def _band(r: dict) -> str:
    lo, hi = r.get("chi2_band") or (None, None)
    return f"{R.fmt(lo)} – {R.fmt(hi)}"


def _where(r: dict) -> str:
    return f"{r['kind']} / {r['case']}"


def grid3d_html(g: dict) -> str:
    """The 3-D check (:mod:`hazestudy.checks.suite3d`): agreement per kind x case, the
    perturbations' outcomes, the grid's sampling error, the flux balance; nothing if the
    study has none."""
    if not g:
        return ""
    rows, power, flux, st = g.get("rows") or [], g.get("power") or [], g.get("flux") or {}, g.get("settings") or {}
    body = ("<h3>3-D haze against Mitsuba's C++ grid medium</h3><p>The <code>haze</code> integrator on "
            "<code>hazeslab</code> against <code>volpath</code> on Mitsuba's own <code>heterogeneous</code> medium "
            "holding a <code>gridvolume</code> of the same 3-D field, per pixel, on each scene kind's own file (same "
            "camera, sun, sky, ground, targets): procedural noise sampled on a grid, and density fields from "
            "<code>.npy</code> files (a step, a smooth random field, a periodic one) that the C++ grid holds "
            "exactly. Each side is " + f"{R.fmt(st.get('passes'))} passes of {R.fmt(st.get('spp'))} samples; the "
            "test is the study's one agreement test (χ² ratio R of the per-pixel z-scores within its band, and the "
            "mean relative difference within its limit in standard errors); seconds are process CPU seconds "
            "(hazestudy/checks/grid3d.py, docs/PHYSICS.md 8.13).</p>")
    body += R.table(["kind", "case", "R = χ²/dof ÷ ν/(ν−2)", "± s.e.", "accepted R", "haze / C++ − 1", "± s.e.",
                     "accepted |·| / s.e.", "pixels", "passes", "haze [s]", "C++ [s]", "verdict"],
                    [[r["kind"], r["case"], r.get("chi2_dof"), r.get("chi2_se"), _band(r), r.get("mean_rel_diff"),
                      r.get("mean_rel_diff_se"), r.get("bias_limit"), r.get("pixels"), r.get("passes"),
                      (r.get("seconds") or {}).get("haze"), (r.get("seconds") or {}).get("cpp"), r["verdict"]]
                     for r in rows], classes=["good" if r["verdict"] == AGREE else "bad" for r in rows], left=2)
    shares = [(r, r["resolution_shares"]) for r in rows if r.get("resolution_shares")]
    if shares:
        worst_bias = max(shares, key=lambda x: x[1]["bias"])
        worst_chi2 = max(shares, key=lambda x: x[1]["chi2"])
        spacing = sorted({R.fmt(v) for r, _ in shares for v in r["sampling_error"]["spacing_m"]})
        body += (f"<p>The grid's sampling error (procedural cases, cells of {' / '.join(spacing)} m; "
                 "grid3d.sampling_error, random chords one mean free path long): its mean optical-depth error is at "
                 f"most {R.fmt(worst_bias[1]['bias'])} of the smallest bias the test rejects "
                 f"({R.esc(_where(worst_bias[0]))}: {R.fmt(worst_bias[0]['sampling_error']['tau_rel_mean'])} against "
                 f"{R.fmt(worst_bias[0]['bias_limit'])} × {R.fmt(worst_bias[0]['mean_rel_diff_se'])}), and the χ² "
                 f"excess its rms could cause at most {R.fmt(worst_chi2[1]['chi2'])} standard errors of R "
                 f"({R.esc(_where(worst_chi2[0]))}). The file cases' grids hold the files' own values: no sampling "
                 "error.</p>")
    if power:
        kinds = sorted({r["kind"] for r in power})
        body += (f"<p>Power: one input of one side scaled by {R.fmt(g.get('perturbation_factor'))} (the C++ grid's "
                 "density, which its tracker samples; the C++ scene's sun; the haze side's albedo), on "
                 f"{R.esc(', '.join(kinds))}, the other side's render reused; each should disagree. Where the image "
                 "barely depends on the density (a thick, nearly conservative layer: docs/PHYSICS.md 8.13) the "
                 "density's scaling can stay below what the test resolves.</p>"
                 + R.table(["perturbation", "scaled", "kind", "case", "haze / C++ − 1", "± s.e.", "R", "verdict"],
                           [[r["perturb"], R.esc((g.get("perturbations") or {}).get(r["perturb"], "")), r["kind"],
                             r["case"], r.get("mean_rel_diff"), r.get("mean_rel_diff_se"), r.get("chi2_dof"),
                             r["verdict"]] for r in power],
                           classes=["good" if r["verdict"] == DISAGREE else "bad" for r in power], left=4))
    if flux:
        fs = st.get("flux") or {}
        control = f"haze, albedo {R.fmt((flux.get('control') or {}).get('albedo'))} (control)"
        names = {**FLUX_ENGINES, "control": control}
        body += ("<p>Flux balance: a conservative patchy slab (hazestudy/checks/flux3d.py) under a zenith sun, no "
                 "ground; what leaves through each face of the medium box over what the sun puts in: R the top "
                 "face's irradiance meter, T the bottom meter (diffuse) plus the direct beam in closed form (the mean "
                 "of exp(−τ) over the bottom face's columns: meters never see the delta sun), S the four side "
                 f"meters; {R.fmt(fs.get('passes'))} passes of {R.fmt(fs.get('spp'))} samples a meter, errors of the "
                 f"meters in quadrature. It closes when |sum − 1| &lt; {R.fmt(g.get('flux_z_max'))} s.e.; the "
                 "absorbing control must not.</p>"
                 + R.table(["engine", "R", "± s.e.", "T", "of it direct", "± s.e.", "S", "± s.e.", "R + T + S",
                            "± s.e.", "z", "closes"],
                           [[names.get(k, k), b["R"], b["R_se"], b["T"], b["T_direct"], b["T_se"], b["S"], b["S_se"],
                             flux_sum(b['sum']), b["sum_se"], b["z"], "yes" if b["closes"] else "no"]
                            for k, b in flux.items()],
                           classes=["good" if b["closes"] != (k == "control") else "bad" for k, b in flux.items()],
                           left=1))
    body += f"<p>{grid3d_sentence(g)}</p>"
    return body


def _missed(r: dict, rows: list) -> str:
    """An undetected perturbation: haze / C++ - 1 under it, beside the unperturbed pair's."""
    base = next((b for b in rows if b["kind"] == r["kind"] and b["case"] == r["case"]), None)
    text = (f"{r['perturb']} on {R.esc(_where(r))}: haze / C++ − 1 = {R.fmt(r['mean_rel_diff'])} ± "
            f"{R.fmt(r['mean_rel_diff_se'])} under it")
    return text + (f", {R.fmt(base['mean_rel_diff'])} unperturbed" if base else "")


def grid3d_sentence(g: dict) -> str:
    """What the 3-D check shows, in one sentence from its numbers."""
    rows, power, flux = g.get("rows") or [], g.get("power") or [], g.get("flux") or {}
    ok = sum(r["verdict"] == AGREE for r in rows)
    text = (f"{ok} of {len(rows)} kind × case comparisons of the 3-D haze agree per pixel with Mitsuba's C++ grid "
            f"medium")
    bad = [_where(r) for r in rows if r["verdict"] != AGREE]
    text += f" (not: {R.esc(', '.join(bad))})" if bad else ""
    if power:
        missed = [r for r in power if r["verdict"] != DISAGREE]
        text += (f"; {len(power) - len(missed)} of {len(power)} perturbations are detected"
                 + (" (not detected: " + "; ".join(_missed(r, rows) for r in missed)
                    + "; docs/PHYSICS.md 8.13: there the image barely depends on the density)" if missed else ""))
    if flux:
        text += "; the flux balance " + ", ".join(
            f"{'closes' if b['closes'] else 'does NOT close'} with {FLUX_ENGINES.get(k, k)} "
            f"({flux_sum(b['sum'])} ± {R.fmt(b['sum_se'])})" for k, b in flux.items() if k != "control")
        if "control" in flux:
            c = flux["control"]
            outcome = "stays closed (the check cannot fail)" if c["closes"] else "breaks"
            text += f", and with albedo {R.fmt(c['albedo'])} it {outcome} ({flux_sum(c['sum'])} ± {R.fmt(c['sum_se'])})"
    return text + "."
