"""The ``hazeslab`` plugin: property checks, the profile maths, and the majorant bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from plugins.haze_medium import (
    MAJORANT_SAFETY,
    PROFILE_NAMES,
    SOFT_TOP_CUT,
    SOFT_TOP_EDGE_SCALES,
    Noise,
    extinction_field,
    extinction_profile,
    optical_depth,
    slab_box,
)
from tolerances import QUADRATURE


SLABS = [
    dict(bottom=0.0, top=100.0, profile="uniform", scale_height=50.0, edge_width=5.0),
    dict(bottom=0.0, top=100.0, profile="exponential", scale_height=30.0, edge_width=5.0),
    dict(bottom=-3.0, top=40.0, profile="soft_top", scale_height=50.0, edge_width=8.0),
]


def _load(mi, **props):
    d = {"type": "hazeslab", "sigma_t": mi.ScalarColor3f(0.1, 0.2, 0.05), "albedo": 0.9}
    d.update(props)
    return mi.load_dict(d)


# --- Pure maths ---------------------------------------------------------------------
@pytest.mark.parametrize("slab", SLABS, ids=lambda s: s["profile"])
def test_optical_depth_matches_quadrature(slab):
    zmin, zmax = slab_box(slab["bottom"], slab["top"], 1.0, slab["profile"], slab["edge_width"])
    rng = np.random.default_rng(1)
    for z0, z1 in rng.uniform(zmin - 10.0, zmax + 10.0, size=(8, 2)):
        lo, hi = sorted((z0, z1))
        lo, hi = max(lo, zmin), min(hi, zmax)
        num = integrate.quad(lambda z: extinction_profile(z, 0.37, **slab), lo, hi, epsabs=0, epsrel=1e-12)[0] \
            if hi > lo else 0.0
        assert optical_depth(z0, z1, 0.37, **slab) == pytest.approx(num, rel=QUADRATURE, abs=1e-12)


@pytest.mark.parametrize("slab", SLABS, ids=lambda s: s["profile"])
def test_profile_is_one_at_bottom_and_non_increasing(slab):
    zmin, zmax = slab_box(slab["bottom"], slab["top"], 1.0, slab["profile"], slab["edge_width"])
    z = np.linspace(zmin, zmax, 2001)
    f = extinction_profile(z, 1.0, **slab)
    assert f[0] == pytest.approx(1.0, rel=QUADRATURE)
    assert np.all(np.diff(f) <= 0.0)
    assert np.all(extinction_profile([zmin - 1e-3, zmax + 1e-3], 1.0, **slab) == 0.0)


def test_profile_broadcasts_rgb_and_propagates_nan():
    sig = [0.1, 0.2, 0.3]
    out = extinction_profile(np.zeros((4, 5)), sig, profile="exponential")
    assert out.shape == (4, 5, 3)
    np.testing.assert_allclose(out[0, 0], sig, rtol=QUADRATURE)
    assert optical_depth(np.zeros(7), 100.0, sig).shape == (7, 3)
    assert extinction_profile(np.nan, 1.0, profile="uniform") == 0.0  # NaN is outside the box


def test_soft_top_cut_is_negligible():
    """Above slab_box's zmax the truncated optical depth is < SOFT_TOP_CUT x the edge's."""
    bottom, top, w = 0.0, 100.0, 5.0
    zmax = slab_box(bottom, top, 1.0, "soft_top", w)[1]
    s = w / SOFT_TOP_EDGE_SCALES
    f = lambda z: 1.0 / (1.0 + math.exp((z - top) / s))  # noqa: E731 - the untruncated edge
    cut = integrate.quad(f, zmax, zmax + 60 * s)[0]
    edge = integrate.quad(f, top - 10 * s, zmax)[0]
    assert cut / edge < SOFT_TOP_CUT
    assert f(zmax) == pytest.approx(SOFT_TOP_CUT, rel=1e-6)


def test_noise_is_bounded_and_seeded():
    n = Noise(20.0, 3)
    p = np.random.default_rng(0).uniform(-500, 500, size=(3, 100_000))
    v = n(np, *p)
    assert np.all(np.abs(v) <= 1.0)
    assert abs(v.mean()) < 5 * v.std() / math.sqrt(v.size) + 0.05
    np.testing.assert_array_equal(v, Noise(20.0, 3)(np, *p))
    assert not np.allclose(v, Noise(20.0, 4)(np, *p))


# --- Plugin properties --------------------------------------------------------------
@pytest.mark.parametrize(
    "props, name",
    [
        ({"albedo": 1.5}, "albedo"),
        ({"sigma_t": -1.0}, "sigma_t"),
        ({"top": -1.0}, "top"),
        ({"extent": 0.0}, "extent"),
        ({"profile": "gaussian"}, "profile"),
        ({"scale_height": 0.0}, "scale_height"),
        ({"edge_width": -2.0}, "edge_width"),
        ({"noise_amplitude": 1.0}, "noise_amplitude"),
        ({"noise_scale": 0.0}, "noise_scale"),
        ({"noise_seed": -1}, "noise_seed"),
        ({"majorant": "tight"}, "majorant"),
    ],
)
def test_bad_property_is_named(mi, props, name):
    with pytest.raises(Exception, match=name):
        _load(mi, **props)


def test_xml_contract_and_to_string(mi):
    xml = """<scene version="3.0.0">
      <medium type="hazeslab" id="haze_medium">
        <rgb name="sigma_t" value="0.1, 0.2, 0.3"/>
        <rgb name="albedo" value="0.99"/>
        <float name="bottom" value="0"/> <float name="top" value="100"/>
        <float name="extent" value="2000"/> <string name="profile" value="soft_top"/>
        <float name="scale_height" value="50"/> <float name="edge_width" value="5"/>
        <float name="noise_amplitude" value="0.2"/> <float name="noise_scale" value="20"/>
        <integer name="noise_seed" value="7"/>
        <phase type="hg"><float name="g" value="0.7"/></phase>
      </medium>
    </scene>"""
    scene = mi.load_string(xml)
    assert scene is not None
    med = mi.load_dict({"type": "hazeslab", "sigma_t": 0.5, "profile": "soft_top", "noise_seed": 7})
    text = str(med)
    for word in ("HazeSlab", "soft_top", "noise_seed = 7", "0.5"):
        assert word in text


# --- The majorant bounds the density along every segment --------------------------
def _random_rays(mi, rng, n, zmin, zmax, extent):
    o = np.stack([rng.uniform(-1.2 * extent, 1.2 * extent, n), rng.uniform(-1.2 * extent, 1.2 * extent, n),
                  rng.uniform(zmin - 0.3 * (zmax - zmin), zmax + 0.3 * (zmax - zmin), n)])
    d = rng.normal(size=(3, n))
    d[2, : n // 10] = 0.0  # exactly horizontal rays too
    d /= np.linalg.norm(d, axis=0)
    return mi.Ray3f(mi.Point3f(*o.astype(np.float32)), mi.Vector3f(*d.astype(np.float32)))


@pytest.mark.parametrize("noise", [0.0, 0.6])
@pytest.mark.parametrize("slab", SLABS, ids=lambda s: s["profile"])
def test_majorant_bounds_density_on_random_segments(mi, slab, noise):
    import drjit as dr

    extent = 50.0
    med = _load(mi, extent=extent, noise_amplitude=noise, noise_scale=7.0, **slab)
    zmin, zmax = slab_box(slab["bottom"], slab["top"], extent, slab["profile"], slab["edge_width"])
    rng = np.random.default_rng(11)
    n = 20_000
    ray = _random_rays(mi, rng, n, zmin, zmax, extent)
    hit, mint, maxt = med.intersect_aabb(ray)  # the call order of Medium::sample_interaction
    mei = dr.zeros(mi.MediumInteraction3f, n)
    mei.wi = -ray.d
    majorant = med.get_majorant(mei)
    t0 = dr.maximum(mint, 0.0)
    checked = 0
    for u in np.linspace(0.0, 1.0, 9):
        t = t0 + (maxt - t0) * mi.Float(u)
        mei.p = ray(t)
        sigma_s, sigma_n, sigma_t = med.get_scattering_coefficients(mei)
        ok = np.asarray(hit & (maxt > t0) & dr.isfinite(maxt))
        for c in range(3):
            st, mj, sn = (np.asarray(v[c]) for v in (sigma_t, majorant, sigma_n))
            assert np.all(st[ok] <= mj[ok]), f"majorant below sigma_t at {np.sum(st[ok] > mj[ok])} points"
            assert np.all(sn[ok] >= 0.0)
            np.testing.assert_allclose(sn[ok] + st[ok], mj[ok], rtol=1e-5)
        checked += int(ok.sum())
    assert checked > n  # many segments actually cross the box


def test_segment_majorant_is_tight_upward(mi):
    """Upward from z inside an exponential slab the majorant is the density at z (x (1+safety))."""
    import drjit as dr

    med = _load(mi, profile="exponential", scale_height=20.0, top=100.0, extent=50.0)
    z = np.linspace(1.0, 90.0, 16).astype(np.float32)
    ray = mi.Ray3f(mi.Point3f(0.0, 0.0, mi.Float(z)), mi.Vector3f(0.0, 0.0, 1.0))
    med.intersect_aabb(ray)
    maj = np.asarray(med.get_majorant(dr.zeros(mi.MediumInteraction3f, len(z)))[0])
    expected = 0.1 * np.exp(-z / 20.0) * (1 + MAJORANT_SAFETY)
    np.testing.assert_allclose(maj, expected, rtol=1e-5)


def test_plugin_density_matches_numpy_field(mi):
    """The float32 plugin field equals extinction_field (float64) at random points."""
    import drjit as dr

    props = dict(profile="soft_top", top=40.0, edge_width=6.0, extent=50.0, noise_amplitude=0.4,
                 noise_scale=9.0, noise_seed=5)
    med = _load(mi, **props)
    rng = np.random.default_rng(2)
    p = np.stack([rng.uniform(-50, 50, 5000), rng.uniform(-50, 50, 5000), rng.uniform(0, 55, 5000)])
    mei = dr.zeros(mi.MediumInteraction3f, p.shape[1])
    mei.p = mi.Point3f(*p.astype(np.float32))
    sigma_t = np.asarray(med.get_scattering_coefficients(mei)[2][1])
    ref = extinction_field(*p, 0.2, bottom=0.0, **props)
    np.testing.assert_allclose(sigma_t, ref, rtol=2e-4, atol=1e-6)


@pytest.mark.parametrize("profile", PROFILE_NAMES)
def test_slab_box(profile):
    zmin, zmax = slab_box(0.0, 100.0, 10.0, profile, 5.0)
    assert zmin == 0.0
    assert zmax == 100.0 if profile != "soft_top" else zmax > 100.0
    with pytest.raises(ValueError, match="top"):
        slab_box(10.0, 5.0, 10.0, profile)


# --- The Dr.Jit thread count and the bits of an image (docs/PHYSICS.md 8.11) ----------------
def _image(mi, scene, threads, spp, seed=7, project=True):
    """One pass at ``threads`` Dr.Jit threads: through the project's render path
    (``hazestudy.render._render_pass``, worker float mode) or Mitsuba's bare ``mi.render``."""
    from hazestudy.engines import pathtracer as R
    from hazestudy.infra.mitsuba_env import drjit

    dr = drjit()
    before = dr.thread_count()
    dr.set_thread_count(threads)
    try:
        if project:
            return R._render_pass(mi, scene, seed, spp)
        return np.array(mi.render(scene, seed=seed, spp=spp), dtype=np.float64)[..., :3]
    finally:
        dr.set_thread_count(before)


def test_volpath_gives_the_same_bits_at_any_thread_count_in_the_worker_float_mode(mi):
    """The cause: Dr.Jit's worker threads flush denormals (FTZ, DAZ), the calling thread, which
    runs the kernel at 1 thread, does not; volpath + hazeslab then gives another realisation
    at 1 thread than at 2 (bare mi.render). The render path sets the workers' mode on the
    calling thread: 1, 2 and 3 threads give the same bits, and 2 threads keep theirs."""
    from hazestudy.scenes import resolve

    for w, h in ((8, 8), (16, 16), (33, 17)):
        scene = resolve("inside", {"width": w, "height": h, "noise_amplitude": 0.5}).load("volpath", spp=4)
        bare = {t: _image(mi, scene, t, 4, project=False) for t in (1, 2)}
        assert np.mean(np.any(bare[1] != bare[2], axis=-1)) > 0.9, (w, h)  # another realisation
        ours = {t: _image(mi, scene, t, 4) for t in (1, 2, 3)}
        for t in (2, 3):
            assert np.array_equal(ours[1], ours[t]), (w, h, t)
        assert np.array_equal(ours[2], bare[2]), (w, h)


def test_the_thread_count_still_changes_the_last_bits_of_a_pixel_sum(mi):
    """Why the thread count stays in every render's digest: when Dr.Jit's blocks split one
    pixel's samples between threads, the pixel is a sum of per-thread float32 sums, whose
    split can follow the threads' scheduling. haze at 8 x 8 x 64 spp: 3 threads do not give the
    1-thread bits; 2 threads gave them in every run tried at 8 x 8 x 64 and 16 x 16 x 4, but at
    33 x 17 x 5 once not, on a loaded machine (docs/PHYSICS.md 8.11): rounding only, never
    another realisation."""
    from hazestudy.scenes import resolve

    for w, h, spp in ((8, 8, 64), (16, 16, 4), (33, 17, 5)):
        haze = resolve("inside", {"width": w, "height": h, "noise_amplitude": 0.5}).load("haze", spp=spp)
        one = _image(mi, haze, 1, spp)
        np.testing.assert_allclose(_image(mi, haze, 2, spp), one, rtol=1e-5, err_msg=str((w, h, spp)))
        if spp == 64:
            three = _image(mi, haze, 3, spp)
            assert not np.array_equal(one, three)
            np.testing.assert_allclose(three, one, rtol=1e-5)  # rounding, not another realisation


def test_the_render_digest_names_the_thread_count_for_both_integrators():
    from hazestudy.engines import pathtracer as R
    from hazestudy.scenes import INTEGRATORS, resolve

    spec = resolve("inside", {"width": 8, "height": 8})
    for integrator in INTEGRATORS:
        digests = {spec.digest(R.render_settings(4, 2, 0, t, integrator)) for t in (1, 2, 3)}
        assert len(digests) == 3, integrator


def test_the_worker_float_mode_flushes_denormals_and_is_restored():
    from hazestudy.infra.floatmode import _libm, worker_float_mode

    if _libm() is None:
        pytest.skip("x86-64 Linux only")
    tiny = np.float32(1e-30) * np.float32(1e-10)
    with worker_float_mode():
        assert np.float32(1e-30) * np.float32(1e-10) == 0.0
    assert np.float32(1e-30) * np.float32(1e-10) == tiny != 0.0
