"""The analytic model (analysis/model.py): stability over extreme inputs, closed form
against quadrature, float32 against float64, continuity, and parameter validation.

The references here are computed independently of the module: the in-haze interval
by explicit case analysis of the paper's four cases, and eq. (7) by
``scipy.integrate.quad`` of the integrand written from the physics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from analysis import model as M
from analysis import constants as C
from tolerances import DETERMINISTIC, EXACT, FLOAT32

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
N_RAYS = 8


# --- Independent references ----------------------------------------------------------


def ref_interval(z_e, s, dist, h):
    """The paper's four cases by hand; None where the ray never enters the layer."""
    z_e, s, dist, h = (float(x) for x in (z_e, s, dist, h))
    with np.errstate(over="ignore"):
        return _ref_interval(z_e, s, dist, h)


def _ref_interval(z_e, s, dist, h):
    if z_e <= h:  # eye inside (or exactly at the top)
        t0 = 0.0
        t_exit = (h - z_e) / s if s > 0 else (z_e / -s if s < 0 else math.inf)
    else:  # eye above: only rays going down enter, at the top
        if s >= 0:
            return None
        t0, t_exit = (z_e - h) / -s, z_e / -s
    t1 = min(t_exit, dist)
    return (t0, t1) if t1 > t0 else None


def ref_inscatter_quad(z_e, s, t0, t1, h, lam, delta, n0):
    """Eq. (7) with the 1/lambda weight by quadrature, dz(t) = h - z(t) (physical)."""
    z0 = z_e + t0 * s
    dz0 = h - z0
    # factor out N(dz0), and map [t0, t1] onto [0, 1], so quad sees an O(1) integrand
    d = t1 - t0
    val, _ = quad(lambda v: math.exp((delta * s - 1 / lam) * d * v), 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=200)
    return n0 * math.exp(-delta * dz0) * (d / lam) * val


# --- Strategies ------------------------------------------------------------------------

unit = st.floats(0.0, 1.0)


def special_or(values, strategy):
    return st.one_of(st.sampled_from(values), strategy)


sin_phis = special_or([-1.0, 1.0, 0.0, 1e-300, -1e-300, 1e-12, -1e-12], st.floats(-1.0, 1.0))


@st.composite
def cases(draw, n=N_RAYS, dist_max_mfp=1e4):
    """(geometry, params) with lambda 1e-6..1e6 of h, rays of every kind."""
    h = draw(st.floats(1.0, 1000.0))
    lam = h * 10.0 ** np.array([draw(st.floats(-6.0, 6.0)) for _ in range(3)])
    lam0 = float(lam.min())
    eye_kind = draw(st.sampled_from(["top", "ground", "inside", "above"]))
    z_e = {"top": h, "ground": 0.0, "inside": h * draw(unit), "above": h * (1 + draw(st.floats(0.0, 3.0)))}[eye_kind]
    s = np.array([draw(sin_phis) for _ in range(n)])
    # delta: 0, the paper's 1/lambda, k = 0 exactly for some ray looking up, or anything
    delta_kind = draw(st.sampled_from(["zero", "paper", "k0", "near_k0", "log"]))
    s_up = s[s > 0]
    s_k = float(s_up[0]) if s_up.size and s_up[0] > 1e-6 else 1.0
    delta = {
        "zero": 0.0,
        "paper": 1.0 / lam[0],
        "k0": 1.0 / (lam[0] * s_k),
        "near_k0": (1.0 + draw(st.floats(-1e-3, 1e-3))) / (lam[0] * s_k),
        "log": 10.0 ** draw(st.floats(-6.0, 6.0)) / h,
    }[delta_kind]
    dist = np.empty(n)
    for i in range(n):
        kind = draw(st.sampled_from(["sky", "surface", "zero"]))
        dist[i] = {"sky": math.inf, "zero": 0.0, "surface": lam0 * 10.0 ** draw(st.floats(-3.0, math.log10(dist_max_mfp)))}[kind]
        if np.isfinite(dist[i]) and s[i] < 0:
            with np.errstate(over="ignore"):
                dist[i] = min(dist[i], z_e / -s[i])  # the ground stops it
    sky = ~np.isfinite(dist)
    with np.errstate(invalid="ignore"):
        surface_z = np.where(sky, np.nan, np.maximum(z_e + np.where(sky, 0.0, dist) * s, 0.0))
    albedo = np.where(sky[:, None], 0.0, np.array([[draw(unit) for _ in range(3)] for _ in range(n)]))
    n0 = np.array([draw(st.floats(0.0, 10.0)) for _ in range(3)])
    sky_rad = np.array([draw(st.floats(0.0, 10.0)) for _ in range(3)])
    geometry = M.Geometry(layer_top=h, eye_z=z_e, sin_phi=s, distance=dist, surface_z=surface_z, albedo=albedo,
                          sky=sky, sky_radiance=sky_rad)
    params = M.HazeParams(mfp=lam, delta=delta, n0=n0, a=draw(st.floats(0.0, 2.0)))
    return geometry, params


def upper_bound(g, p):
    """Largest value a pixel may take: the light at the top or the brightest direct term."""
    return max(float(np.max(p.n0)), float(np.max(g.albedo)) * float(np.max(p.n0)), float(np.max(g.sky_radiance)))


def replace(g, **kw):
    fields = {k: getattr(g, k) for k in ("layer_top", "eye_z", "sin_phi", "distance", "surface_z", "albedo", "sky",
                                         "sky_radiance")}
    fields.update(kw)
    return M.Geometry(**fields)


# --- Properties ---------------------------------------------------------------------------


@SETTINGS
@given(cases())
def test_interval_matches_case_analysis(case):
    g, _ = case
    t0, t1, entered = M.haze_interval(g.eye_z, g.sin_phi, g.distance, g.layer_top)
    for i in range(N_RAYS):
        ref = ref_interval(g.eye_z, g.sin_phi[i], g.distance[i], g.layer_top)
        assert entered[i] == (ref is not None), (i, ref, t0[i], t1[i])
        if ref is not None:
            assert t0[i] == pytest.approx(ref[0], rel=1e-12, abs=1e-300)
            assert t1[i] == pytest.approx(ref[1], rel=1e-12, abs=1e-300)


@SETTINGS
@given(cases(), st.sampled_from(list(M.METHODS)))
def test_outputs_finite_nonnegative_bounded(case, method):
    g, p = case
    bound = upper_bound(g, p) * (1 + EXACT)
    for image in (M.radiance(g, p, method), M.display(g, p, method)):
        assert image.shape == (N_RAYS, 3)
        assert np.all(np.isfinite(image))
        assert np.all(image >= 0)
        assert np.all(image <= bound)
    comp = M.components(g, p, method)
    assert np.all((comp.transmission >= 0) & (comp.transmission <= 1))
    assert np.all(comp.stray <= p.n0 * (1 + EXACT))  # the average of N <= N0 over the layer
    # rays that never enter the haze are the thin limit: pixel = direct, exactly
    outside = ~comp.entered
    np.testing.assert_array_equal(M.radiance(g, p, method)[outside], comp.direct[outside])


@SETTINGS
@given(cases(dist_max_mfp=50.0))
def test_exact_against_quadrature(case):
    g, p = case
    comp = M.components(g, p, "exact")
    rad = M.radiance(g, p, "exact")
    for i in range(N_RAYS):
        ref = ref_interval(g.eye_z, g.sin_phi[i], g.distance[i], g.layer_top)
        if ref is None or not np.isfinite(ref[1]):
            continue
        t0, t1 = ref
        for c in range(3):
            lam = p.mfp[c]
            k = 1 / lam - p.delta * g.sin_phi[i]
            with np.errstate(over="ignore"):
                far = (t1 - t0) / lam > 50 or abs(k) * (t1 - t0) > 30
            if far:
                continue  # quadrature's own error grows; the closed form is checked elsewhere
            expected = ref_inscatter_quad(g.eye_z, g.sin_phi[i], t0, t1, g.layer_top, lam, p.delta, p.n0[c])
            if expected < 1e-250:
                continue
            got = rad[i, c] - comp.transmission[i, c] * comp.direct[i, c]
            # the subtraction costs a few ulps of the direct term
            tol = DETERMINISTIC * expected + 4e-16 * comp.transmission[i, c] * comp.direct[i, c]
            assert abs(got - expected) <= tol, (i, c, got, expected)
            assert comp.transmission[i, c] == pytest.approx(math.exp(-(t1 - t0) / lam), rel=1e-12)


@SETTINGS
@given(cases(dist_max_mfp=1e3), st.sampled_from(list(M.METHODS)))
def test_float32_agrees_with_float64(case, method):
    g, p = case
    f32 = np.float32
    g32 = replace(g, layer_top=f32(g.layer_top), eye_z=f32(g.eye_z), sin_phi=g.sin_phi.astype(f32),
                  distance=g.distance.astype(f32), surface_z=g.surface_z.astype(f32), albedo=g.albedo.astype(f32),
                  sky_radiance=g.sky_radiance.astype(f32))
    p32 = M.HazeParams(mfp=p.mfp.astype(f32), delta=f32(p.delta), n0=p.n0.astype(f32), a=f32(p.a))
    # the reference: float64 arithmetic on the same (float32-rounded) inputs
    g64 = replace(g32, **{k: np.asarray(getattr(g32, k), np.float64) for k in
                          ("sin_phi", "distance", "surface_z", "albedo", "sky_radiance")},
                  layer_top=float(g32.layer_top), eye_z=float(g32.eye_z))
    p64 = M.HazeParams(mfp=p32.mfp.astype(np.float64), delta=float(p32.delta), n0=p32.n0.astype(np.float64),
                       a=float(p32.a))
    tiny = float(np.finfo(f32).tiny)
    comp = M.components(g64, p64, method)
    # a ray grazing the layer from far above meets it beyond float32's range: not comparable
    t0, t1, _ = M.haze_interval(g64.eye_z, g64.sin_phi, g64.distance, g64.layer_top)
    huge = float(np.finfo(f32).max) / 1e3
    in_range = ~((np.isfinite(t0) & (t0 > huge)) | (np.isfinite(t1) & (t1 > huge)))[:, None]
    wf = M.METHODS[method].wf_factor(comp.log_stray_ratio, p64)
    for fn in (M.radiance, M.display):
        got, ref = fn(g32, p32, method), fn(g64, p64, method)
        assert got.dtype == f32
        assert np.all(np.isfinite(got)) and np.all(got >= 0)
        normal = ref > 1e6 * tiny  # clear of float32's subnormal range
        conditioned = np.broadcast_to(in_range, normal.shape).copy()
        if fn is M.display:
            # 1 + a ln(N/N0) near 0 cancels: float32's rounding of the inputs alone is
            # amplified by a|ln r| / factor there; compare where it is conditioned
            conditioned &= (wf > 1e-2) | ~comp.entered[:, None]
        ok = normal & conditioned
        np.testing.assert_allclose(got[ok], ref[ok], rtol=FLOAT32, atol=0)
        assert np.all(got[(ref < tiny) & conditioned] <= 1e3 * tiny)  # underflows cleanly towards 0


@SETTINGS
@given(cases(), st.sampled_from(list(M.METHODS)), st.sampled_from([-1.0, 1.0]))
def test_continuous_as_eye_crosses_top(case, method, side):
    g, p = case
    s = np.where(np.abs(g.sin_phi) < 1e-3, 1e-3 * np.sign(g.sin_phi + 0.5), g.sin_phi)
    h = g.layer_top
    eta = 1e-11 * float(p.mfp.min()) * float(np.abs(s).min()) / max(1.0, float(p.delta * p.mfp.max()))

    def at(z_e):
        with np.errstate(invalid="ignore"):
            surf = np.where(g.sky, np.nan, np.maximum(z_e + np.where(g.sky, 0.0, g.distance) * s, 0.0))
        return M.radiance(replace(g, eye_z=z_e, sin_phi=s, surface_z=surf), p, method)

    near, far = at(h), at(h + side * eta)
    assert np.all(np.abs(near - far) <= 1e-6 * upper_bound(g, p) + 1e-300)


@SETTINGS
@given(cases(), st.sampled_from(list(M.METHODS)))
def test_continuous_as_phi_crosses_zero(case, method):
    g, p = case
    h, z_e = g.layer_top, g.eye_z
    if abs(z_e - h) < 1e-3 * h or z_e < 1e-3 * h:  # a ray grazing the top or the ground
        z_e = 0.5 * h  # is a true discontinuity
    dist = np.where(g.sky, np.inf, np.minimum(g.distance, 1e4 * p.mfp.min()))
    sky, albedo = g.sky, g.albedo
    if z_e > h:  # the horizon of an infinite layer seen from above is a true edge: give it ground
        dist, sky, albedo = np.minimum(dist, 1e4 * p.mfp.min()), np.zeros_like(sky), np.full_like(albedo, 0.3)

    def at(s):
        s = np.full(N_RAYS, s)
        with np.errstate(invalid="ignore"):
            surf = np.where(sky, np.nan, np.maximum(z_e + np.where(sky, 0.0, dist) * s, 0.0))
        return M.radiance(replace(g, eye_z=z_e, sin_phi=s, distance=dist, surface_z=surf, sky=sky, albedo=albedo),
                          p, method)

    finite = dist[np.isfinite(dist)]
    d_max = float(finite.max()) if finite.size else 1.0
    eta = 1e-12 * float(p.mfp.min()) / max(d_max, float(p.mfp.min())) / max(1.0, float(p.delta * p.mfp.max()))
    zero = at(0.0)
    for s in (eta, -eta):
        assert np.all(np.abs(at(s) - zero) <= 1e-6 * upper_bound(g, p) + 1e-300)


# --- Closed-form special cases and limits ---------------------------------------------------


def one_ray(z_e, s, dist, h=100.0, albedo=0.3, sky_rad=0.05):
    sky = not np.isfinite(dist)
    return M.Geometry(layer_top=h, eye_z=z_e, sin_phi=np.array([s]), distance=np.array([dist]),
                      surface_z=np.array([np.nan if sky else max(z_e + dist * s, 0.0)]),
                      albedo=np.full((1, 3), 0.0 if sky else albedo), sky=np.array([sky]),
                      sky_radiance=np.full(3, sky_rad))


def params(mfp=10.0, delta=0.1, n0=1.0, a=0.1):
    return M.HazeParams(mfp=np.full(3, mfp), delta=delta, n0=np.full(3, n0), a=a)


def test_horizontal_ray_in_infinite_layer_is_opaque():
    g, p = one_ray(20.0, 0.0, math.inf), params(mfp=10.0, delta=0.05)
    comp = M.components(g, p, "exact")
    assert np.all(comp.transmission == 0)
    # I = N0 exp(-delta dz0) / (k lambda) with k = 1/lambda
    np.testing.assert_allclose(M.radiance(g, p, "exact"), math.exp(-0.05 * 80.0), rtol=1e-14)
    np.testing.assert_allclose(M.radiance(g, p, "paper"), math.exp(-0.05 * 80.0), rtol=1e-14)


def test_eye_above_looking_up_sees_the_sky():
    for method in M.METHODS:
        np.testing.assert_array_equal(M.radiance(one_ray(150.0, 0.3, math.inf), params(), method), 0.05)


def test_uniform_light_makes_exact_and_paper_agree():
    """delta = 0: N = N0 everywhere, so both forms are T direct + (1 - T) N0."""
    g, p = one_ray(20.0, -0.2, 60.0), params(delta=0.0, n0=2.0)
    t = math.exp(-60.0 / 10.0)
    direct = 0.3 * 2.0
    for method in ("exact", "paper"):
        np.testing.assert_allclose(M.radiance(g, p, method), t * direct + (1 - t) * 2.0, rtol=1e-14)


def test_k_zero_is_the_limit_of_nearby_k():
    """Looking straight up with delta = 1/lambda: k = 0; the closed form is continuous there."""
    lam = 10.0
    g = one_ray(20.0, 1.0, math.inf, sky_rad=0.0)
    at = [M.radiance(g, params(mfp=lam, delta=(1 + e) / lam), "exact")[0, 0] for e in (-1e-9, 0.0, 1e-9)]
    assert at[0] == pytest.approx(at[1], rel=1e-7) and at[2] == pytest.approx(at[1], rel=1e-7)
    # k = 0: I = N0 exp(-delta dz0) d / lambda with d = dz0 = 80
    assert at[1] == pytest.approx(math.exp(-8.0) * 8.0, rel=1e-13)


def test_thousands_of_mean_free_paths_deep():
    g, p = one_ray(0.0, 1.0, math.inf, h=1e4), params(mfp=1.0, delta=1.0)
    for method in M.METHODS:
        out = M.radiance(g, p, method)
        assert np.all(np.isfinite(out)) and np.all(out >= 0) and np.all(out < 1e-300)


def test_sign_convention_looking_up_is_brighter():
    """The physical sign: looking up reaches brighter layers than looking down."""
    p = params(mfp=10.0, delta=0.1)
    up = M.radiance(one_ray(50.0, 0.5, math.inf, sky_rad=0.0), p, "paper")[0, 0]
    down = M.radiance(one_ray(50.0, -0.5, math.inf, sky_rad=0.0), p, "paper")[0, 0]
    # up: 100 m to the top; down: 100 m to the ground plane (no surface: sky radiance 0)
    assert up == pytest.approx(-math.expm1(-10.0) * math.exp(-0.1 * (50.0 - 10.0 * 0.5)), rel=1e-14)
    assert down == pytest.approx(-math.expm1(-10.0) * math.exp(-0.1 * (50.0 + 10.0 * 0.5)), rel=1e-14)


def test_simulator_terms():
    g, p = one_ray(20.0, 0.0, 30.0), params(mfp=10.0, delta=0.1, a=0.7)
    comp = M.components(g, p, "simulator")
    t = C.SIMULATOR_T_FACTOR * 30.0 / (C.KOSCHMIEDER * 10.0)
    np.testing.assert_allclose(comp.transmission, math.exp(-t - t**4), rtol=1e-14)
    # the Weber-Fechner factor uses the hard-coded a (not params.a) and is clamped: the
    # display shows the stray light the clamped factor stands for, the floor
    # N0 e^((clamp - 1) / a) (here e^-8, which ln r = -8 just reaches)
    tt = math.exp(-t - t**4)
    for z_e, log_r in ((20.0, -0.1 * 80.0), (5.0, -0.1 * 95.0)):
        g = one_ray(z_e, 0.0, 30.0)
        shown = math.exp(max(log_r, (C.SIMULATOR_WF_CLAMP - 1) / C.SIMULATOR_A))
        np.testing.assert_allclose(M.display(g, p, "simulator"), tt * 0.3 * math.exp(log_r) + (1 - tt) * shown,
                                   rtol=1e-13)


def test_display_shows_the_stray_radiance_the_haze_colour_stands_for():
    # Old behaviour: the display was the haze colour (9) itself, T direct + (1 - T) N0 (1 + a ln r),
    # in radiance units (here 0.5 + ... for a = 0.05, 0 for a = 0.5). One display model
    # (docs/PHYSICS.md 3.6): the haze colour read back on its Weber-Fechner scale, so the
    # display is the radiance while the factor is unclamped, and the floor N0 e^(-1/a) where
    # 1 + a ln r < 0 (clamp 0 for `paper`).
    g = one_ray(0.0, 0.0, 20.0)  # ln r = -delta dz = -10 all along
    t = math.exp(-2.0)
    for a, shown in ((0.05, math.exp(-10.0)), (0.5, math.exp(-2.0)), (0.0, math.exp(-10.0))):
        p = params(mfp=10.0, delta=0.1, a=a)
        np.testing.assert_allclose(M.display(g, p, "paper"), t * 0.3 * math.exp(-10.0) + (1 - t) * shown,
                                   rtol=1e-13, atol=1e-300)
        if a != 0.5:
            np.testing.assert_allclose(M.display(g, p, "paper"), M.radiance(g, p, "paper"), rtol=1e-13)


def test_any_shape_broadcasts():
    g1, p = one_ray(20.0, -0.3, 40.0), params()
    shape = (2, 3, 4)
    g = M.Geometry(layer_top=100.0, eye_z=20.0, sin_phi=np.full(shape, -0.3), distance=np.full(shape, 40.0),
                   surface_z=np.full(shape, g1.surface_z[0]), albedo=np.full(shape + (3,), 0.3),
                   sky=np.zeros(shape, bool), sky_radiance=np.full(3, 0.05))
    for method in M.METHODS:
        out = M.radiance(g, p, method)
        assert out.shape == shape + (3,)
        np.testing.assert_allclose(out, np.broadcast_to(M.radiance(g1, p, method)[0], out.shape), rtol=1e-15)


# --- Invalid input --------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [
    {"mfp": [0.0, 1.0, 1.0]}, {"mfp": [-1.0, 1.0, 1.0]}, {"mfp": [np.nan, 1.0, 1.0]}, {"mfp": [np.inf, 1, 1]},
    {"delta": -0.1}, {"delta": np.nan}, {"n0": [-1.0, 1.0, 1.0]}, {"a": np.nan}, {"a": -1.0},
    {"mfp": [1.0, 2.0]},
])
def test_invalid_params_raise_naming_them(bad):
    kw = {"mfp": [10.0, 10.0, 10.0], "delta": 0.1, "n0": [1.0, 1.0, 1.0], "a": 0.1} | bad
    (name,) = bad
    with pytest.raises(ValueError, match=name):
        M.HazeParams(**kw)


def test_invalid_geometry_and_method_raise():
    p = params()
    with pytest.raises(ValueError, match="method"):
        M.radiance(one_ray(20.0, 0.0, 10.0), p, "nonsense")
    with pytest.raises(ValueError, match="sin_phi"):
        M.radiance(one_ray(20.0, np.nan, 10.0), p)
    with pytest.raises(ValueError, match="distance"):
        M.radiance(replace(one_ray(20.0, 0.0, 10.0), distance=np.array([np.nan])), p)
    with pytest.raises(ValueError, match="layer_top"):
        M.radiance(one_ray(20.0, 0.0, 10.0, h=-1.0), p)
    with pytest.raises(ValueError, match="eye_z"):
        M.radiance(replace(one_ray(20.0, 0.0, 10.0), eye_z=-1.0), p)


# --- Physical defaults ----------------------------------------------------------------------


def test_diffusion_sigma_tr_limits():
    assert M.diffusion_sigma_tr(2.0, 1.0, 0.7) == 0.0  # no absorption: linear profile
    assert M.diffusion_sigma_tr(2.0, 0.0, 0.7) == pytest.approx(math.sqrt(3.0) * 2.0, rel=1e-15)
    # sigma_tr scales with sigma_t
    assert M.diffusion_sigma_tr(3.0, 0.99, 0.85) == pytest.approx(3.0 * M.diffusion_sigma_tr(1.0, 0.99, 0.85), rel=1e-14)
    for bad in ({"sigma_t": -1.0}, {"albedo": 1.5}, {"g": 1.0}, {"albedo": np.nan}):
        kw = {"sigma_t": 1.0, "albedo": 0.9, "g": 0.5} | bad
        with pytest.raises(ValueError, match=next(iter(bad))):
            M.diffusion_sigma_tr(**kw)


def test_physical_params():
    p = M.physical_params({"mfp": 25.0, "sun_elevation": 30.0, "sun_irradiance": 2.0, "sky_radiance": 0.1,
                           "unrelated": "x"})
    np.testing.assert_allclose(p.mfp, 25.0)
    assert p.delta == pytest.approx(1 / 25.0)
    assert p.a == C.SIMULATOR_A
    np.testing.assert_allclose(p.n0, (2.0 * 0.5 + math.pi * 0.1) / math.pi, rtol=1e-14)
    q = M.physical_params()
    np.testing.assert_allclose(q.mfp, C.MEAN_FREE_PATH_M)
