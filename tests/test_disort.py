"""The discrete-ordinates reference (analysis/disort.py) against independent references.

Closed forms (Beer-Lambert, single scattering), published adding-doubling slab R and T
(docs/PHYSICS.md; iadpython 0.5.3 and van de Hulst 1980), energy conservation, the solver
itself at directions off the module's table (interpolation error), the mean intensity
against a quadrature of the radiance, and the irradiance quadrature. The layered-slab
check of the brief does not apply: the module exposes one homogeneous layer only.
"""

from __future__ import annotations

import math

import disortpp
import numpy as np
import pytest
from scipy.special import expn

from analysis import disort as D

#: One tolerance for the module against its own solver at off-table directions [1].
RTOL_TABLE = 1e-4
#: Published slab R and T are given to 4 digits (and come from another method) [1].
ATOL_RT = 1e-3
#: Energy conservation at albedo 1 [1].
ATOL_ENERGY = 1e-4
#: Single scattering limit: multiple scattering is ~(3..9) w tau of it (measured; for
#: isotropic scattering an independent quadrature of the second order gives 3.5e-3 at
#: tau = 1e-3, w = 0.9), so the closed form holds to 10 tau [1].
RTOL_SINGLE_PER_TAU = 10.0
#: Irradiance quadrature of order n against 2n [1].
RTOL_QUADRATURE = 1e-4

DOWN, UP = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])


def slab(**kw) -> D.Slab:
    base = dict(tau=10.0, albedo=0.99, g=0.85, sun_elevation_deg=30.0, sun_irradiance=1.0,
                sky_radiance=0.3, ground_albedo=0.2)
    base.update(kw)
    return D.Slab(**base)


def hemisphere_flux(sol: D.Solution, tau: float, looking_up: bool, n: int = 64) -> float:
    """``int L(v) |mu_view| dOmega`` over one hemisphere of view directions, by an explicit
    product rule (Gauss-Legendre in mu, trapezoid in azimuth): independent of
    :meth:`Solution.irradiance`."""
    x, w = np.polynomial.legendre.leggauss(n)
    mu = 0.5 * (x + 1.0)
    phi = np.arange(2 * n) * (360.0 / (2 * n))
    M, P = np.meshgrid(mu if looking_up else -mu, phi, indexing="ij")
    L = sol.radiance(tau, M, P)
    return float(np.sum(L * (0.5 * w * mu)[:, None]) * (2.0 * math.pi / (2 * n)))


def disortpp_direct(s: D.Slab, taus, mu_d, phi, nmom):
    """The solver asked directly for these propagation cosines and azimuths."""
    cfg = disortpp.DisortConfig(1, s.streams, nmom)
    fl = cfg.flags
    fl.use_lambertian_surface = fl.use_user_tau = fl.use_user_mu = True
    fl.intensity_corr_buras = fl.intensity_corr_nakajima = True
    cfg.num_user_tau, cfg.num_user_mu, cfg.num_phi = len(taus), len(mu_d), len(phi)
    cfg.allocate()
    cfg.delta_tau, cfg.single_scat_albedo = [s.tau], [s.albedo]
    cfg.set_henyey_greenstein(s.g)
    cfg.tau_user, cfg.mu_user, cfg.phi_user = list(taus), list(mu_d), list(phi)
    bc = cfg.bc
    bc.direct_beam_flux, bc.direct_beam_mu = s.sun_irradiance, s.mu0
    bc.isotropic_flux_top, bc.surface_albedo = s.sky_radiance, s.ground_albedo
    return np.asarray(disortpp.DisortSolver().solve(cfg).intensity)


# --- Closed forms ---------------------------------------------------------------------
def test_beer_lambert_absorbing_slab():
    """Albedo 0, no sky, black ground: no diffuse light; N_total = E exp(-tau/mu0)/(4 pi)."""
    s = slab(albedo=0.0, sky_radiance=0.0, ground_albedo=0.0, sun_irradiance=2.0, sun_elevation_deg=40.0)
    sol = D.solve(s)
    rng = np.random.default_rng(3)
    tau = rng.choice([0.0, 0.01, 2.5, 10.0], 400)
    L = sol.radiance(tau, rng.uniform(-1, 1, 400), rng.uniform(0, 360, 400))
    assert np.all(L == 0.0)
    taus = np.array([0.0, 0.5, 3.0, 10.0])
    diffuse, total = sol.mean_intensity(taus)
    direct = 2.0 * np.exp(-taus / s.mu0) / (4.0 * math.pi)
    np.testing.assert_allclose(total, direct, rtol=1e-12)
    np.testing.assert_allclose(diffuse, 0.0, atol=1e-15)
    E = sol.irradiance(taus, UP)
    np.testing.assert_allclose(E, 2.0 * s.mu0 * np.exp(-taus / s.mu0), rtol=1e-12)


@pytest.mark.parametrize("tau", [1e-3, 1e-5])
@pytest.mark.parametrize("g", [0.0, 0.7, -0.3])
def test_single_scattering_limit(g, tau):
    """Thin layer, sun only, black ground: the upwelling radiance at the top is
    ``E w p(Theta) mu0/(mu0 + mu) (1 - exp(-tau (1/mu0 + 1/mu)))`` with p the HG phase
    function normalised to 1 over the sphere (Mitsuba's), up to multiple scattering."""
    s = slab(tau=tau, albedo=0.9, g=g, sun_elevation_deg=40.0, sky_radiance=0.0, ground_albedo=0.0,
             sun_irradiance=3.0)
    sol = D.solve(s)
    mu = np.array([0.2, 0.5, s.mu0, 0.9, 1.0])  # |mu_view| of views looking down
    phi = np.array([0.0, 30.0, 90.0, 150.0, 180.0])
    M, P = np.meshgrid(mu, phi, indexing="ij")
    L = sol.radiance(0.0, -M, P)
    cos_t = -M * s.mu0 + np.sqrt(1 - M**2) * math.sqrt(1 - s.mu0**2) * np.cos(np.radians(P))
    p = (1 - g * g) / (4 * math.pi * (1 + g * g - 2 * g * cos_t) ** 1.5)
    ref = 3.0 * 0.9 * p * s.mu0 / (s.mu0 + M) * -np.expm1(-tau * (1 / s.mu0 + 1 / M))
    assert np.all(L >= ref)  # multiple scattering only adds
    np.testing.assert_allclose(L, ref, rtol=RTOL_SINGLE_PER_TAU * tau)


def test_exact_backscatter_is_continuous():
    """Looking down along the sun's own direction reversed (exact backscatter) and 0.01 deg off."""
    sol = D.solve(slab())
    mu = -sol.slab.mu0
    L = sol.radiance(2.0, np.array([mu, mu, mu + 1e-4]), np.array([0.0, 0.01, 0.0]))
    np.testing.assert_allclose(L[1:], L[0], rtol=1e-3)


def test_sun_at_a_quadrature_cosine():
    """A sun cosine equal to a double-Gauss node of the streams (cdisort refuses it;
    disortpp solves it): continuous with elevations 1e-5 deg away."""
    x, _ = np.polynomial.legendre.leggauss(32)
    elevation = math.degrees(math.asin(0.5 * (x[20] + 1.0)))
    tau, mu, phi = np.array([0.0, 2.0, 2.0, 10.0]), np.array([-0.5, 0.3, 0.7, 0.5]), np.array([0.0, 90.0, 0.0, 180.0])
    L = [D.Solution(slab(sun_elevation_deg=e)).radiance(tau, mu, phi) for e in (elevation - 1e-5, elevation,
                                                                                  elevation + 1e-5)]
    assert np.all(np.isfinite(L[1]))
    np.testing.assert_allclose(L[0], L[1], rtol=1e-6)
    np.testing.assert_allclose(L[2], L[1], rtol=1e-6)


def test_sun_side_is_brighter_for_forward_scattering():
    """Convention: phi_view = 0 looks toward the sun; with g > 0 the aureole is there."""
    sol = D.solve(slab())
    L = sol.radiance(1.0, sol.slab.mu0, np.array([0.0, 180.0]))
    assert L[0] > 2 * L[1]


# --- Adding-doubling slab R and T -----------------------------------------------------
@pytest.mark.parametrize("albedo,b,g,R,T", [
    (0.99, 10.0, 0.0, 0.7409, 0.0848),   # iadpython 0.5.3
    (0.99, 10.0, 0.85, 0.3447, 0.4784),  # iadpython 0.5.3
    (1.0, 10.0, 0.0, 0.8530, 0.1470),    # iadpython 0.5.3
    (1.0, 1.0, 0.75, 0.0787, 0.9213),    # van de Hulst (1980) table 37
    (1.0, 8.0, 0.75, 0.5064, 0.4936),    # van de Hulst (1980) table 37
])
def test_slab_reflectance_transmittance(albedo, b, g, R, T):
    """Collimated normal incidence, no sky, black ground: hemispheric integrals of the
    radiance (times mu) over E, plus the direct transmitted beam."""
    s = slab(tau=b, albedo=albedo, g=g, sun_elevation_deg=90.0, sky_radiance=0.0, ground_albedo=0.0,
             sun_irradiance=1.0)
    sol = D.solve(s)
    r = hemisphere_flux(sol, 0.0, looking_up=False)
    t = hemisphere_flux(sol, b, looking_up=True) + math.exp(-b)
    assert r == pytest.approx(R, abs=ATOL_RT) and t == pytest.approx(T, abs=ATOL_RT)
    # the irradiance quadrature and DISORT's own fluxes give the same numbers
    assert float(sol.irradiance(0.0, DOWN)) == pytest.approx(r, rel=1e-5)
    assert float(sol.irradiance(b, UP)) == pytest.approx(t, rel=1e-5)
    f = sol.fluxes(np.array([0.0, b]))
    assert f["up"][0] == pytest.approx(r, rel=1e-5) and f["down"][1] + f["direct"][1] == pytest.approx(t, rel=1e-5)


def test_slab_rt_against_iadpython():
    """One more case computed here by adding-doubling (iadpython, quad_pts 16)."""
    iad = pytest.importorskip("iadpython")
    albedo, b, g = 0.95, 2.0, 0.5
    R, T, *_ = iad.Sample(a=albedo, b=b, g=g, n=1.0, n_above=1.0, n_below=1.0, quad_pts=16).rt()
    sol = D.solve(slab(tau=b, albedo=albedo, g=g, sun_elevation_deg=90.0, sky_radiance=0.0, ground_albedo=0.0))
    assert hemisphere_flux(sol, 0.0, False) == pytest.approx(float(R), abs=ATOL_RT)
    assert hemisphere_flux(sol, b, True) + math.exp(-b) == pytest.approx(float(T), abs=ATOL_RT)


@pytest.mark.parametrize("elevation", [15.0, 50.0, 90.0])
def test_energy_conservation_at_albedo_one(elevation):
    """No absorption, black ground, no sky: R + T = 1."""
    s = slab(tau=5.0, albedo=1.0, g=0.7, sun_elevation_deg=elevation, sky_radiance=0.0, ground_albedo=0.0)
    sol = D.solve(s)
    r = hemisphere_flux(sol, 0.0, False)
    t = hemisphere_flux(sol, 5.0, True) + s.mu0 * math.exp(-5.0 / s.mu0)
    assert r + t == pytest.approx(s.mu0, abs=ATOL_ENERGY)


# --- The table against the solver -----------------------------------------------------
@pytest.mark.parametrize("s", [slab(), slab(tau=1000.0, albedo=1.0, g=0.7, sun_elevation_deg=10.0,
                                            sky_radiance=0.05, ground_albedo=0.3)], ids=["tau10", "tau1000"])
def test_table_matches_solver_at_other_directions(s):
    """Radiance at directions off the module's (mu, phi) table, near boundaries and at
    grazing angles included, against disortpp asked for exactly those directions."""
    sol = D.Solution(s)
    rng = np.random.default_rng(5)
    taus = [0.0, 1e-3, 1.0, s.tau / 2, s.tau - 0.01, s.tau]
    mu_d = np.sort(np.concatenate([rng.uniform(-1, 1, 16), -np.geomspace(1e-6, 0.1, 4),
                                   np.geomspace(1e-6, 0.1, 4), [-s.mu0]]))
    phi = np.sort(np.concatenate([rng.uniform(0, 180, 10), [0.0, 0.5, 180.0]]))
    ref = disortpp_direct(s, taus, mu_d, phi, sol.nmom)
    M, P = np.meshgrid(mu_d, phi, indexing="ij")
    for i, t in enumerate(taus):
        got = sol.radiance(t, -M, P)
        # views that leave the layer on a boundary are the boundary values, not the solver's
        keep = ~((t == 0) & (M < 0)) & ~((t == s.tau) & (M > 0))
        np.testing.assert_allclose(got[keep], ref[i][keep], rtol=RTOL_TABLE, err_msg=f"tau={t}")


def test_radiance_broadcasts_and_accepts_flat_pixels():
    sol = D.solve(slab())
    tau = np.array([0.5, 2.0])[:, None, None]
    mu = np.linspace(-1, 1, 5)[None, :, None]
    phi = np.array([0.0, 90.0, 270.0])[None, None, :]
    L = sol.radiance(tau, mu, phi)
    assert L.shape == (2, 5, 3)
    flat = sol.radiance(np.broadcast_to(tau, L.shape).ravel(), np.broadcast_to(mu, L.shape).ravel(),
                        np.broadcast_to(phi, L.shape).ravel())
    np.testing.assert_array_equal(flat, L.ravel())
    # azimuth is symmetric about the sun's plane
    np.testing.assert_allclose(L[..., 1], sol.radiance(tau[..., 0], mu[..., 0], -90.0), rtol=1e-12)


# --- Horizontal views, boundaries and albedo 1 -----------------------------------------
@pytest.mark.parametrize("tau,h", [(0.5, 1e-3), (5.0, 1e-3), (1e-3, 1e-6), (9.99, 1e-5)])
def test_horizontal_view_is_continuous_inside(tau, h):
    """mu_view = 0 lies between mu_view = -h and +h and is their mean. h = 1e-3 inside;
    near a boundary (distance d) the field changes over |mu| ~ d, so there h << d."""
    sol = D.solve(slab())
    phi = np.array([0.0, 60.0, 180.0])
    L0 = sol.radiance(tau, 0.0, phi)
    Lm, Lp = sol.radiance(tau, -h, phi), sol.radiance(tau, h, phi)
    assert np.all(np.isfinite(L0)) and np.all(L0 > 0)
    assert np.all((L0 - Lm) * (Lp - L0) >= 0)  # between its neighbours
    np.testing.assert_allclose(L0, 0.5 * (Lm + Lp), rtol=1e-5)
    np.testing.assert_allclose([Lm, Lp], [L0, L0], rtol=5e-3)
    np.testing.assert_allclose(sol.radiance(tau, 1e-9, phi), L0, rtol=1e-6)


def test_views_leaving_the_layer_on_a_boundary():
    """At the top a view with mu_view >= 0 sees the sky; at the ground mu_view <= 0 sees
    the ground's Lambertian radiance A/pi (direct + diffuse down)."""
    s = slab()
    sol = D.solve(s)
    np.testing.assert_array_equal(sol.radiance(0.0, np.array([0.0, 0.3, 1.0]), 10.0), s.sky_radiance)
    f = sol.fluxes(s.tau)
    ground = s.ground_albedo / math.pi * (f["direct"] + f["down"])
    np.testing.assert_allclose(sol.radiance(s.tau, np.array([0.0, -0.3, -1.0]), 10.0), ground, rtol=1e-12)
    # and just inside, the solver agrees with those boundary values
    assert float(sol.radiance(s.tau, 0.0, 0.0)) == pytest.approx(float(sol.radiance(s.tau - 1e-9, -0.5, 0.0)), rel=1e-6)


def test_albedo_one_is_continuous():
    """Albedo exactly 1 (dithered by the solver) against 1 - 1e-6."""
    rng = np.random.default_rng(7)
    tau, mu, phi = rng.choice([0.0, 0.1, 3.0, 10.0], 200), rng.uniform(-1, 1, 200), rng.uniform(0, 180, 200)
    L1 = D.solve(slab(albedo=1.0)).radiance(tau, mu, phi)
    L2 = D.solve(slab(albedo=1.0 - 1e-6)).radiance(tau, mu, phi)
    assert np.all(np.isfinite(L1))
    assert np.all(L1 >= L2)
    np.testing.assert_allclose(L1, L2, rtol=1e-4)


# --- Mean intensity and irradiance ------------------------------------------------------
@pytest.mark.parametrize("tau", [0.0, 0.3, 10.0])
def test_mean_intensity_is_the_average_radiance(tau):
    """N_diffuse = (1/4 pi) int L dOmega (quadrature of the radiance), and total - diffuse
    is the exact direct beam E exp(-tau/mu0) / (4 pi)."""
    s = slab()
    sol = D.solve(s)
    N = (hemisphere_flux_weighted(sol, tau, True) + hemisphere_flux_weighted(sol, tau, False)) / (4 * math.pi)
    diffuse, total = sol.mean_intensity(tau)
    assert float(diffuse) == pytest.approx(N, rel=1e-6)
    assert float(total - diffuse) == pytest.approx(math.exp(-tau / s.mu0) / (4 * math.pi), rel=1e-12)


def hemisphere_flux_weighted(sol, tau, looking_up, n=96):
    """``int L dOmega`` over one hemisphere (no cosine weight)."""
    x, w = np.polynomial.legendre.leggauss(n)
    mu = 0.5 * (x + 1.0)
    phi = np.arange(2 * n) * (360.0 / (2 * n))
    M, P = np.meshgrid(mu if looking_up else -mu, phi, indexing="ij")
    return float(np.sum(sol.radiance(tau, M, P) * (0.5 * w)[:, None]) * (2 * math.pi / (2 * n)))


def test_irradiance_of_an_isotropic_sky():
    """Sky only over an absorbing layer on a black ground: at the top an upward normal
    sees pi L_sky and a vertical one pi/2 L_sky; at depth tau the upward normal sees the
    transmitted sky 2 pi L_sky E_3(tau) (exponential integral)."""
    s = slab(albedo=0.0, sun_irradiance=0.0, sky_radiance=0.7, ground_albedo=0.0)
    sol = D.solve(s)
    assert float(sol.irradiance(0.0, UP)) == pytest.approx(math.pi * 0.7, rel=1e-12)
    # (the vertical normal is the quadrature's hardest case: sqrt(1 - mu^2) at mu = 1)
    assert float(sol.irradiance(0.0, [1.0, 0.0, 0.0])) == pytest.approx(math.pi / 2 * 0.7, rel=1e-5)
    for tau in (0.1, 1.0, 3.0):
        assert float(sol.irradiance(tau, UP)) == pytest.approx(2 * math.pi * 0.7 * expn(3, tau), rel=1e-6)
    # with scattering the upward normal at the top still sees exactly the sky
    assert float(D.solve(slab(sun_irradiance=0.0, sky_radiance=0.7)).irradiance(0.0, UP)) == pytest.approx(
        math.pi * 0.7, rel=1e-12)


@pytest.mark.parametrize("tau", [0.0, 0.3, 10.0])
def test_irradiance_quadrature_converges(tau):
    """Order n and 2n agree (n = IRRADIANCE_ORDER), for tilted normals on both sides of the
    horizon and of the sun; up and down normals match DISORT's hemispheric fluxes."""
    s = slab()
    sol = D.solve(s)
    normals = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0.6, 0, 0.8],
                        [-0.3, 0.5, -0.81], [0.1, 0.2, 0.97]], dtype=float)
    n = D.IRRADIANCE_ORDER
    E1 = sol.irradiance(tau, normals, order=n)
    E2 = sol.irradiance(tau, normals, order=2 * n)
    np.testing.assert_allclose(E1, E2, rtol=RTOL_QUADRATURE)
    f = sol.fluxes(tau)
    assert E2[0] == pytest.approx(float(f["direct"] + f["down"]), rel=1e-6)
    assert E2[1] == pytest.approx(float(f["up"]), rel=1e-6)


def test_irradiance_broadcasts_and_includes_the_sun():
    s = slab()
    sol = D.solve(s)
    E = sol.irradiance(np.array([[1.0], [2.0]]), np.array([[0, 0, 2.0], [0, 0, -1.0]]))  # unnormalised ok
    assert E.shape == (2, 2)
    sun = np.array([math.cos(math.radians(30)), 0, math.sin(math.radians(30))])
    facing, away = sol.irradiance(1.0, np.stack([sun, -sun]))
    diffuse_facing = facing - math.exp(-1.0 / s.mu0)
    assert 0 < diffuse_facing < facing and away > 0


# --- Validation and provenance -----------------------------------------------------------
@pytest.mark.parametrize("field,value", [
    ("tau", -1.0), ("tau", math.inf), ("tau", math.nan), ("albedo", 1.01), ("albedo", -0.1),
    ("g", 1.0), ("g", -1.0), ("sun_elevation_deg", 0.0), ("sun_elevation_deg", 90.5),
    ("sun_irradiance", -1.0), ("sky_radiance", -0.1), ("ground_albedo", 1.5), ("streams", 5), ("streams", 2),
    ("streams", 64.0),
])
def test_bad_slab_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"Slab.{field}="):
        slab(**{field: value})


def test_bad_queries_raise():
    sol = D.solve(slab())
    with pytest.raises(ValueError, match="tau="):
        sol.radiance(10.5, 0.5, 0.0)
    with pytest.raises(ValueError, match="tau="):
        sol.mean_intensity(-0.1)
    with pytest.raises(ValueError, match="mu_view="):
        sol.radiance(1.0, 1.5, 0.0)
    with pytest.raises(ValueError, match="normal"):
        sol.irradiance(1.0, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="order="):
        sol.irradiance(1.0, UP, order=1)


def test_metadata_and_cache():
    s = slab()
    sol = D.solve(s)
    assert D.solve(slab()) is sol
    meta = sol.metadata()
    assert meta["solver"] == "disortpp" and meta["streams"] == 64 and meta["delta_m"]
    assert meta["version"] == D.solver_version() and "Nakajima" in meta["intensity_correction"]
    assert D.radiance(s, 1.0, 0.2, 0.0) == sol.radiance(1.0, 0.2, 0.0)
    assert D.mean_intensity(s, 1.0)[0] == sol.mean_intensity(1.0)[0]
    assert D.irradiance(s, 1.0, UP) == sol.irradiance(1.0, UP)
