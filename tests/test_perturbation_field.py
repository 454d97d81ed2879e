"""The perturbation estimator's plane-parallel tables (:mod:`analysis.perturbation.field`)
against the discrete-ordinates solver asked directly, and their Dr.Jit fetch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.corrected.table import depth_nodes, view_nodes
from analysis.perturbation import field as F

#: A coarser grid than the default (build ~4 s instead of ~15 s): its measured off-node
#: error (inside's slab, 1200 random points; the default grid's in docs/PHYSICS.md 15.7):
#: L0_d median 3.1e-4 (p95 1.3e-3, max 1.4e-2 at a grazing view just below the top),
#: j0 median 3.3e-4 (p95 1.5e-3, max 3.6e-3).
TEST_RES = F.FieldResolution(n_x=33, n_mu=25, n_phi=37, quad_mu=32, quad_phi=32)
#: Asserted: about 2x the measured medians and p95s. The depth axis dominates: 17 depths
#: instead of 33 give 2.0e-3 (p95 6.1e-3) and fail; 13 cosines per hemisphere give p95
#: 3.0e-3; 19 azimuths change nothing (3.0e-4: the field is smooth in azimuth once the
#: single-scattered sun is in closed form) [1].
MEDIAN_BOUND, P95_BOUND = 7e-4, 3e-3
#: At the nodes the table holds the solver's values (float64); the horizontal rows lie at
#: |mu| = HORIZON_MU, which the fetch's coordinate asin|mu| puts 1.5e-5 of a row off the
#: node (measured 1.3e-6 relative there, 1e-16 elsewhere) [1].
NODE_TOL = 1e-5
#: The phase quadrature at the nodes against the solver integrated in the phase's own
#: variables: measured max 3.6e-4 at the default grid (median 4e-9); 32 x 32 nodes [1].
QUAD_TOL = 2e-3
#: float32 texture against the float64 fetch [1].
TEXTURE_TOL = 2e-5


@pytest.fixture(scope="module")
def setup():
    from analysis import disort
    from analysis.corrected.physics import ScenePhysics
    from hazestudy import scenes

    physics = ScenePhysics.from_scene_params(scenes.resolve("inside", {"width": 16, "height": 16}).params)
    return physics, F.build_field(physics, TEST_RES), disort.solve(physics.slab(0))


def _nodes(fld, n, seed):
    r = fld.resolution
    rng = np.random.default_rng(seed)
    i, j, k = rng.integers(0, r.n_x, n), rng.integers(0, 2 * r.n_mu, n), rng.integers(0, r.n_phi, n)
    return i, j, k, depth_nodes(r.n_x)[i], view_nodes(r.n_mu)[j], np.linspace(0, math.pi, r.n_phi)[k]


@pytest.mark.slow
def test_tables_hold_the_solver_at_the_nodes(setup):
    """Layout and closed-form split: at table nodes L0_d is the solver's value exactly and
    j0 the solver's field integrated against the phase function."""
    physics, fld, sol = setup
    i, j, k, x, mu, phi = _nodes(fld, 200, 1)
    T = fld.tau_total[0]
    got, truth = fld.radiance(x, mu, phi)[:, 0], sol.radiance(x * T, mu, np.degrees(phi))
    assert np.max(np.abs(got - truth) / truth) < NODE_TOL
    i, j, k, x, mu, phi = _nodes(fld, 6, 2)
    ref = F.reference_in_scatter(sol, x * T, mu, phi)
    assert np.max(np.abs(fld.source[i, j, k, 0] - ref) / ref) < QUAD_TOL
    # the direct beam's source: w p(v . s) E exp(-tau / mu0), v in the sun's frame
    from analysis import disort

    e = math.radians(physics.sun_elevation_deg)
    v = np.stack([np.sqrt(1 - mu * mu) * np.cos(phi), np.sqrt(1 - mu * mu) * np.sin(phi), mu], -1)
    want = (physics.albedo[0] * disort.hg_phase(v @ [math.cos(e), 0.0, math.sin(e)], physics.g)
            * physics.sun_irradiance * np.exp(-x * T / math.sin(e)))
    s = fld.in_scatter(x, mu, phi) - fld.in_scatter(x, mu, phi, direct=False)
    assert np.allclose(s[:, 0], want, rtol=1e-12)


@pytest.mark.slow
def test_off_node_error_within_the_measured_interpolation_error(setup):
    physics, fld, _ = setup
    e = F.field_error(physics, TEST_RES, source_points=12)
    for name in ("radiance", "source"):
        a = e[name]
        assert np.median(a) < MEDIAN_BOUND and np.percentile(a, 95) < P95_BOUND, (name, np.median(a), a.max())


@pytest.mark.slow
def test_drjit_texture_fetch_matches_the_numpy_fetch(setup):
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    _, fld, _ = setup
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(0, 1, 300), [0.0, 1.0, 0.5]])
    mu = np.concatenate([rng.uniform(-1, 1, 300), [1.0, -1.0, 0.0]])
    phi = np.concatenate([rng.uniform(0, math.pi, 300), [0.0, math.pi, 1.0]])
    tex = F.textures(mi, fld)
    for name, table in (("smooth", fld.smooth), ("source", fld.source)):
        got = F.texture_fetch(mi, tex[name], fld.resolution, mi.Float(x), mi.Float(mu), mi.Float(phi))
        got = np.stack([np.array(got[c]) for c in range(3)], -1)
        want = fld._fetch(table, x, mu, phi)
        scale = np.max(np.abs(table))
        assert np.max(np.abs(got - want)) < TEXTURE_TOL * scale, name


def test_bad_resolution_is_one_line():
    with pytest.raises(ValueError, match="FieldResolution.n_mu=1"):
        F.FieldResolution(n_mu=1)


#: Uniform excess of the true extinction over the slab's: the true medium is then itself a
#: slab, tau (1 + EXCESS) T, whose field the solver gives exactly [1].
EXCESS = 0.1
#: Walks per direction of the exact check (each ~0.3 ms in numpy): the mean's noise is then
#: 9-34 % of dL (measured z -2.0 .. +1.1), and leaving out the sun's T - T0 gives z 14-28 [1].
WALKS = 1600
#: |z| bound per direction: six directions, P(any |z| > 4) ~ 4e-4 for a correct walk [1].
Z_BOUND = 4.0


@pytest.mark.slow
def test_walk_reproduces_the_thicker_slab_exactly(setup):
    """``L0_d + dL`` of the walk (docs/PHYSICS.md 15.6) in a medium ``(1 + EXCESS)`` times
    the slab's extinction equals the solver's field of the thicker slab at the eye: the
    volume source, the sun's ``T - T0`` (ratio-tracked: ``T0`` times 0 or 1) and the
    ground's difference together, to the walk's noise (z per direction)."""
    from dataclasses import replace

    from analysis import disort
    from analysis.perturbation.walk import walk

    physics, fld, sol = setup
    sig0, h, z_eye = 1.0 / physics.mfp[0], physics.layer_top, 20.0
    thick = disort.solve(replace(physics.slab(0), tau=(1 + EXCESS) * fld.tau_total[0]))
    mu = np.array([0.95, 0.6, 0.2, -0.2, -0.6, -0.95])
    phi = np.radians([10.0, 150.0, 60.0, 0.0, 100.0, 170.0])
    d = np.stack([np.sqrt(1 - mu * mu) * np.cos(phi), np.sqrt(1 - mu * mu) * np.sin(phi), mu], -1)
    # the solver's frame: x toward the sun's azimuth (0 in the study's scenes)
    assert physics.sun_azimuth_deg == 0.0
    rng = np.random.default_rng(5)
    out = walk(fld, [0.0, 0.0, z_eye], np.repeat(d, WALKS, axis=0), lambda x: np.full(len(x), (1 + EXCESS) * sig0),
               (1 + EXCESS) * sig0, EXCESS * sig0, rng)
    dL = out["dL"][:, 0].reshape(len(mu), WALKS)
    tau_eye = (h - z_eye) * sig0
    want = thick.radiance((1 + EXCESS) * tau_eye, mu, np.degrees(phi)) - sol.radiance(tau_eye, mu, np.degrees(phi))
    z = (dL.mean(axis=1) - want) / (dL.std(axis=1, ddof=1) / math.sqrt(WALKS))
    assert np.all(np.abs(z) < Z_BOUND), (z, want, dL.mean(axis=1))
