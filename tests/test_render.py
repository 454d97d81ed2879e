"""``hazestudy render``: tiny renders, statistics of the variance image, cache, resume, probe."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from scipy.special import expn

from analysis.exr import read_exr
from analysis.profile import probe_profile
from hazestudy.engines import pathtracer as R
from hazestudy import scenes

TINY = {"width": 8, "height": 8}
#: A light scene (optical thickness 3) for the statistical tests.
LIGHT = {"h": 30, "eye_z": 10, "width": 16, "height": 16}


def _render(spec, tmp_path, **kw):
    kw.setdefault("spp", 2)
    kw.setdefault("passes", 2)
    kw.setdefault("seed", 0)
    return R.render(spec, out=kw.pop("out", tmp_path / "renders"), partial_dir=tmp_path / "partial",
                    stream=io.StringIO(), **kw)


@pytest.mark.parametrize("integrator", scenes.INTEGRATORS)
@pytest.mark.parametrize("kind", list(scenes.KINDS))
def test_every_kind_renders_finite_nonnegative(kind, integrator, tmp_path):
    sizes = {"width": 8, "height": 2} if kind == "probe" else TINY
    spec = scenes.resolve(kind, sizes)
    path = _render(spec, tmp_path, integrator=integrator)
    layers, meta = read_exr(path)
    img, var = layers[""], layers["var"]
    assert img.shape == (spec.film_size[1], spec.film_size[0], 3) == var.shape
    assert np.all(np.isfinite(img)) and np.all(img >= 0) and np.all(var >= 0)
    assert img.mean() > 0
    assert meta["scene"] == kind and meta["spp"] == 2 and meta["passes"] == 2 and meta["seeds"] == [0, 1]
    assert meta["integrator"] == {"type": integrator, "max_depth": -1, "rr_depth": 1000}  # the header names it
    assert meta["threads"] == R.C.RENDER_THREADS
    settings = R.render_settings(2, 2, 0, integrator=integrator)
    assert meta["params"] == spec.params and meta["digest"] == spec.digest(settings)
    assert len(meta["pass_times_s"]) == 2 and meta["wall_time_s"] > 0
    assert meta["mitsuba"] and meta["drjit"] and meta["llvm"]
    assert path.name == f"{kind}-{meta['digest'][:12]}.exr"


def test_same_seed_identical_different_seeds_consistent_with_variance(tmp_path):
    spec = scenes.resolve("inside", LIGHT)
    a = read_exr(_render(spec, tmp_path / "a", spp=4, passes=8, seed=0))[0]
    a2 = read_exr(_render(spec, tmp_path / "a2", spp=4, passes=8, seed=0))[0]
    b = read_exr(_render(spec, tmp_path / "b", spp=4, passes=8, seed=100))[0]
    assert np.array_equal(a[""], a2[""])
    assert not np.array_equal(a[""], b[""])
    # z of the difference of two independent means; the grey scene makes channels
    # equal, so use one channel (256 independent pixels)
    z = ((a[""] - b[""]) / np.sqrt(a["var"] + b["var"]))[..., 1].ravel()
    n = z.size
    assert abs(z.mean()) < 4 / math.sqrt(n)
    # median |z|: 0.674 for a normal, ~0.69 for the t-like ratio with 14 degrees of freedom;
    # a variance off by the factor K = 8 would give ~0.24 or ~1.9. Its standard error is ~0.05.
    assert abs(np.median(np.abs(z)) - 0.69) < 0.2


def test_cache_reuse_and_force(tmp_path, monkeypatch):
    calls = []
    real = R._render_pass
    monkeypatch.setattr(R, "_render_pass", lambda *a: calls.append(a[2]) or real(*a))
    spec = scenes.resolve("above", TINY)
    p1 = _render(spec, tmp_path)
    assert calls == [0, 1]
    stream = io.StringIO()
    p2 = R.render(spec, spp=2, passes=2, seed=0, out=tmp_path / "renders", partial_dir=tmp_path / "partial",
                  stream=stream)
    assert p2 == p1 and calls == [0, 1] and "reusing" in stream.getvalue()
    _render(spec, tmp_path, force=True)
    assert calls == [0, 1, 0, 1]
    _render(spec, tmp_path, seed=5)  # other settings: another file
    assert calls[-2:] == [5, 6] and len(list((tmp_path / "renders").glob("*.exr"))) == 2


def test_interrupted_render_leaves_no_file_and_resumes(tmp_path, monkeypatch):
    spec = scenes.resolve("above", TINY)
    full = read_exr(_render(spec, tmp_path / "ref", passes=3))[0]
    real = R._render_pass
    calls = []

    def interrupt_second(*a):
        calls.append(a[2])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a)

    monkeypatch.setattr(R, "_render_pass", interrupt_second)
    with pytest.raises(KeyboardInterrupt):
        _render(spec, tmp_path, passes=3)
    assert not list((tmp_path / "renders").glob("*.exr")) if (tmp_path / "renders").exists() else True
    assert len(list((tmp_path / "partial").glob("*.npz"))) == 1

    calls.clear()
    monkeypatch.setattr(R, "_render_pass", lambda *a: calls.append(a[2]) or real(*a))
    path = _render(spec, tmp_path, passes=3)
    assert calls == [1, 2]  # pass 0 came from the partial file
    resumed, meta = read_exr(path)
    assert len(meta["pass_times_s"]) == 3
    np.testing.assert_array_equal(resumed[""], full[""])
    np.testing.assert_array_equal(resumed["var"], full["var"])
    assert not list((tmp_path / "partial").glob("*.npz"))


def test_probe_matches_pure_absorber_under_uniform_sky(tmp_path):
    """albedo 0, black ground, no sun, sky L: N(z) = L/2 * E_2(sigma_t (h - z)) exactly
    (upward rays see the sky through the slab, downward rays the black ground)."""
    h, mfp, sky = 2.0, 2.0, 1.5
    depths = [0.2, 1.0, 1.8]
    spec = scenes.resolve("probe", {"h": h, "mfp": mfp, "albedo": 0, "ground_albedo": 0, "sun_irradiance": 0,
                                    "sky_radiance": sky, "extent": 50, "probe_depths": ",".join(map(str, depths)),
                                    "width": 32, "height": 8})
    layers, meta = read_exr(_render(spec, tmp_path, spp=16, passes=4))
    prof = probe_profile(layers, meta)
    want = np.array([sky / 2 * expn(2, d / mfp) for d in depths])
    z = (prof["N"][:, 0] - want) / np.sqrt(prof["N_var"][:, 0])
    assert np.all(np.abs(z) < 4), (prof["N"][:, 0], want, z)
    assert np.all(prof["direct_sun"] == 0)
