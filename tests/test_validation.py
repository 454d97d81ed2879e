"""Physical validation of renders with the ``hazeslab`` medium (volpath, CPU).

Every Monte Carlo check is a z-test against an independent reference:
Beer-Lambert ``exp(-tau)`` with the analytic optical depth, adding-doubling slab
R and T (iadpython, computed here), and Mitsuba's built-in ``heterogeneous`` medium
on a grid of the same profile. Seeds are fixed and printed with the results.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from analysis import constants as C
from plugins.haze_medium import extinction_field, optical_depth
from tolerances import Z_MAX

#: Per-pixel test: |z| < PIXEL_Z in at least PIXEL_PASS of the pixels.
PIXEL_Z = 3.0
PIXEL_PASS = 0.97


@pytest.fixture(scope="module")
def S(mi):
    from hazestudy.checks import slabscenes

    return slabscenes


def _transmission(mi, S, medium, bottom, top, extent, zenith, spp, seed, **kw):
    scene = mi.load_dict(S.transmission_scene(medium, bottom, top, extent, zenith, spp, **kw))
    img = np.asarray(mi.render(scene, seed=seed), dtype=np.float64)[..., 0]
    # Pixels are independent estimates; their spread gives the standard error.
    return img.mean(), img.std(ddof=1) / math.sqrt(img.size)


# --- Beer-Lambert -------------------------------------------------------------------
@pytest.mark.parametrize("looking_up", [False, True], ids=["down", "up"])
@pytest.mark.parametrize("majorant", ["segment", "global"])
@pytest.mark.parametrize("profile", ["uniform", "exponential", "soft_top"])
def test_beer_lambert_direct_transmission(mi, S, profile, majorant, looking_up):
    """Albedo 0: every pixel is exp(-tau_v / cos(zenith)) (paper eq. 2), tau_v analytic.

    Looking up, the segment majorant follows the profile (null collisions restart the
    segment higher up); looking down it equals the global one.
    """
    slab = dict(bottom=0.0, top=10.0, profile=profile, scale_height=4.0, edge_width=3.0)
    sigma, zenith, seed = 0.15, 40.0, 7
    med = S.haze_medium(sigma, 0.0, 0.0, extent=50.0, majorant=majorant, **slab)
    mean, se = _transmission(mi, S, med, 0.0, 10.0, 50.0, zenith, 2048, seed, profile=profile,
                             edge_width=slab["edge_width"], looking_up=looking_up)
    tau = optical_depth(-1.0, 1e3, sigma, **slab) / math.cos(math.radians(zenith))
    z = (mean - math.exp(-tau)) / se
    print(f"{profile}/{majorant}/{'up' if looking_up else 'down'}: T {mean:.5f} +- {se:.5f}, "
          f"exp(-tau) {math.exp(-tau):.5f}, z {z:.2f}, seed {seed}")
    assert abs(z) < Z_MAX


def test_beer_lambert_with_noise(mi, S):
    """With 3-D noise the reference is a quadrature of extinction_field along the rays."""
    slab = dict(bottom=0.0, top=10.0, profile="exponential", scale_height=6.0, edge_width=3.0)
    noise = dict(noise_amplitude=0.7, noise_scale=6.0, noise_seed=3)
    sigma, zenith, seed, extent = 0.2, 30.0, 11, 50.0
    med = S.haze_medium(sigma, 0.0, 0.0, extent=extent, **slab, **noise)
    mean, se = _transmission(mi, S, med, 0.0, 10.0, extent, zenith, 2048, seed, profile="exponential")
    # The orthographic rays are parallel and sweep a 0.1 m patch around the centre column.
    th = math.radians(zenith)
    d = np.array([math.sin(th), 0.0, -math.cos(th)])
    centre = np.array([0.0, 0.0, 5.0])
    u = np.linspace(-0.05, 0.05, 5)
    s = np.linspace(-5.0 / math.cos(th), 5.0 / math.cos(th), 4001)
    trans = []
    for ox in u:
        for oy in u:
            p = centre[:, None] + np.array([ox * math.cos(th), oy, ox * math.sin(th)])[:, None] + d[:, None] * s
            f = extinction_field(*p, sigma, extent=extent, **slab, **noise)
            trans.append(math.exp(-np.trapezoid(f, s)))
    ref = float(np.mean(trans))
    z = (mean - ref) / se
    print(f"noise: T {mean:.5f} +- {se:.5f}, ref {ref:.5f} (spread over patch {np.ptp(trans):.1e}), z {z:.2f}")
    assert abs(z) < Z_MAX


# --- Float32 ray-restart offset ------------------------------------------------------
def test_ray_restart_offset_negligible_near_origin_and_visible_far(mi, S):
    """At each entry into the box (1 + |p|) * RAY_EPSILON_REL of medium is skipped.

    Near the origin (our scenes: layer and cameras within ~100 m, mean free path
    10 m) the bias must be below 1 % (a tenth of the references' per-pixel noise); 3 km off-centre the same set-up must show the
    predicted brightening, which proves the test can see the effect.
    """
    sigma, zenith, top, extent = 0.1, 40.0, 10.0, 5000.0
    cos = math.cos(math.radians(zenith))
    expected = math.exp(-sigma * top / cos)
    out = {}
    for x0, seed in ((0.0, 21), (3000.0, 22)):
        med = S.haze_medium(sigma, 0.0, 0.0, bottom=0.0, top=top, extent=extent)
        out[x0] = _transmission(mi, S, med, 0.0, top, extent, zenith, 16384, seed, origin=(x0, 0.0))
        mean, se = out[x0]
        skip = (1.0 + x0 + 0.5 * top * math.tan(math.radians(zenith))) * C.RAY_EPSILON_REL
        predicted = expected * math.exp(sigma * skip / cos)
        print(f"x0={x0:g} m: T {mean:.5f} +- {se:.5f}, exp(-tau) {expected:.5f}, with offset {predicted:.5f}, "
              f"relative bias {(mean - expected) / expected:+.4f}")
        assert abs(mean - predicted) / se < Z_MAX
    near_mean, near_se = out[0.0]
    assert abs(near_mean - expected) + Z_MAX * near_se < 1e-2 * expected
    far_mean, far_se = out[3000.0]
    assert (far_mean - expected) / far_se > 2 * Z_MAX


# --- Slab reflectance and transmittance vs adding-doubling ---------------------------
RT_CASES = [
    pytest.param(a, b, g, marks=[pytest.mark.slow] if b > 1 else [], id=f"a{a}-b{b}-g{g}")
    for a in (0.9, 0.99) for b in (1.0, 10.0) for g in (0.0, 0.85)
]


@pytest.mark.parametrize("albedo, b, g", RT_CASES)
def test_slab_rt_matches_adding_doubling(S, albedo, b, g):
    from hazestudy.checks import adding_doubling as V

    # Thin forward-scattering slabs have heavy-tailed T estimates: more (cheap) seeds there.
    seeds = range(100, 106) if b > 1 else range(100, 112)
    for row in V.compare(albedo, b, g, spp=8192, seeds=seeds):
        print(f"a={albedo} b={b} g={g} {row['quantity']}: {row['mitsuba']:.4f} +- {row['se']:.4f}, "
              f"adding-doubling {row['reference']:.4f} (tolerance {row['tolerance']:.4f}), seeds {row['seeds']}")
        assert row["pass"]


def test_adding_doubling_reference_itself():
    """Sanity check of the iadpython call: albedo 0 gives Beer-Lambert, energy is conserved at albedo 1."""
    from hazestudy.checks.adding_doubling import adding_doubling_rt

    r, t = adding_doubling_rt(0.0, 1.0, 0.0)
    assert r == pytest.approx(0.0, abs=1e-9) and t == pytest.approx(math.exp(-1.0), rel=1e-5)
    r, t = adding_doubling_rt(1.0, 4.0, 0.5)
    assert r + t == pytest.approx(1.0, rel=1e-6)


# --- Plugin vs Mitsuba's grid medium --------------------------------------------------
@pytest.mark.parametrize("eye", [(0.0, 0.0, 14.0), (0.0, 0.0, 4.0)], ids=["eye_above", "eye_inside"])
def test_plugin_matches_grid_medium_per_pixel(mi, S, eye):
    """Exponential layer, eye above or inside: per-pixel z-test of plugin vs heterogeneous+gridvolume."""
    box = dict(bottom=0.0, top=10.0, extent=50.0, profile="exponential")
    slab = dict(scale_height=5.0)
    sigma, albedo, g, passes, spp = 0.3, 0.99, 0.7, 8, 32
    plugin = S.haze_medium(sigma, albedo, g, bottom=0.0, top=10.0, extent=50.0, profile="exponential", **slab)
    # 256 cells over 10 m: linear interpolation of exp(-z/5) is off by < (dz/H)^2/8 = 1e-5.
    grid, _ = S.grid_medium(sigma, albedo, g, 0.0, 10.0, 50.0, "exponential", nz=256, **slab)
    view = dict(eye=eye, target=(0.0, 30.0, 0.0) if eye[2] > 10.0 else (0.0, 30.0, 6.0))
    a = S.render_passes(mi.load_dict(S.haze_view_scene(plugin, box, spp, **view)), passes, spp, base_seed=1000)
    b = S.render_passes(mi.load_dict(S.haze_view_scene(grid, box, spp, **view)), passes, spp, base_seed=2000)
    diff = (a["mean"] - b["mean"])[..., 0]
    var = (a["var"] + b["var"])[..., 0]
    noisy = var > 0
    # Pixels seeing only the sky are deterministic and must agree exactly.
    assert np.all(diff[~noisy] == 0.0)
    z = diff[noisy] / np.sqrt(var[noisy])
    frac = float(np.mean(np.abs(z) < PIXEL_Z))
    mean_z = float(z.mean())
    print(f"plugin vs grid, eye {eye}: {noisy.sum()} noisy pixels, |z|<{PIXEL_Z} in {frac:.3f}, mean z {mean_z:+.3f}, "
          f"seeds {a['seeds']} / {b['seeds']}")
    ok = frac >= PIXEL_PASS and abs(mean_z) < Z_MAX * z.std(ddof=1) / math.sqrt(z.size)
    if not ok:
        from analysis.exr import write_exr

        out = Path(tempfile.mkdtemp(prefix="hazestudy-grid-vs-plugin-"))
        for name, r in (("plugin", a), ("grid", b)):
            write_exr(out / f"{name}.exr", {"": r["mean"], "var": r["var"]}, {"seeds": r["seeds"]})
        print(f"images written to {out}")
    assert ok


def test_underestimated_majorant_is_detected(mi, S):
    """Negative control: shrinking the plugin's majorant by 30 % must fail the Beer-Lambert test."""
    slab = dict(bottom=0.0, top=10.0, profile="exponential", scale_height=4.0)
    sigma, zenith, seed = 0.15, 40.0, 7
    med = S.haze_medium(sigma, 0.0, 0.0, extent=50.0, **slab)
    scene = mi.load_dict(S.transmission_scene(med, 0.0, 10.0, 50.0, zenith, 2048, looking_up=True))
    haze = next(s.interior_medium() for s in scene.shapes() if s.interior_medium() is not None)
    haze.bound = 0.7  # the plugin reads it when volpath is traced
    img = np.asarray(mi.render(scene, seed=seed), dtype=np.float64)[..., 0]
    mean, se = img.mean(), img.std(ddof=1) / math.sqrt(img.size)
    tau = optical_depth(-1.0, 1e3, sigma, **slab) / math.cos(math.radians(zenith))
    z = (mean - math.exp(-tau)) / se
    print(f"majorant x0.7: T {mean:.5f} +- {se:.5f} vs exp(-tau) {math.exp(-tau):.5f}, z {z:.1f}")
    assert abs(z) > 2 * Z_MAX


def test_adding_doubling_cases_draw_disjoint_seeds_and_no_absolute_allowance():
    """Each case its own seeds (R and T apart too), so the rows are independent and the
    pooled bias test is valid; the tolerance is the reference's quadrature error alone."""
    from hazestudy.checks import adding_doubling as V

    cases = [(0.9, 1.0, 0.0), (0.99, 1.0, 0.0)]
    out = V.validate(64, [5, 6], cases=cases)
    seen = []
    for row in out["rows"][::2]:  # one row per case carries its (R) seeds; T uses seeds + len(seeds)
        s = row["seeds"]
        seen += s + [x + len(s) for x in s]
    assert len(seen) == len(set(seen)) == 8
    for row in out["rows"]:
        ref = V.adding_doubling_rt(row["albedo"], row["b"], row["g"])
        check = V.adding_doubling_rt(row["albedo"], row["b"], row["g"], V.IAD_QUAD_PTS_CHECK)
        i = ("R", "T").index(row["quantity"])
        assert row["tolerance"] == pytest.approx(abs(ref[i] - check[i]), abs=1e-15)
    assert set(out["pooled"]) == {"R", "T"} and all(p["n"] == 2 for p in out["pooled"].values())


def test_pooled_bias_test_flags_a_shared_shift():
    from hazestudy.checks import adding_doubling as V

    rows = [{"quantity": "T", "z": -1.2} for _ in range(8)] + [{"quantity": "R", "z": z} for z in (1, -1, 0.5, -0.5)]
    pool = V.pooled(rows)
    assert not pool["T"]["pass"] and pool["T"]["negative"] == 8  # -1.2 * sqrt(8) = -3.4
    assert pool["R"]["pass"] and pool["R"]["z_pooled"] == 0
