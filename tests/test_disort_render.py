"""``hazestudy render --engine disort``: the noise-free discrete-ordinates images are
pixel-aligned with the path tracer's, refuse what is not plane-parallel, and agree with
Mitsuba per pixel on a small scene of each kind."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from scipy.special import expn

from analysis import agreement, disort
from analysis.exr import read_exr
from analysis.profile import probe_profile
from hazestudy.engines.geometry import compute_geometry
from analysis.metrics import channel_mean_variance
from hazestudy.engines import disort as D
from hazestudy.engines import pathtracer as R
from hazestudy import scenes
from hazestudy.cli import main as cli_main
from hazestudy.engines.renderfile import load_passes
from hazestudy.engines.geometry import box_clipped
from hazestudy.stages.pixels import exact_pixels


def _solve(spec, tmp_path):
    return D.render(spec, out=tmp_path / "renders", stream=io.StringIO())


@pytest.mark.parametrize("kind", list(scenes.KINDS))
def test_every_kind_solves_pixel_aligned_and_finite(kind, tmp_path):
    sizes = {"width": 8, "height": 2} if kind == "probe" else {"width": 10, "height": 8}
    spec = scenes.resolve(kind, sizes)
    path = _solve(spec, tmp_path)
    layers, meta = read_exr(path)
    assert layers[""].shape == (spec.film_size[1], spec.film_size[0], 3)
    assert np.all(np.isfinite(layers[""])) and np.all(layers[""] >= 0) and layers[""].mean() > 0
    assert np.all(layers["var"] == 0)
    assert meta["engine"] == "disort" and meta["solver"]["streams"] == D.STREAMS
    assert meta["solver"]["subpixel_rays"] == D.SUBPIXEL_RAYS ** 2
    assert (meta["panel_approximation"] is not None) == bool(spec.targets)
    assert meta["digest"] == spec.digest(D.render_settings())
    stream = io.StringIO()
    assert D.render(spec, out=tmp_path / "renders", stream=stream) == path and "reusing" in stream.getvalue()


def test_patchy_haze_is_refused_with_a_clear_message(tmp_path, capsys):
    spec = scenes.resolve("inside", {"noise_amplitude": 0.3, "width": 4, "height": 4})
    with pytest.raises(scenes.SceneError, match="not plane-parallel"):
        _solve(spec, tmp_path)
    code = cli_main(["render", "inside", "--engine", "disort", "--set", "noise_amplitude=0.3",
                     "--out", str(tmp_path / "x.exr")])
    assert code == 2 and "not plane-parallel" in capsys.readouterr().err
    assert not (tmp_path / "x.exr").exists()


def test_pure_absorber_probe_is_the_closed_form(tmp_path):
    """albedo 0, black ground, no sun, sky L: N(z) = L/2 E_2(sigma_t (h - z)) exactly."""
    h, mfp, sky = 2.0, 2.0, 1.5
    depths = [0.2, 1.0, 1.8]
    spec = scenes.resolve("probe", {"h": h, "mfp": mfp, "albedo": 0, "ground_albedo": 0, "sun_irradiance": 0,
                                    "sky_radiance": sky, "probe_depths": ",".join(map(str, depths)),
                                    "width": 2, "height": 1})
    layers, meta = read_exr(_solve(spec, tmp_path))
    prof = probe_profile(layers, meta)
    want = np.array([sky / 2 * expn(2, d / mfp) for d in depths])
    np.testing.assert_allclose(prof["N"][:, 0], want, rtol=1e-4)


def test_equal_optical_thickness_gives_the_same_image_from_above(tmp_path):
    """The transfer depends on height only through tau: an exponential slab of the same
    total optical thickness looks the same from above (ground targets included)."""
    H, h = 50.0, 100.0
    mfp_exp = H * (1 - math.exp(-h / H)) / 10.0  # tau = 10, as the uniform default
    base = {"width": 12, "height": 12}
    a = read_exr(_solve(scenes.resolve("above_down", base), tmp_path / "a"))[0][""]
    b = read_exr(_solve(scenes.resolve("above_down", {**base, "profile": "exponential", "scale_height": H,
                                                      "mfp": mfp_exp}), tmp_path / "b"))[0][""]
    np.testing.assert_allclose(a, b, rtol=2e-4)


def test_panel_terms_interpolation_matches_exact_depths():
    slab = disort.Slab(tau=10.0, albedo=0.99, g=0.7, sun_elevation_deg=45.0, sun_irradiance=1.0, sky_radiance=0.05,
                       ground_albedo=0.3)
    sol = disort.solve(slab)
    rng = np.random.default_rng(0)
    tau = rng.uniform(7.0, 9.0, 60)
    mu = rng.uniform(-0.2, 0.2, 60)
    phi = rng.uniform(0, 180, 60)
    n = np.broadcast_to(np.array([-1.0, 0.0, 0.0]), (60, 3))
    E, I = D.panel_terms(sol, tau, mu, phi, n)
    np.testing.assert_allclose(E, sol.irradiance(tau, n), rtol=1e-5)
    np.testing.assert_allclose(I, sol.radiance(tau, mu, phi), rtol=1e-5)


# --------------------------------------------------------------------- Mitsuba agrees
AGREE = {
    "inside_up": {"view_elevation": 10, "h": 30, "eye_z": 15},
    "above_down": {"view_elevation": -30, "h": 30, "target_rows": 1, "target_columns": 1},
    "probe": {"h": 30, "probe_depths": "1,5,15", "width": 16, "height": 4},
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(AGREE))
def test_mitsuba_agrees_per_pixel(kind, tmp_path):
    """Mitsuba's mean against the discrete-ordinates image with the study's agreement test
    (:func:`analysis.agreement.compare`: chi^2 of the z-scores from 16 passes' variances and
    the mean relative difference, at its stated significance) on the pixels where the
    latter is exact; a 5 % bias at this noise would move mean(z) by ~1 and fail both."""
    size = {} if kind == "probe" else {"width": 16, "height": 16}
    spec = scenes.resolve(kind, {**AGREE[kind], **size})
    layers, _ = read_exr(R.render(spec, spp=16, passes=16, seed=3, out=tmp_path / "mi",
                                  partial_dir=tmp_path / "partial", stream=io.StringIO()))
    det = read_exr(_solve(spec, tmp_path))[0][""].mean(-1)
    passes = load_passes(layers)
    var = channel_mean_variance(layers["var"], passes)
    if kind == "probe":
        sel = np.ones(det.shape, bool)
    else:
        geom = compute_geometry(spec)
        sel = exact_pixels(geom) & ~geom.mixed & ~box_clipped(spec, geom)  # the finite box: sky beyond its side
    m = layers[""].mean(-1)
    exact = sel & (var == 0)  # the sky seen through no medium: both exact
    np.testing.assert_allclose(m[exact], det[exact], rtol=1e-5)
    got = agreement.compare(det, 0.0, None, m, var, len(passes), sel)
    assert got.pixels >= 48 and got.ok, got
