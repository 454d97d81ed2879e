"""The ``haze`` integrator: its closed-form free flights, its tracking of patchy haze, and
per-pixel agreement with ``volpath`` + ``hazeslab`` and with the discrete-ordinates engine.

Agreement (:func:`hazestudy.checks.integrator_check.compare`, i.e. the study's one test
:func:`analysis.agreement.compare` at its stated significance): per-pixel ``z`` from
per-pass variances, ``chi^2/dof`` over its Student-t expectation and the mean relative
difference, each within its derived acceptance. Renders are small and seeded.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from hazestudy.checks import integrator_check as ic
from hazestudy.scenes import SceneError, resolve
from plugins import slab_optics as so
from plugins.haze_medium import SlabParams, extinction_field, extinction_profile, optical_depth, slab_box
from tolerances import ks_bound

#: Film of the agreement renders [pixels] (the probe: rows per depth), samples per pass,
#: passes, base seed.
FILM, PROBE_ROWS, SPP, PASSES, SEED = 16, 2, 64, 8, 11
#: Extinction [1/m] of the unit-level tests (mean free path 10 m, the study's default).
SIGMA = 0.1
#: Samples of the free-flight CDF tests, and their Kolmogorov-Smirnov bound at the
#: suite's significance ALPHA [1].
FLIGHTS = 40000
KS_BOUND = ks_bound(FLIGHTS)
SLABS = [SlabParams(profile="uniform"), SlabParams(profile="exponential", scale_height=30.0),
         SlabParams(profile="soft_top", edge_width=8.0)]
#: Rays (start height [m], direction z) of the unit-level tests: up, down, slanted, ~flat.
RAYS = [(20.0, 1.0), (99.0, -1.0), (60.0, 0.45), (30.0, -0.2), (97.0, 1e-4), (50.0, -3e-6)]


def _box_length(p, z0, dz):
    """Length [m] of the ray inside the box's vertical extent, capped at 400 m."""
    zmin, zmax = slab_box(p.bottom, p.top, p.extent, p.profile, p.edge_width)
    if dz == 0.0:
        return 400.0
    return min(400.0, ((zmax if dz > 0 else zmin) - z0) / dz)


#: Points of the quadrature grid along nearly flat rays [1].
GRID_POINTS = 200001


def _reference_depth(p, z0, dz, dt):
    """Unit optical depth [m] at distances ``dt`` from the medium's own closed form
    (slanted rays: vertical depth / |dz|), or by quadrature of the profile on a fine grid
    for nearly flat rays."""
    dt = np.asarray(dt, dtype=np.float64)
    if abs(dz) > 1e-2:
        return optical_depth(z0, z0 + dt * dz, 1.0, p.bottom, p.top, p.profile, p.scale_height,
                             p.edge_width) / abs(dz)
    s = np.linspace(0.0, float(np.max(dt)), GRID_POINTS)
    f = extinction_profile(z0 + s * dz, 1.0, p.bottom, p.top, p.profile, p.scale_height, p.edge_width)
    return np.interp(dt, s, integrate.cumulative_trapezoid(f, s, initial=0.0))


# --- The closed forms --------------------------------------------------------------------
@pytest.mark.parametrize("p", SLABS, ids=lambda p: p.profile)
@pytest.mark.parametrize("ray", RAYS, ids=str)
def test_unit_depth_matches_the_medium_optical_depth(p, ray):
    z0, dz = ray
    dt = 0.8 * _box_length(p, z0, dz)
    with np.errstate(all="ignore"):
        got = so.unit_depth(np, p, np.float64(z0), np.float64(dz), np.float64(dt))
    assert got == pytest.approx(_reference_depth(p, z0, dz, dt), rel=1e-9)


@pytest.mark.parametrize("p", SLABS, ids=lambda p: p.profile)
@pytest.mark.parametrize("ray", RAYS, ids=str)
def test_free_flight_cdf_is_one_minus_exp_of_the_optical_depth(mi, p, ray):
    """Distances from the Dr.Jit (float32) inversion of exponential optical depths, against
    ``1 - exp(-sigma tau(t))`` with tau from the medium's closed form."""
    import drjit as dr

    z0, dz = ray
    dt_max = _box_length(p, z0, dz)
    u = np.random.default_rng(7).exponential(1.0 / SIGMA, FLIGHTS)
    t = so.invert_unit_depth(dr, p, mi.Float(z0), mi.Float(dz), mi.Float(u), mi.Float(dt_max))
    t = np.sort(np.array(t, dtype=np.float64)[u < _reference_depth(p, z0, dz, dt_max)])
    cdf = 1.0 - np.exp(-SIGMA * _reference_depth(p, z0, dz, t))
    empirical = np.arange(1, len(t) + 1) / FLIGHTS
    assert np.max(np.abs(empirical - cdf)) < KS_BOUND


#: Patchy test medium: extinction [1/m] (mean free path 2 m), noise scale [m], ray length
#: [m]: rays a few mean free paths long and shorter than a noise wavelength, so that the
#: noise changes their optical depth by far more than the tests resolve.
PATCHY_SIGMA, PATCHY_SCALE, PATCHY_LENGTH = 0.5, 15.0, 8.0


def _patchy_tracker(mi):
    from plugins.haze_tracking import SlabTracker

    medium = mi.load_dict({"type": "hazeslab", "sigma_t": PATCHY_SIGMA, "albedo": 0.9, "profile": "exponential",
                           "scale_height": 30.0, "noise_amplitude": ic.PATCHY_AMPLITUDE,
                           "noise_scale": PATCHY_SCALE})
    return SlabTracker(mi, medium), medium


def _patchy_depth(medium, o, d, t, amplitude=None):
    """Optical depth [1] of the patchy field from ``o`` along ``d`` to ``t`` (quadrature)."""
    s = medium.slab
    a = medium.noise_amplitude if amplitude is None else amplitude
    f = lambda x: extinction_field(*(o + x * d), PATCHY_SIGMA, s.bottom, s.top, s.extent, s.profile,
                                   s.scale_height, s.edge_width, a, medium.noise_scale, medium.noise_seed)
    return integrate.quad(f, 0.0, t, limit=400, epsrel=1e-10)[0]


def _ray_batch(mi, o, d):
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(3, FLIGHTS)
    ray = mi.Ray3f(mi.Point3f(*map(float, o)), mi.Vector3f(*map(float, d)))
    return sampler, ray


# origins chosen (from 300 random ones) where the noise changes tau the most: +0.37, -0.40
@pytest.mark.parametrize("o,d", [((-15.4, 6.8, 30.3), (0.6, 0.0, 0.8)), ((2.7, 1.2, 34.1), (0.98, 0.0, -0.2))],
                         ids=["up", "down"])
def test_patchy_free_flight_and_transmittance(mi, o, d):
    """Decomposition tracking's CDF and residual ratio tracking's mean against the patchy
    field's optical depth integrated numerically."""
    tracker, medium = _patchy_tracker(mi)
    o, d = np.array(o), np.array(d) / np.linalg.norm(d)
    tau = _patchy_depth(medium, o, d, PATCHY_LENGTH)
    # the noise must matter: its share of tau is far above what the tests resolve
    assert abs(tau - _patchy_depth(medium, o, d, PATCHY_LENGTH, 0.0)) > 0.2
    sampler, ray = _ray_batch(mi, o, d)
    t0, t1 = mi.Float(0.0), mi.Float(PATCHY_LENGTH)
    collided, t, _, _ = tracker.free_flight(sampler, ray, t0, t1, mi.UInt32(0), mi.Bool(True))
    t = np.sort(np.array(t, dtype=np.float64)[np.array(collided)])
    grid = np.linspace(0.0, PATCHY_LENGTH, 9)[1:]
    cdf = np.array([1.0 - math.exp(-_patchy_depth(medium, o, d, x)) for x in grid])
    assert np.max(np.abs(np.searchsorted(t, grid) / FLIGHTS - cdf)) < KS_BOUND
    tr = np.array(tracker.transmittance(sampler, ray, t0, t1, mi.Bool(True)), dtype=np.float64)[0]
    assert abs(tr.mean() - math.exp(-tau)) < 4.0 * tr.std() / math.sqrt(FLIGHTS)


def test_patchy_haze_needs_grey_extinction(mi):
    from plugins.haze_tracking import SlabTracker

    medium = mi.load_dict({"type": "hazeslab", "sigma_t": mi.ScalarColor3f(0.1, 0.2, 0.1), "noise_amplitude": 0.3})
    with pytest.raises(ValueError, match="grey"):
        SlabTracker(mi, medium)


# --- Selection through the scene layer ----------------------------------------------------
def test_scene_layer_selects_the_integrator(mi):
    spec = resolve("inside_up", {"width": 4, "height": 4})
    assert "HazeIntegrator" in str(spec.load(integrator="haze", spp=1).integrator())
    assert "Volumetric" in str(spec.load(spp=1).integrator())  # volpath
    with pytest.raises(SceneError, match="integrator"):
        spec.load(integrator="bogus", spp=1)


def test_same_seed_same_image(mi):
    spec = resolve("inside", {"width": 8, "height": 8, **ic.CASES["patchy"]})
    scene = spec.load(integrator="haze", spp=4)
    a, b, c = (np.array(mi.render(scene, seed=s, spp=4)) for s in (5, 5, 6))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


# --- Agreement with volpath + hazeslab, and with discrete ordinates -------------------------
def _case(kind, case):
    size = {"width": FILM, "height": PROBE_ROWS if kind == "probe" else FILM}
    return resolve(kind, {**size, **ic.CASES[case]})


#: In the fast loop (make test-fast); patchy haze there through its unit tests above, the
#: slowest case (inside_up/patchy, 94 s of the fast loop's ~800 s measured on shared cores) slow.
FAST = [("inside", "uniform"), ("probe", "exponential")]
SLOW = [("inside_up", "patchy"), ("inside", "exponential"), ("inside", "patchy"), ("inside_up", "uniform"), ("inside_up", "soft_top"),
        ("above_down", "uniform"), ("above_down", "patchy"), ("above", "uniform"), ("above", "patchy"),
        ("probe", "uniform"), ("probe", "patchy")]


@pytest.mark.parametrize("kind,case", FAST + [pytest.param(*c, marks=pytest.mark.slow) for c in SLOW],
                         ids=lambda v: str(v))
def test_agrees_with_volpath(mi, kind, case):
    spec = _case(kind, case)
    ref = ic.render_spec(spec, "volpath", PASSES, SPP, SEED)
    got = ic.render_spec(spec, "haze", PASSES, SPP, SEED + PASSES)
    agreement = ic.compare(ref, got)
    assert agreement.ok, f"{kind}/{case}: {agreement}"


@pytest.mark.parametrize("kind,case", [("inside", "uniform"), pytest.param("probe", "patchy", marks=pytest.mark.slow)],
                         ids=lambda v: str(v))
def test_uncapped_roulette_from_the_first_bounce_agrees_with_volpath(mi, kind, case):
    """Throughput-driven roulette is unbiased from depth 1 (weights stay <= 1)."""
    EARLY_RR_DEPTH = ic.EARLY_RR_DEPTH
    spec = _case(kind, case)
    ref = ic.render_spec(spec, "volpath", PASSES, SPP, SEED)
    got = ic.render_spec(spec, "haze", PASSES, SPP, SEED + PASSES, rr_depth=EARLY_RR_DEPTH)
    agreement = ic.compare(ref, got)
    assert agreement.ok, f"{kind}/{case}, rr_depth {EARLY_RR_DEPTH}: {agreement}"


@pytest.mark.slow
def test_agrees_with_discrete_ordinates(mi):
    from hazestudy.engines import disort as disort_render

    spec = _case("inside_up", "exponential")
    exact = disort_render.image(spec).mean(-1)
    got = ic.render_spec(spec, "haze", PASSES, SPP, SEED)
    agreement = ic.compare(ic.Passes(np.repeat(exact[None], PASSES, 0), 0.0), got)
    assert agreement.ok, f"inside_up/exponential against DISORT: {agreement}"


#: Off-centre slab for the ray-restart test: optical thickness, distance off the origin [m].
OFFSET_TAU, OFFSET_X = 2.0, 500.0


def _offset_scene(mi, integrator):
    """A pure absorber 1 m thick (z in [0, 1]), seen from below, 500 m off-centre, against
    a unit sky: the exact pixel is ``exp(-OFFSET_TAU)``."""
    T = mi.ScalarTransform4f
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": -1, "rr_depth": 1000},
        "haze": {"type": "hazeslab", "sigma_t": OFFSET_TAU, "albedo": 0.0, "bottom": 0.0, "top": 1.0,
                 "extent": 2.0 * OFFSET_X},
        "box": {"type": "cube", "to_world": T().translate([0.0, 0.0, 0.5]).scale([2.0 * OFFSET_X, 2.0 * OFFSET_X, 0.5]),
                "bsdf": {"type": "null"}, "interior": {"type": "ref", "id": "haze"}},
        "sky": {"type": "constant", "radiance": 1.0},
        "camera": {"type": "perspective", "fov": 5.0,
                   "to_world": T().look_at(origin=[OFFSET_X, 0.0, -50.0], target=[OFFSET_X, 0.0, 0.0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 32, "height": 32, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 256}},
    })


def test_box_faces_skip_no_medium(mi):
    """volpath restarts at the box face and skips ~(1 + |p|) 9e-5 m of medium (here ~9 %
    too bright); haze starts the segment at the face itself."""
    exact = math.exp(-OFFSET_TAU)
    se = math.sqrt(exact * (1.0 - exact) / (32 * 32 * 256))
    got = {i: float(np.mean(mi.render(_offset_scene(mi, i), seed=1))) for i in ("haze", "volpath")}
    assert abs(got["haze"] - exact) < 4.0 * se, got
    assert got["volpath"] - exact > 4.0 * se, f"the scene no longer shows the restart offset: {got}"


#: Mean free paths [m] per channel of the spectral test (extinction differs by 2.7x).
RGB_MFP = "6, 10, 16"


@pytest.mark.slow
@pytest.mark.parametrize("channel", [0, 1, 2])
def test_rgb_extinction_agrees_with_discrete_ordinates(mi, channel):
    """Hero-channel MIS over path densities, per channel, against the noise-free solution
    (volpath + hazeslab is no reference here: at these sample counts it came out 4-43 %
    low per channel, heavy-tailed)."""
    from hazestudy.engines import disort as disort_render

    spec = resolve("probe", {"width": FILM, "height": PROBE_ROWS, "mfp": RGB_MFP})
    exact = disort_render.probe_image(spec)[..., channel]
    got = ic.render_spec(spec, "haze", PASSES, SPP, SEED, channel=channel)
    agreement = ic.compare(ic.Passes(np.repeat(exact[None], PASSES, 0), 0.0), got)
    assert agreement.ok, f"probe, mfp {RGB_MFP}, channel {channel}: {agreement}"


# --- A pure absorber: forced transmission -------------------------------------------------
@pytest.mark.parametrize("p", SLABS, ids=lambda p: p.profile)
def test_pure_absorber_flights_carry_the_transmittance(mi, p):
    """Albedo 0: no flight collides and every flight's weight is ``exp(-sigma_c tau)`` per
    channel, tau from the medium's closed form (float32 to 1e-5 relative), RGB included."""
    from plugins.haze_tracking import SlabTracker

    sigma = (0.05, 0.1, 0.2)
    medium = mi.load_dict({"type": "hazeslab", "sigma_t": mi.ScalarColor3f(*sigma), "albedo": 0.0,
                           "profile": p.profile, "scale_height": p.scale_height, "edge_width": p.edge_width})
    tracker = SlabTracker(mi, medium)
    assert tracker.absorber
    for z0, dz in RAYS[:4]:
        d = np.array([math.sqrt(1 - dz * dz), 0.0, dz])
        length = _box_length(medium.slab, z0, dz)
        sampler, ray = _ray_batch(mi, (0.0, 0.0, z0), d)
        collided, t, weight, ratio = tracker.free_flight(sampler, ray, mi.Float(0.0), mi.Float(length),
                                                         mi.UInt32(1), mi.Bool(True))
        tau = float(_reference_depth(medium.slab, z0, dz, length))
        assert not np.any(np.array(collided))
        np.testing.assert_allclose(np.array(weight)[:, 0], np.exp(-np.array(sigma) * tau), rtol=1e-5)
        np.testing.assert_array_equal(np.array(ratio), 1.0)


def test_pure_absorber_image_is_noise_free_exp_minus_tau(mi):
    """The off-centre absorber of :func:`_offset_scene`: every pixel of every seed is
    ``exp(-tau / cos theta)`` of its centre ray to 2e-5 (float32 rounding and the pixel's
    footprint; the sampled-collision estimate had per-pixel noise sqrt(T (1 - T) / spp),
    2.1 % at 256 spp)."""
    imgs = np.array([np.array(mi.render(_offset_scene(mi, "haze"), seed=s))[..., 0] for s in (1, 2)])
    # a pixel centre's ray through the 5 deg field of view crosses tau / cos(theta)
    x = np.tan(np.radians(2.5)) * ((np.arange(32) + 0.5) / 16.0 - 1.0)
    exact = np.exp(-OFFSET_TAU * np.sqrt(1.0 + x[:, None] ** 2 + x[None, :] ** 2))
    np.testing.assert_allclose(imgs, np.broadcast_to(exact, imgs.shape), rtol=2e-5)


#: Mean free path [m] of the absorber scenes: tau 2 over the 100 m layer, so that volpath's
#: sampled collisions leave light to compare (at the default tau 10 its pixels are ~1e-8).
ABSORBER_MFP = 50.0


def _image_mean_from_passes(p):
    """Image mean of passes ``p`` and its standard error from the K passes' image means."""
    per_pass = np.asarray(p.passes, float).reshape(len(p.passes), -1).mean(1)
    return float(per_pass.mean()), float(per_pass.std(ddof=1) / np.sqrt(per_pass.size))


def _image_mean(p):
    """Image mean of passes ``p`` and its standard error (pixels independent)."""
    return float(p.mean.mean()), float(np.sqrt(p.var.sum()) / p.var.size)


@pytest.mark.parametrize("kind", ["inside", "above_down"])
def test_pure_absorber_agrees_with_sampled_collisions_and_volpath(mi, monkeypatch, kind):
    """The study's scenes at albedo 0 (panels, ground, sky seen through the absorber):
    forced transmission against the same integrator with sampled collisions (image mean),
    and against volpath on the image mean (volpath's pixels are too heavy-tailed at this
    sample count for a per-pixel chi^2: 0.53-0.66 relative noise, chi^2/dof 3.4 against
    the sampled-collision haze). Measured (seeds here): forced 3.8-5.0 % relative noise per
    pixel, sampled 19-27 %, volpath 53-66 %; image means agree within 3 %."""
    import plugins.haze_tracking as HT

    spec = resolve(kind, {"width": FILM, "height": FILM, "albedo": 0.0, "mfp": ABSORBER_MFP})
    forced = ic.render_spec(spec, "haze", PASSES, SPP, SEED)
    ref = ic.render_spec(spec, "volpath", PASSES, SPP, SEED + PASSES)
    init = HT.SlabTracker.__init__

    def sampled_init(self, *args):
        init(self, *args)
        self.absorber = False  # collisions sampled as at any other albedo

    monkeypatch.setattr(HT.SlabTracker, "__init__", sampled_init)
    sampled = ic.render_spec(spec, "haze", PASSES, SPP, SEED + 2 * PASSES)
    # On the image mean, not per pixel: the sampled estimator's passes are mostly zero at this
    # sample count, so its per-pixel variance is often 0 and a per-pixel test must select on it
    # (the pixels where it happened to be > 0 read -9.6 +- 2.6 % against forced: a selection
    # bias of the test, not of either estimator). Measured at these seeds: z = +0.21 (inside),
    # +0.03 (above_down); a forced image scaled by 0.9 reads -3.6 and -4.9, so 3 s.e. has the
    # power to fail on a 10 % error.
    # the image mean's error from the spread of the passes' own image means (a pixel whose
    # passes are all zero would claim no error)
    (m_s, se_s), (m_f0, se_f0) = (_image_mean_from_passes(p) for p in (sampled, forced))
    assert abs(m_f0 - m_s) < 3.0 * math.hypot(se_f0, se_s), (kind, m_f0, se_f0, m_s, se_s)
    (m_f, se_f), (m_v, se_v) = _image_mean(forced), _image_mean(ref)
    assert abs(m_f - m_v) < 4.0 * math.hypot(se_f, se_v), (m_f, se_f, m_v, se_v)
    noise = {k: np.sqrt(np.mean(p.var)) / p.mean.mean() for k, p in (("forced", forced), ("sampled", sampled))}
    assert noise["forced"] < 0.3 * noise["sampled"], noise


def test_pure_absorber_sky_agrees_with_discrete_ordinates(mi):
    """``inside_up`` at albedo 0: the sky seen through the absorber, ``L_sky exp(-tau/mu)``,
    whose forced-transmission estimate is all but noise-free (0.6 % per pixel, the pixel
    footprint), against the twin's 3x3 sub-pixel image (its quadrature error here 3e-5,
    against 15x15): image means within 4 standard errors (about 0.02 %). With the camera's
    default near clip (0.01 m: rays started 0.01 m past the eye) the path tracer was
    +0.12-0.14 % bright (3 seeds), the 1e-3 optical depth it skipped."""
    from hazestudy.engines import disort as disort_render

    spec = resolve("inside_up", {"width": 2 * FILM, "height": 2 * FILM, "albedo": 0.0})
    exact = float(disort_render.image(spec).mean())
    got = ic.render_spec(spec, "haze", 4, 32, SEED)
    m, se = _image_mean(got)
    assert abs(m - exact) < 4.0 * se and se < 5e-4 * exact, (m / exact - 1, se / exact)
