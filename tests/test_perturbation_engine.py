"""The perturbation engine (``--engine perturbation``, docs/PHYSICS.md 15.9): the Dr.Jit walk
against the haze integrator on patchy haze, an exact check free of the path tracer, and
the check's power against a source term scaled by 0.9; with panels (15.11): the zeroth order
against ``--engine disort``'s panel formula and per-pixel agreement with the haze integrator
on ``inside`` and ``above_down``, with the surface source's power.

All comparisons use :func:`analysis.agreement.compare` on channel 0 only: the scenes are
grey, the three channels are one value (counting them thrice would narrow the chi^2 band
by sqrt(3)). The tables are the coarse tested grid (:data:`COARSE`; its bias, 15.8, is
~1e-4 of the pixel, far under these tests' noise).
"""

from __future__ import annotations

import numpy as np
import pytest

from analysis import exr
from analysis.agreement import compare, mean_and_variance
from analysis.perturbation.field import FieldResolution
from hazestudy.engines import perturbation as P
from hazestudy.engines.errors import EngineError
from hazestudy.scenes import resolve

#: The coarse grid of tests/test_perturbation_field.py (builds in ~4 s).
COARSE = FieldResolution(33, 25, 37, 32, 32)
#: Film [px], passes; the exact check's medium is THICKER x the slab's extinction.
FILM, PASSES, THICKER = 16, 8, 1.3
#: Samples per pass: against the haze integrator (both), and in the exact check.
SPP_HAZE, SPP_EXACT = 32, 256
#: The power test's scale of one source term.
SCALE = 0.9
#: Zeroth-order check: samples per pixel (one pass) and the tolerance on the median panel
#: pixel's |panel term - disort's| / pixel (footprint sampling ~1e-4 at 256 spp, the tables' below: 15.11) [1].
ZEROTH_SPP, ZEROTH_TOL = 256, 5e-4
#: The haze integrator's samples per pass on the panel scene (15.11: skewed at 32).
PANEL_SPP_HAZE = 256
#: ``above_down``'s mean free path in its panel test [m]: tau 2, so its ground targets show
#: (at the default tau 10 they are exp(-10) of the pixel).
THIN_MFP = 50.0


def _scene(**over):
    return resolve("inside", {"width": FILM, "height": FILM, "target_rows": 0, **over})


def _passes(mi, scene, integrator, seed, spp):
    stack = np.stack([P.render_pass(mi, scene, integrator, seed + k, spp) for k in range(PASSES)])[..., 0]
    return mean_and_variance(stack)


def _agreement(ref, img):
    return compare(ref[0], ref[1], PASSES, img[0], img[1], PASSES)


def test_refuses_panels_above_the_layer():
    with pytest.raises(EngineError, match="panels above the layer"):
        P.check_scene(resolve("above", {"width": FILM, "height": FILM}))
    P.check_scene(resolve("inside", {"width": FILM, "height": FILM}))  # panels in the layer: covered


def _panel_pixels(spec) -> np.ndarray:
    mask = np.zeros(spec.film_size[::-1], dtype=bool)
    for t in spec.targets:
        x0, x1, y0, y1 = t["pixels"]
        mask[y0:y1, x0:x1] = True
    return mask


@pytest.fixture(scope="module")
def zeroth(mi):
    """15.5: the zeroth-order score (the panels' surface source carried by extinction alone)
    against ``--engine disort``'s image on ``inside`` with its panels: per panel pixel, the
    panel term ``L - L(no panels)`` of each (the same sensor rays within each engine, so the
    pixel footprint's sampling cancels) relative to disort's pixel."""
    from hazestudy.engines import disort as D

    spec = resolve("inside", {"width": FILM, "height": FILM})
    bare = resolve("inside", {"width": FILM, "height": FILM, "target_rows": 0})
    mask = _panel_pixels(spec)
    ref = D.image(spec)[..., 0]
    ref_term = ref - D.image(bare)[..., 0]
    scene = spec.load("haze", spp=ZEROTH_SPP, max_depth=-1, rr_depth=1000)
    bare_scene = bare.load("haze", spp=ZEROTH_SPP, max_depth=-1, rr_depth=1000)
    no_panels = P.render_pass(mi, bare_scene, P.make_integrator(mi, bare, bare_scene, COARSE, zeroth_order=1),
                              1, ZEROTH_SPP)[..., 0]

    def run(**scales):
        img = P.render_pass(mi, scene, P.make_integrator(mi, spec, scene, COARSE, zeroth_order=1, **scales),
                            1, ZEROTH_SPP)[..., 0]
        return np.abs((img - no_panels) - ref_term)[mask] / ref[mask]
    return run


@pytest.mark.slow
def test_zeroth_order_is_the_disort_panel_formula(zeroth):
    err = zeroth()
    assert np.median(err) < ZEROTH_TOL, f"median {np.median(err):.2e}, max {err.max():.2e}"


@pytest.mark.slow
def test_zeroth_order_power_surface_scaled(zeroth):
    """The same check fails when the surface source is scaled by 0.9."""
    err = zeroth(surface_scale=SCALE)
    assert np.median(err) > 3 * ZEROTH_TOL, f"median {np.median(err):.2e}"


@pytest.mark.slow
@pytest.mark.parametrize("kind, over, power", [("inside", {}, True), ("above_down", {"mfp": THIN_MFP}, False)])
def test_agrees_with_haze_on_panels(mi, kind, over, power):
    """A scene with its panels (plane-parallel haze: dL is the panels' alone): per-pixel
    agreement with the haze integrator, whose passes need PANEL_SPP_HAZE samples each (its
    skew at fewer: 15.11). On ``inside`` the surface source scaled by 0.9 disagrees; on
    ``above_down`` (thinned to tau 2 so the ground targets show) that change, -0.6 % of the
    image, is under this comparison's power (its zeroth order has it, 15.11)."""
    spec = resolve(kind, {"width": FILM, "height": FILM, **over})
    scene = spec.load("haze", spp=PANEL_SPP_HAZE, max_depth=-1, rr_depth=1000)
    haze = mean_and_variance(np.stack([np.array(mi.render(scene, seed=100 + k, spp=PANEL_SPP_HAZE))[..., 0]
                                       for k in range(PASSES)]))
    result = _agreement(haze, _passes(mi, scene, P.make_integrator(mi, spec, scene, COARSE), 300, SPP_HAZE))
    assert result.ok, str(result)
    if power:
        scaled = _agreement(haze, _passes(mi, scene, P.make_integrator(mi, spec, scene, COARSE,
                                                                         surface_scale=SCALE), 300, SPP_HAZE))
        assert not scaled.ok, str(scaled)


@pytest.mark.slow
def test_agrees_with_haze_integrator(mi):
    """Patchy haze, amplitude 0.3, eye inside (no panels): per-pixel agreement."""
    spec = _scene(noise_amplitude=0.3)
    scene = spec.load("haze", spp=SPP_HAZE, max_depth=-1, rr_depth=1000)
    haze = mean_and_variance(np.stack([np.array(mi.render(scene, seed=100 + k, spp=SPP_HAZE))[..., 0]
                                       for k in range(PASSES)]))
    pert = _passes(mi, scene, P.make_integrator(mi, spec, scene, COARSE), 300, SPP_HAZE)
    result = _agreement(haze, pert)
    assert result.ok, str(result)


@pytest.fixture(scope="module")
def exact(mi):
    """In a medium THICKER x the slab's, ``L0_d + dL`` (the slab's tables) must be the
    thicker slab's ``L0_d`` (its own tables, no walk) at the same sensor rays."""
    thin = _scene()
    thick = _scene(mfp=float(thin.params["mfp"][0]) / THICKER)
    scene = thick.load("haze", spp=SPP_EXACT, max_depth=-1, rr_depth=1000)
    ref = _passes(mi, scene, P.make_integrator(mi, thick, scene, COARSE, volume_scale=0.0, sun_scale=0.0), 100, 16)

    def run(**scales):
        return _agreement(ref, _passes(mi, scene, P.make_integrator(mi, thick, scene, COARSE, slab=thin, **scales),
                                       200, SPP_EXACT))
    return run


@pytest.mark.slow
def test_exact_thicker_slab(exact):
    result = exact()
    assert result.ok, str(result)


@pytest.mark.slow
@pytest.mark.parametrize("term", ["volume_scale", "sun_scale"])
def test_power_one_term_scaled(exact, term):
    """The exact check fails when the volume score or the sun's T - T0 is scaled by 0.9."""
    result = exact(**{term: SCALE})
    assert not result.ok and not result.no_bias, str(result)


@pytest.mark.slow
def test_render_file_layout(tmp_path):
    """The engine's EXR: mean, variance, the passes, the path tracer's header fields."""
    spec = resolve("inside_up", {"width": 4, "height": 4, "noise_amplitude": 0.3})
    path = P.render(spec, spp=2, passes=2, out=tmp_path, resolution=COARSE, partial_dir=tmp_path)
    layers, meta = exr.read_exr(path)
    assert sorted(layers) == ["", "pass.0", "pass.1", "var"]
    assert meta["integrator"]["type"] == "perturbation" and meta["passes"] == 2 and meta["digest"]
    assert P.render(spec, spp=2, passes=2, out=tmp_path, resolution=COARSE, partial_dir=tmp_path) == path


# --- density files (15.13) -----------------------------------------------------------------
#: The lognormal file's coefficient of variation, correlation length [m], period [m] and
#: mean (not 1: the slab of L0 is the field's mean, :func:`~hazestudy.engines.perturbation.reference_physics`).
FILE_CV, FILE_ELL, FILE_PERIOD, FILE_MEAN = 0.5, 15.0, 60.0, 1.2


def _file_scene(tmp_path, data, **over):
    path = tmp_path / "density.npy"
    np.save(path, data.astype(np.float32))
    return _scene(density_file=str(path), **over)


def test_reference_physics_is_the_fields_mean(tmp_path, mi):
    """L0's slab is the scene's with its extinction times the file's voxel mean; without a
    file it is the scene's; a field of mean 0 has no slab to perturb (one line)."""
    from plugins.haze_integrator import find_slab

    spec = _file_scene(tmp_path, np.full((4, 4, 4), 1.3))
    phys = P.check_scene(spec)
    ref = P.reference_physics(phys, find_slab(spec.load("haze", spp=1)))
    np.testing.assert_allclose(ref.mfp, np.asarray(phys.mfp) / 1.3, rtol=1e-6)
    bare = _scene()
    phys_bare = P.check_scene(bare)
    assert P.reference_physics(phys_bare, find_slab(bare.load("haze", spp=1))) is phys_bare
    zero = _file_scene(tmp_path, np.zeros((4, 4, 4)))
    with pytest.raises(EngineError, match="mean is 0"):
        P.reference_physics(P.check_scene(zero), find_slab(zero.load("haze", spp=1)))


@pytest.fixture(scope="module")
def constant_file(mi, tmp_path_factory):
    """A constant density file THICKER over the box: its own slab's ``L0_d`` (no walk) is exact."""
    tmp = tmp_path_factory.mktemp("constant")
    spec = _file_scene(tmp, np.full((4, 4, 4), THICKER))
    thick = _scene(mfp=float(_scene().params["mfp"][0]) / THICKER)
    thick_scene = thick.load("haze", spp=SPP_EXACT, max_depth=-1, rr_depth=1000)
    ref = _passes(mi, thick_scene, P.make_integrator(mi, thick, thick_scene, COARSE, volume_scale=0.0, sun_scale=0.0),
                  100, 16)
    return spec, spec.load("haze", spp=SPP_EXACT, max_depth=-1, rr_depth=1000), ref


@pytest.mark.slow
def test_constant_file_with_its_mean_slab_leaves_nothing_to_perturb(mi, constant_file):
    """With the file's mean as L0's slab the walk of a constant field scores nothing: the
    same sensor rays give the image of the walk switched off (its only noise is the pixel
    footprint's), and it agrees with the thicker slab's L0."""
    spec, scene, ref = constant_file
    img = _passes(mi, scene, P.make_integrator(mi, spec, scene, COARSE), 300, 16)
    off = _passes(mi, scene, P.make_integrator(mi, spec, scene, COARSE, volume_scale=0.0, sun_scale=0.0), 300, 16)
    np.testing.assert_allclose(img[0], off[0], rtol=1e-5)
    assert _agreement(ref, img).ok


@pytest.mark.slow
@pytest.mark.parametrize("scales, ok", [({}, True), ({"volume_scale": SCALE}, False), ({"sun_scale": SCALE}, False)])
def test_constant_file_exact_on_the_thin_slab(mi, constant_file, scales, ok):
    """The same file walked on the thinner slab's L0 (the file's lookup, majorant and residual
    bound from its voxels): L0 + dL is the thicker slab's L0; it fails with the volume score
    or the sun's T - T0 scaled by 0.9."""
    spec, scene, ref = constant_file
    result = _agreement(ref, _passes(mi, scene, P.make_integrator(mi, spec, scene, COARSE, slab=_scene(), **scales),
                                     200, SPP_EXACT))
    assert result.ok == ok, str(result)


@pytest.mark.slow
def test_lognormal_file_agrees_with_haze_integrator(mi, tmp_path):
    """A periodic lognormal file (CV 0.5, mean 1.2), eye inside, no panels: per-pixel
    agreement with the haze integrator (its residual ratio tracking on the file)."""
    from analysis import fields

    data = fields.lognormal((8, 16, 16), (100 / 8, FILE_PERIOD / 16, FILE_PERIOD / 16), FILE_CV, FILE_ELL, 5)
    spec = _file_scene(tmp_path, data * FILE_MEAN, density_period=f"{FILE_PERIOD:g},{FILE_PERIOD:g}")
    scene = spec.load("haze", spp=SPP_HAZE, max_depth=-1, rr_depth=1000)
    haze = mean_and_variance(np.stack([np.array(mi.render(scene, seed=100 + k, spp=SPP_HAZE))[..., 0]
                                       for k in range(PASSES)]))
    result = _agreement(haze, _passes(mi, scene, P.make_integrator(mi, spec, scene, COARSE), 300, SPP_HAZE))
    assert result.ok, str(result)
