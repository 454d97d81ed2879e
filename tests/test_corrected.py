"""The corrected methods' library: ScenePhysics, the DISORT table, the ``table`` method
against the discrete-ordinates engine and (non-circular) against the path tracer.

Measured here (``inside`` physics: uniform, tau 10, albedo 0.99, g 0.7, sun 45 deg),
relative error of the table against the solver asked directly, 12 depths x 300
directions (tests' seeds), radiance / irradiance:

=================================  ========  ======================  ======================
resolution (n_x, n_mu, n_phi;       size      radiance median, p95    irradiance median, p95
n_xe, n_theta, n_az)
=================================  ========  ======================  ======================
coarse (17, 13, 19; 9, 7, 4)        101 KiB   2.4e-3, 2.1e-2          9.6e-3, 1.1e-1
(33, 25, 37; 17, 13, 7)             734 KiB   3.7e-4, 4.8e-3          2.6e-3, 2.6e-2
default (65, 25, 37; 17, 13, 7)    1.4 MiB   1.7e-4, 2.9e-3          2.6e-3, 2.6e-2
fine (65, 49, 73; 33, 25, 13)       5.4 MiB   1.2e-4, 1.7e-3          4.6e-4, 5.8e-3
=================================  ========  ======================  ======================

Build time (solver runs, one core shared) about 7, 9 and 27 s. The default's depth axis was
doubled from 33 nodes after the full study found the ``inside_up`` image (eye 20 m up a
100 m layer, looking up) 0.7 % darker than the discrete-ordinates engine (median over its
pixels; 0.04 % with 65 nodes): the field's exponential fall with depth was interpolated
linearly, and random depths hide it. The maxima (0.08-0.25
radiance, 0.14-0.65 irradiance) are not monotone: they sit at the field's kinks, the
horizon on the layer's boundaries and the normals where the sun's term switches on,
which no grid resolves; the median and 95th percentile fall with the node spacing.
"""

from __future__ import annotations

import numpy as np
import pytest

from analysis.corrected import table as DT
from analysis import model as M
from analysis.corrected.physics import PROFILES, ScenePhysics

#: Camera scene kinds of the image comparisons.
KINDS = ("inside", "inside_up", "above_down", "above")
#: Image side of the comparisons against the engines [px].
IMAGE_PX = 16
#: The coarse and fine resolutions of the trade-off (the default is TableResolution()).
COARSE = DT.TableResolution(n_x=17, n_mu=13, n_phi=19, n_xe=9, n_theta=7, n_az=4)
FINE = DT.TableResolution(n_x=65, n_mu=49, n_phi=73, n_xe=33, n_theta=25, n_az=13)
GOOD = dict(mfp=10.0, albedo=0.99, g=0.7, layer_top=100.0, sun_elevation_deg=45.0, sun_irradiance=1.0,
            sky_radiance=0.05, ground_albedo=0.3)


def _inside_physics():
    from hazestudy import scenes

    return ScenePhysics.from_scene_params(scenes.resolve("inside").params)


# ----------------------------------------------------------------- ScenePhysics
@pytest.mark.parametrize("field, value", [
    ("mfp", -1.0), ("mfp", [1.0, 2.0]), ("mfp", np.nan), ("mfp", "x"), ("albedo", 1.5), ("albedo", -0.1),
    ("g", 1.0), ("g", True), ("g", "a"), ("g", [0.1, 0.2]), ("layer_top", 0.0), ("layer_top", np.inf),
    ("sun_elevation_deg", 0.0), ("sun_elevation_deg", 91.0), ("sun_irradiance", -1.0), ("sky_radiance", -0.1),
    ("ground_albedo", 2.0), ("profile", "linear"), ("scale_height", 0.0), ("edge_width", -1.0),
    ("sun_azimuth_deg", np.nan)])
def test_scene_physics_names_the_bad_field(field, value):
    with pytest.raises(ValueError, match=rf"ScenePhysics\.{field}\b"):
        ScenePhysics(**{**GOOD, field: value})


def test_scene_physics_from_scene_params_names_missing_keys():
    with pytest.raises(ValueError, match="'mfp'"):
        ScenePhysics.from_scene_params({"albedo": 0.9})
    p = ScenePhysics(**GOOD)
    assert p.mfp.shape == (3,) and p.g == 0.7 and p.profile == "uniform"


@pytest.mark.parametrize("profile", PROFILES)
def test_optical_depth_matches_the_plugin(profile):
    """tau(z) to the top of the medium, float64 against plugins.haze_medium.optical_depth,
    float32 against float64; antiderivative_step against the plain difference."""
    from plugins import haze_medium as HM

    p = ScenePhysics(**{**GOOD, "profile": profile, "scale_height": 30.0, "edge_width": 8.0})
    z = np.concatenate([np.linspace(-5, p.box_top + 5, 301), np.random.default_rng(1).uniform(0, p.box_top, 200)])
    want = HM.optical_depth(z, 1e6, sigma_t=1.0 / p.mfp[0], top=p.layer_top, profile=profile,
                            scale_height=p.scale_height, edge_width=p.edge_width)
    np.testing.assert_allclose(p.tau_of_z(z, 0), want, rtol=1e-12, atol=1e-12)
    total = HM.optical_depth(0.0, 1e6, sigma_t=1.0 / p.mfp[0], top=p.layer_top, profile=profile,
                             scale_height=p.scale_height, edge_width=p.edge_width)
    np.testing.assert_allclose(p.tau_total(), np.full(3, total), rtol=1e-12)
    single = p.tau_of_z(z.astype(np.float32), 0)
    assert single.dtype == np.float32
    np.testing.assert_allclose(single, want, rtol=2e-6, atol=1e-6 * want.max())
    zi = np.clip(z, 0, p.box_top)
    dz = np.clip(np.random.default_rng(2).normal(0, 20, z.size), -zi, p.box_top - zi)
    np.testing.assert_allclose(p.antiderivative_step(zi, dz), p.antiderivative(zi + dz) - p.antiderivative(zi),
                               rtol=1e-9, atol=1e-9)


# ----------------------------------------------------------------- the table against the solver
@pytest.mark.slow
def test_table_interpolation_error_at_the_default_resolution():
    """Measured (module docstring): radiance median 1.7e-4, p95 2.9e-3; irradiance median
    2.6e-3, p95 2.6e-2. Asserted at 2.5x those: other seeds move the percentiles by up to
    ~1.5x (tried 3 seeds); a change of the axes or the interpolation that costs accuracy
    moves them by integer factors."""
    err = DT.interpolation_error(_inside_physics(), DT.TableResolution(), depths=12, directions=300)
    r, e = err["radiance"], err["irradiance"]
    assert r.size > 3000 and e.size > 3000
    assert np.median(r) < 4.5e-4 and np.percentile(r, 95) < 7.5e-3, (np.median(r), np.percentile(r, 95))
    assert np.median(e) < 6.5e-3 and np.percentile(e, 95) < 6.5e-2, (np.median(e), np.percentile(e, 95))


@pytest.mark.slow
def test_table_accuracy_improves_with_resolution():
    """Coarse, default, fine (module docstring's table): median and 95th percentile of the
    radiance and irradiance errors fall at each step, and the size grows."""
    physics = _inside_physics()
    stats = []
    for res in (COARSE, DT.TableResolution(), FINE):
        err = DT.interpolation_error(physics, res, depths=8, directions=200)
        stats.append([f(err[k]) for k in ("radiance", "irradiance") for f in (np.median, lambda v: np.percentile(v, 95))])
    stats = np.array(stats)
    assert np.all(np.diff(stats, axis=0) < 0), stats
    assert COARSE.bytes < DT.TableResolution().bytes < FINE.bytes


# ----------------------------------------------------------------- the method against the engines
#: Bound on the median relative error of ``table`` against the discrete-ordinates engine
#: (centre rays, the same pixels) per kind at 16x16 [1].
TABLE_VS_DISORT = 2e-3
#: Measured median CIEDE2000 of ``twostream`` against the engine at 16x16 (32x32 gives the
#: same to 0.01), one perceptual frame per scene (``perception.scene_white``) [dE00].
TWOSTREAM_DE00 = {"inside": 0.42, "inside_up": 0.26, "above_down": 0.65, "above": 2.47}
#: Asserted: 1.25 x measured (a regression of the closed form moves it by more; the
#: engine's image is noise-free, so the figure does not wander) [1].
TWOSTREAM_MARGIN = 1.25


def _engine_and_geometry(kind, overrides=None):
    from hazestudy.engines.geometry import compute_geometry
    from hazestudy import scenes
    from hazestudy.engines import disort as disort_render

    spec = scenes.resolve(kind, {"width": IMAGE_PX, "height": IMAGE_PX, **(overrides or {})})
    return spec, disort_render.image(spec, subpixel=1), compute_geometry(spec, offsets=())


@pytest.mark.parametrize("kind, overrides", [(k, None) for k in KINDS] + [("inside_up", {"eye_z": 90})])
def test_table_reproduces_the_disort_engine(kind, overrides):
    """The engine solves the same slab at full resolution and integrates the pixel's
    segment directly; the table interpolates that solution, so the difference is the
    interpolation error of the module docstring. Measured median (p95, max) relative:
    inside 8.3e-4 (1.2e-3, 2.0e-3), inside_up 8.0e-4 (8.7e-4, 9.2e-4), above_down 1.0e-4
    (2.1e-4, 2.3e-4), above 0 (1.6e-2, 1.7e-2: the sky from above the layer is exact; the
    tail is the layer's top seen 1.8-2 deg below the horizon, between the horizontal row
    and the next, 3.75 deg down, where the light leaving the top changes fastest with the
    view cosine; 0.4 % at 5.7 deg, 0.1 % at 13 deg); median CIEDE2000 <= 0.02.
    Asserted below :data:`TABLE_VS_DISORT`, about 2.5x the largest median. The eye one
    mean free path below the top (the full study's ``inside_up``) sees the field's fastest
    change with depth: 7.0e-3 with 33 depth nodes, 7.8e-4 with the default 65."""
    spec, ref, g = _engine_and_geometry(kind, overrides)
    got = M.radiance(g, ScenePhysics.from_scene_params(spec.params), "table")
    rel = np.abs(got - ref) / np.abs(ref)
    assert np.all(np.isfinite(got)) and np.median(rel) < TABLE_VS_DISORT, (kind, np.median(rel), rel.max())


@pytest.mark.parametrize("kind", KINDS)
def test_twostream_against_the_disort_engine(kind):
    """``twostream``'s median CIEDE2000 against the engine (:data:`TWOSTREAM_DE00`; median
    relative error 1.9 %, 1.2 %, 3.0 %, 12 %). The eye above the layer is its weak case:
    the light leaving the top toward grazing views, where the Eddington field's linear
    angular shape is poorest."""
    from analysis import perception as P

    spec, ref, g = _engine_and_geometry(kind)
    got = M.radiance(g, ScenePhysics.from_scene_params(spec.params), "twostream")
    white = P.scene_white(spec.params)
    de = P.delta_e_2000(P.reference_lab(got, white), P.reference_lab(ref, white))
    assert np.all(np.isfinite(got)) and np.median(de) < TWOSTREAM_MARGIN * TWOSTREAM_DE00[kind], (kind, np.median(de))


@pytest.mark.slow
def test_table_against_the_path_tracer(tmp_path):
    """Non-circular check (the table reproduces the discrete-ordinates engine by
    construction): per-pixel t-values of a path-traced ``inside_up`` (16 passes x 128 spp,
    seed 0) against the ``table`` image, on pixels whose sub-pixel rays agree (no edge
    inside), one channel (the scene is grey: the channels are the same numbers). If the
    table is right each t follows Student's t with 15 degrees of freedom: the study's
    agreement test (:func:`analysis.agreement.compare`, chi^2 of the t-values and the mean
    relative difference at its stated significance) must accept it.

    Measured (under the former fixed range): mean(t^2) / (15/13) = 0.99, image-wide z =
    0.79, mean relative difference +0.3 % at 5.8 % per-pixel noise. At 16 spp per pass the
    ratio was 1.56-1.62 for three seeds with a mean difference of -1 to -2 %: the passes' means are then skewed (the
    sun's peaked phase function), their sample variance correlates with their mean, and t
    is not Student's; 128 spp per pass makes them close enough to normal."""
    from analysis import agreement, exr
    from hazestudy.engines.geometry import compute_geometry
    from hazestudy import scenes
    from hazestudy.engines import pathtracer as render

    passes = 16
    spec = scenes.resolve("inside_up", {"width": IMAGE_PX, "height": IMAGE_PX})
    layers, _ = exr.read_exr(render.render(spec, spp=128, passes=passes, seed=0, out=tmp_path,
                                           partial_dir=tmp_path / "partial"))
    g = compute_geometry(spec)
    model = M.radiance(g, ScenePhysics.from_scene_params(spec.params), "table")[..., 0]
    mean, var = layers[""][..., 0], layers["var"][..., 0]
    keep = ~g.mixed & (var > 0)
    got = agreement.compare(model, 0.0, None, mean, var, passes, keep)
    assert got.pixels > 100 and got.ok, got


def test_twostream_solution_meets_its_boundary_conditions_and_conserves_flux():
    """Top: F_dn = pi L_sky; ground: F_up = A (F_dn + mu0 E0 e^{-T'/mu0}); with no
    absorption (albedo 1, capped at twostream.MAX_ALBEDO) the net flux, diffuse plus the
    scaled direct beam, is the same at every depth."""
    from analysis.corrected import twostream as TS

    for albedo, tol in ((0.9, 1e-12), (1.0, 1e-4)):
        p = ScenePhysics(**{**GOOD, "albedo": albedo})
        ts = TS.coefficients(p)
        tau = np.linspace(0, 1, 11)[:, None] * ts.tau_total
        up, dn = TS.fluxes(ts, tau)
        beam = ts.mu0 * p.sun_irradiance * np.exp(-ts.scale * tau / ts.mu0)
        np.testing.assert_allclose(dn[0], np.pi * p.sky_radiance, rtol=1e-12)
        np.testing.assert_allclose(up[-1], p.ground_albedo * (dn[-1] + beam[-1]), rtol=1e-12)
        if albedo == 1.0:
            net = dn + beam - up
            np.testing.assert_allclose(net, np.broadcast_to(net[0], net.shape), rtol=tol)


# ----------------------------------------------------------------- twostream's sun term
def _single_scatter_quadrature(p, tau_a, mu, cos_sun, length, mu0):
    """``int_0^length w E0/4pi P_HG exp(-(tau_a - mu t)/mu0) e^-t dt`` by adaptive quadrature."""
    from scipy import integrate

    from analysis.corrected import twostream as TS

    amp = p.albedo[0] * p.sun_irradiance / (4 * np.pi) * TS.hg_phase(cos_sun, p.g)
    f = lambda t: np.exp(-(tau_a - mu * t) / mu0 - t)
    return amp * integrate.quad(f, 0.0, length, epsrel=1e-12, epsabs=0)[0]


@pytest.mark.parametrize("tau", [1e-3, 1e-2, 1.0])
def test_twostream_sun_term_is_exact_single_scattering(tau):
    """The sun's own term (``sun_terms``' ``single``) is the single scattering of the
    unscaled beam, ``exp(-tau/mu0)``, with the full phase function and the unscaled view
    extinction, to 1e-10 against quadrature: toward the sun, away from it and looking down,
    from ``tau`` below the top. The old term, the delta-scaled beam ``exp(-(1 - w g^2)
    tau/mu0)`` in its place, is 1 + (1 - s) tau / 2 mu0 times this in the thin limit
    (+1.7e-4 at tau 1e-3, 1.44x at tau 1 toward the sun) and fails it at every tau here."""
    from analysis.corrected import twostream as TS

    p = ScenePhysics(**GOOD)
    ts = TS.coefficients(p)
    mu0 = ts.mu0
    cos_el = np.sqrt(1 - mu0 ** 2)
    views = np.array([[cos_el, 0, mu0], [0, 1, 0.3], [0.6, 0, -0.8], [-cos_el, 0, mu0]])
    views /= np.linalg.norm(views, axis=1)[:, None]
    sun = np.array([cos_el, 0, mu0])
    mu, cos_sun = views[:, 2], views @ sun
    tau_a = np.full((4, 3), tau)
    # to the top looking up, tau slant depths looking down
    length = np.where(mu > 0, tau / np.where(mu > 0, mu, 1), tau)[:, None] * np.ones(3)
    single, peak = TS.sun_terms(p, ts, tau_a, mu[:, None], cos_sun, length)
    want = np.array([_single_scatter_quadrature(p, tau, m, c, L, mu0) for m, c, L in zip(mu, cos_sun, length[:, 0])])
    np.testing.assert_allclose(single[:, 0], want, rtol=1e-10)
    # the peak term is second order in tau: it vanishes against the single scattering as tau -> 0
    assert np.all(peak[:, 0] >= 0) and np.all(peak[:, 0] / single[:, 0] < 2 * tau / mu0)


def test_twostream_thin_layer_pixel_is_single_scattering():
    """A layer of optical thickness 1e-4 with a black ground and sky: the pixel's haze light
    is the single scattering of the sun to O(tau) relative (the diffuse field and the peak
    are O(tau^2)), checked to 1e-3 relative against quadrature for views up through the
    whole layer from the ground."""
    from analysis.corrected import twostream as TS

    p = ScenePhysics(**{**GOOD, "mfp": 1e6, "sky_radiance": 0.0, "ground_albedo": 0.0})
    ts = TS.coefficients(p)
    T = float(p.tau_total()[0])
    assert T < 2e-4
    views = np.array([[0.7, 0.0, 0.7], [0.0, 0.6, 0.8], [-0.9, 0.0, 0.3]])
    views /= np.linalg.norm(views, axis=1)[:, None]
    sun = np.array([np.sqrt(1 - ts.mu0 ** 2), 0, ts.mu0])
    mu, cos_sun = views[:, 2], views @ sun
    length = (T / mu)[:, None] * np.ones(3)
    got = TS.path_radiance(p, ts, np.full((3, 3), T), mu, cos_sun, length)[:, 0]
    want = np.array([_single_scatter_quadrature(p, T, m, c, L, ts.mu0) for m, c, L in zip(mu, cos_sun, length[:, 0])])
    np.testing.assert_allclose(got, want, rtol=1e-3)


def test_twostream_forward_peak_term_is_needed_looking_up_near_the_top(monkeypatch):
    """Tells apart the two readings of ``twostream``'s error in ``inside_up`` (eye one mean
    free path below the top, the full study's scene): (a) the old sun term's extra
    (``peak``) over-counts and makes the method too bright; (b) the method is too dark and
    the peak term is real light (second-order forward scattering) that the Eddington field
    lacks. Against the discrete-ordinates engine (16x16, image means, measured): engine
    0.3887 = exact single scattering 0.1742 + multiple 0.2145; the twostream diffuse field
    gives 0.1069 of the multiple, the peak term 0.0799 more. Signed median relative error
    -8.1 % with the peak, -25.7 % without (exact single scattering alone, the
    Nakajima-Tanaka form), -20.4 % with the peak smoothed by (1 - g^2) HG(g/(1+g)).
    Asserted: the method is darker than the engine with the peak and darker still without,
    so (b); the path tracer says the same (+10.8 % is path tracer minus twostream)."""
    from analysis.corrected import twostream as TS

    spec, ref, g = _engine_and_geometry("inside_up", {"eye_z": 90})
    physics = ScenePhysics.from_scene_params(spec.params)
    with_peak = np.median((M.radiance(g, physics, "twostream") - ref) / ref)
    single_only = TS.sun_terms
    monkeypatch.setattr(TS, "sun_terms", lambda *a: (single_only(*a)[0], 0.0))
    without = np.median((M.radiance(g, physics, "twostream") - ref) / ref)
    assert without < with_peak - 0.1 and -0.15 < with_peak < -0.03, (with_peak, without)
