"""A 3-D density field from a file in ``hazeslab`` (``density_file``, ``density_period``,
``density_filter``; :mod:`plugins.density_field`, :mod:`plugins.field_tracking`).

Bad files are refused in one line through ``hazestudy render``; the lookup follows
``gridvolume``'s voxel convention (against an independent reimplementation and against
Dr.Jit's own ``Texture3f``, the code ``gridvolume`` runs); the coarse bounds bound it; the
trackers' flights and transmittance match quadrature, a long shadow ray's estimate stays in
float32's range (no NaN at the default box); and renders: a tiled field against
the same field written out over the periods, a constant field against the smooth slab,
the ``haze`` integrator against ``volpath`` (and a tracker 10 % off fails that test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, ndimage

from hazestudy.checks import integrator_check as ic
from hazestudy.scenes import resolve
from plugins import field_tracking
from plugins.density_field import FILTERS, field_for_box, load_density
from plugins.haze_medium import extinction_field
import test_bad_inputs as bad
from tolerances import DETERMINISTIC, FLOAT32, Z_MAX, ks_bound

#: The test field's box: half-width, bottom, top [m]; its voxels (nz, ny, nx); period [m].
EXTENT, ZMIN, ZMAX = 40.0, 0.0, 30.0
SHAPE, PERIOD = (4, 6, 5), (40.0, 20.0)
#: Random points of the lookup tests [1].
POINTS = 4000
#: Film, samples per pass, passes and base seed of the test renders; the scene (a thin,
#: darkish layer: short paths, so that volpath stays affordable).
FILM, SPP, PASSES, SEED = 16, 32, 8, 5
SCENE = {"width": FILM, "height": FILM, "h": ZMAX, "eye_z": 10.0, "extent": EXTENT, "albedo": 0.8, "target_rows": 0}
#: Free flights of the tracker tests [1].
FLIGHTS = 20000


#: The one-line refusal checks and their fixtures, as tests/test_bad_inputs.py has them.
RENDER, assert_refused, results, no_work = bad.RENDER, bad.assert_refused, bad.results, bad.no_work


def _field(rng=None) -> np.ndarray:
    """A patchy field with a clear gap (zero over a third of x) and a voxel-scale texture."""
    rng = np.random.default_rng(7) if rng is None else rng
    d = rng.lognormal(0.0, 0.7, SHAPE)
    d[:, :, :2] = 0.0
    return d


@pytest.fixture()
def field_file(tmp_path):
    path = tmp_path / "field.npy"
    np.save(path, _field().astype(np.float32))
    return path


# --- Bad files and periods: one line through the CLI, before any work ----------------
def _bad(tmp_path, name):
    """A bad ``.npy`` (or not one) by name; returns its path."""
    path = tmp_path / f"{name}.npy"
    good = np.ones((2, 3, 4))
    arrays = {"ndim": np.ones((3, 4)), "int": good.astype(np.int64), "complex": good.astype(np.complex128),
              "negative": -good, "nan": np.where(np.arange(24).reshape(2, 3, 4) == 5, np.nan, good),
              "inf": np.where(np.arange(24).reshape(2, 3, 4) == 0, np.inf, good), "empty": np.ones((2, 0, 4))}
    if name == "text":
        path.write_text("not numpy")
    elif name == "npz":
        np.savez(path.with_suffix(""), d=good)
        path.with_suffix(".npz").rename(path)
    elif name != "missing":
        np.save(path, arrays[name])
    return path


@pytest.mark.parametrize("name, says", [
    ("missing", "no such file"), ("ndim", "3-D array"), ("int", "dtype int64"), ("complex", "dtype complex128"),
    ("negative", "negative"), ("nan", "not finite"), ("inf", "not finite"), ("empty", ">= 1 voxel"),
    ("text", "not a NumPy .npy file"), ("npz", ".npz archive"),
])
def test_bad_file_is_one_line_before_any_work(capsys, results, no_work, name, says):
    path = _bad(results, name)
    assert_refused(capsys, results, RENDER + ["--set", f"density_file={path}"], "density_file", says)


@pytest.mark.parametrize("sets, says", [
    (["density_period=10"], "two finite periods"), (["density_period=10,0"], "two finite periods"),
    (["density_period=10,-2"], "two finite periods"), (["density_period=10,inf"], "two finite periods"),
    (["density_period=a,b"], "two finite periods"), (["density_period=1,2,3"], "two finite periods"),
    (["density_filter=cubic"], "linear, nearest"), (["noise_amplitude=0.3"], "not both"),
])
def test_bad_period_filter_or_noise_is_one_line(capsys, results, no_work, field_file, sets, says):
    argv = RENDER + ["--set", f"density_file={field_file}"] + [a for s in sets for a in ("--set", s)]
    assert_refused(capsys, results, argv, "density_", says)


def test_period_without_a_file_is_refused(capsys, results, no_work):
    assert_refused(capsys, results, RENDER + ["--set", "density_period=10,10"], "density_period", "density_file")


# --- The lookup: gridvolume's convention ------------------------------------------------
def _reference(d, u, v, w, filt, periodic):
    """gridvolume's rule written independently: nearest by direct indexing, linear by
    scipy's ``map_coordinates`` (order 1) on the field padded by one voxel (wrapped in x, y
    when periodic, edge-extended otherwise and in z), at voxel coordinates ``u n - 0.5``."""
    nz, ny, nx = d.shape
    if filt == "nearest":
        ix, iy, iz = (np.floor(c * n).astype(int) for c, n in ((u, nx), (v, ny), (w, nz)))
        fix = (lambda i, n: np.mod(i, n)) if periodic else (lambda i, n: np.clip(i, 0, n - 1))
        return d[np.clip(iz, 0, nz - 1), fix(iy, ny), fix(ix, nx)]
    lateral = "wrap" if periodic else "edge"
    padded = np.pad(np.pad(d, ((0, 0), (1, 1), (1, 1)), mode=lateral), ((1, 1), (0, 0), (0, 0)), mode="edge")
    qx, qy = u * nx - 0.5, v * ny - 0.5
    if periodic:
        qx, qy = np.mod(qx + 0.5, nx) - 0.5, np.mod(qy + 0.5, ny) - 0.5
    qz = np.clip(w * nz - 0.5, -0.5, nz - 0.5)
    if not periodic:
        qx, qy = np.clip(qx, -0.5, nx - 0.5), np.clip(qy, -0.5, ny - 0.5)
    return ndimage.map_coordinates(padded, [qz + 1, qy + 1, qx + 1], order=1, mode="nearest")


def _points(rng, n=POINTS):
    """Random points in the box, and the box's faces, edges and corners among them."""
    x, y = rng.uniform(-EXTENT, EXTENT, (2, n))
    z = rng.uniform(ZMIN, ZMAX, n)
    k = n // 8
    x[:k] = rng.choice([-EXTENT, EXTENT], k)
    y[k:2 * k] = rng.choice([-EXTENT, EXTENT], k)
    z[2 * k:3 * k] = rng.choice([ZMIN, ZMAX], k)
    return x, y, z


@pytest.mark.parametrize("filt", FILTERS)
@pytest.mark.parametrize("period", [None, PERIOD], ids=["spans", "tiled"])
def test_lookup_is_gridvolumes_rule(filt, period):
    rng = np.random.default_rng(1)
    d = _field()
    f = field_for_box(d, EXTENT, ZMIN, ZMAX, period, filt)
    x, y, z = _points(rng)
    sx, sy = (2 * EXTENT, 2 * EXTENT) if period is None else period
    u, v, w = (x + EXTENT) / sx, (y + EXTENT) / sy, (z - ZMIN) / (ZMAX - ZMIN)
    got = f.lookup(np, x, y, z)
    assert np.max(np.abs(got - _reference(d, u, v, w, filt, period is not None))) < DETERMINISTIC * d.max()


@pytest.mark.parametrize("filt", FILTERS)
def test_lookup_matches_drjits_texture(mi, filt):
    """Against ``mi.Texture3f``, the evaluator ``gridvolume`` calls (its ``to_world`` the
    box: ``u`` as the module docstring). Tiled: wrap mode ``repeat``, with z away from the
    half-voxel strips where a Texture3f would wrap z too."""
    import drjit as dr

    rng = np.random.default_rng(2)
    d = _field().astype(np.float32)
    for period in (None, PERIOD):
        f = field_for_box(d.astype(np.float64), EXTENT, ZMIN, ZMAX, period, filt)
        x, y, z = _points(rng)
        if period is not None:
            z = rng.uniform(ZMIN + (ZMAX - ZMIN) / SHAPE[0], ZMAX - (ZMAX - ZMIN) / SHAPE[0], POINTS)
        sx, sy = (2 * EXTENT, 2 * EXTENT) if period is None else period
        tex = mi.Texture3f(mi.TensorXf(d[..., None]), use_accel=False,
                           filter_mode=dr.FilterMode.Nearest if filt == "nearest" else dr.FilterMode.Linear,
                           wrap_mode=dr.WrapMode.Clamp if period is None else dr.WrapMode.Repeat)
        uvw = mi.Point3f(*(mi.Float(c.astype(np.float32)) for c in ((x + EXTENT) / sx, (y + EXTENT) / sy,
                                                                      (z - ZMIN) / (ZMAX - ZMIN))))
        want = np.array(tex.eval(uvw)[0], dtype=np.float64)
        got = f.lookup(np, x, y, z)
        _assert_float32_close(got, want, f, x, y, z, filt)


def _assert_float32_close(got, want, f, x, y, z, filt):
    """float32 against float64: within FLOAT32 of the field's maximum for ``linear``; for
    ``nearest`` equal except at points within float32 rounding of a voxel face."""
    if filt == "linear":
        assert np.max(np.abs(got - want)) < FLOAT32 * f.max
        return
    q = [f._axis(np, c, k)[0] for k, c in enumerate((x, y, z))]
    near_face = np.any([np.abs(qk - np.round(qk)) < 1e-4 for qk in q], axis=0)
    assert np.array_equal(got[~near_face], want[~near_face])
    assert near_face.mean() < 0.5  # the faces and edges of the box, not most points


@pytest.mark.parametrize("filt", FILTERS)
def test_plugin_lookup_agrees_with_numpy(mi, field_file, filt):
    rng = np.random.default_rng(3)
    for period in ("", "40, 20"):
        medium = mi.load_dict({"type": "hazeslab", "top": ZMAX, "extent": EXTENT, "density_file": str(field_file),
                               "density_period": period, "density_filter": filt})
        x, y, z = _points(rng)
        want = np.array(medium.field_value(mi.Point3f(*(mi.Float(c.astype(np.float32)) for c in (x, y, z)))))
        x, y, z = (c.astype(np.float32).astype(np.float64) for c in (x, y, z))
        _assert_float32_close(medium.field.lookup(np, x, y, z), want, medium.field, x, y, z, filt)


@pytest.mark.parametrize("filt", FILTERS)
@pytest.mark.parametrize("block", [1, 2, 4, 99])
def test_coarse_bounds_bound_the_looked_up_field(filt, block):
    rng = np.random.default_rng(4)
    f = field_for_box(_field(), EXTENT, ZMIN, ZMAX, PERIOD, filt)
    lo, hi = f.bounds(block)
    x, y = rng.uniform(-EXTENT, EXTENT, (2, 20 * POINTS))
    z = rng.uniform(ZMIN, ZMAX, 20 * POINTS)
    cells = f.cells(block)
    idx = [np.floor((c - f.origin[k]) / (f.size[k] / cells[k])).astype(int) for k, c in enumerate((x, y, z))]
    ix, iy, iz = np.mod(idx[0], cells[0]), np.mod(idx[1], cells[1]), np.clip(idx[2], 0, cells[2] - 1)
    d = f.lookup(np, x, y, z)
    assert np.all(d >= lo[iz, iy, ix]) and np.all(d <= hi[iz, iy, ix])
    if block == 1 and filt == "nearest":  # one voxel a cell: the bounds are the voxels themselves (tight)
        assert np.all(lo == hi) and np.array_equal(hi, f.data)


def test_tiling_equals_the_field_written_out_over_the_periods():
    """Lookup of the tiled field against the field written out over 2 x 4 periods that span
    the box (the written-out one clamps within half a voxel of the box's lateral faces,
    where the tiled one wraps: those strips are left out)."""
    rng = np.random.default_rng(5)
    d = _field()
    tiled = field_for_box(d, EXTENT, ZMIN, ZMAX, PERIOD, "linear")
    explicit = field_for_box(np.tile(d, (1, 4, 2)), EXTENT, ZMIN, ZMAX, None, "linear")
    x, y, z = _points(rng)
    strip = (np.abs(np.abs(x) - EXTENT) < PERIOD[0] / SHAPE[2]) | (np.abs(np.abs(y) - EXTENT) < PERIOD[1] / SHAPE[1])
    assert np.max(np.abs(tiled.lookup(np, x, y, z) - explicit.lookup(np, x, y, z))[~strip]) < DETERMINISTIC
    assert np.any(np.abs(tiled.lookup(np, x, y, z) - explicit.lookup(np, x, y, z))[strip] > 0.01)


# --- The trackers against quadrature -----------------------------------------------------
@pytest.mark.parametrize("filt,period", [("linear", "40, 20"), ("nearest", "")], ids=["linear-tiled", "nearest"])
def test_field_free_flight_and_transmittance(mi, field_file, filt, period):
    """Delta tracking's CDF and residual ratio tracking's mean against the field's optical
    depth by quadrature, along a slanted ray through the gap and the patches."""
    from plugins.haze_tracking import SlabTracker

    medium = mi.load_dict({"type": "hazeslab", "sigma_t": 0.1, "albedo": 0.9, "profile": "exponential",
                           "scale_height": 20.0, "top": ZMAX, "extent": EXTENT, "density_file": str(field_file),
                           "density_period": period, "density_filter": filt})
    tracker = SlabTracker(mi, medium)
    o, d = np.array([-35.0, -3.0, 2.0]), np.array([0.8, 0.25, 0.35])
    d /= np.linalg.norm(d)
    length = 60.0
    s = medium.slab
    sigma = lambda r: extinction_field(*(o + r * d), 0.1, s.bottom, s.top, s.extent, s.profile, s.scale_height,
                                       s.edge_width, density=medium.field)
    kinks = _kinks(medium.field, o, d, length)
    depth = lambda t: sum(integrate.quad(sigma, a, b, epsrel=1e-10)[0]
                          for a, b in zip(*(lambda k: (k[:-1], k[1:]))(np.r_[0.0, kinks[kinks < t], t])))
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(1, FLIGHTS)
    ray = mi.Ray3f(mi.Point3f(*map(float, o)), mi.Vector3f(*map(float, d)))
    t0, t1 = mi.Float(0.0), mi.Float(length)
    collided, t, tentative, _ = tracker.field.free_flight(sampler, ray, t0, t1, mi.Bool(True))
    t = np.sort(np.array(t, dtype=np.float64)[np.array(collided)])
    grid = np.linspace(0.0, length, 9)[1:]
    cdf = np.array([1.0 - math.exp(-depth(x)) for x in grid])
    assert np.max(np.abs(np.searchsorted(t, grid) / FLIGHTS - cdf)) < ks_bound(FLIGHTS)
    tr = np.array(tracker.transmittance(sampler, ray, t0, t1, mi.Bool(True)), dtype=np.float64)[0]
    assert tr.min() >= 0.0  # weights 1 - (d - c) / r >= 0 with r >= |d - c|
    # nearest on one-voxel cells: every cell constant, the estimate exact up to float32
    exact = math.exp(-depth(length))
    assert abs(tr.mean() - exact) < Z_MAX * tr.std() / math.sqrt(FLIGHTS) + FLOAT32 * exact


#: The long shadow ray's test: box half-width and period [m]; sigma_t [1/m]; the field's
#: peak (its cells' middle control is half of it); rays [1]. The ray's optical depth under
#: the control, sigma_t (peak / 2) 2 extent = 200, underflows float32's exp; its ~200
#: weights of 2 overflow float32; their product ~e^-61 is a float32 number.
LONG_EXTENT, LONG_PERIOD, LONG_SIGMA, LONG_PEAK, LONG_RAYS = 100.0, 10.0, 1.0, 2.0, 1000
#: The lognormal field of the default box's render (analysis.fields.lognormal): voxels
#: (nz, ny, nx), spacing [m], CV [1], correlation length [m], seed; film [px].
LOGNORMAL_SHAPE, LOGNORMAL_SPACING, LOGNORMAL_CV, LOGNORMAL_LENGTH, LOGNORMAL_SEED = (4, 8, 8), (25.0, 50.0, 50.0), \
    1.0, 100.0, 3
LOGNORMAL_FILM = 8


def test_long_shadow_ray_keeps_the_weights_in_range(mi, tmp_path):
    """Residual ratio tracking along a shadow ray whose weights' product overflows float32
    while the control's factor exp(-sigma_t c R) underflows (plugins.field_tracking, "Float32
    range"; it was inf * 0 = NaN, on many of a lognormal field's pixels at the default box):
    the ray runs along a row of zero density between rows of peaks, so every weight is
    ``1 + c / r`` and the estimate is exactly ``(1 + c / r)^N exp(-sigma_t c R)`` for its
    ``N`` points, which the tracker must return in float32 (0 only where that underflows)."""
    from plugins.haze_tracking import SlabTracker

    path = tmp_path / "rows.npy"
    np.save(path, np.array([0.0, LONG_PEAK]).reshape(1, 2, 1))  # y: a clear row, a peak row
    period = LONG_PERIOD
    medium = mi.load_dict({"type": "hazeslab", "sigma_t": LONG_SIGMA, "albedo": 0.9, "profile": "uniform",
                           "top": ZMAX, "extent": LONG_EXTENT, "density_file": str(path),
                           "density_period": f"{period:g}, {period:g}"})
    tracker = SlabTracker(mi, medium)
    f = tracker.field
    c = float(np.array(f.control)[0])
    h = float(np.array(f.residual)[0]) * f.kappa
    assert np.all(np.array(f.control) == c) and c == LONG_PEAK / 2  # every cell: lo = 0, hi = peak
    # y on the clear row's voxel centres (exact in float32): the linear lookup reads it alone
    y = -LONG_EXTENT + period / 4
    assert medium.field.lookup(np, 0.0, y, 1.0) == 0.0
    ray = mi.Ray3f(mi.Point3f(-LONG_EXTENT, y + period, ZMAX / 2), mi.Vector3f(1.0, 0.0, 0.0))
    t0, t1 = mi.Float(0.0), mi.Float(2.0 * LONG_EXTENT)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(3, LONG_RAYS)
    tr, points = tracker.field.transmittance(sampler, ray, t0, t1, mi.Bool(True))
    tr, n = np.array(tr, dtype=np.float64), np.array(points, dtype=np.float64)
    log_weights, log_control = n * math.log1p(c / h), -LONG_SIGMA * c * 2.0 * LONG_EXTENT
    f32 = np.finfo(np.float32)
    # the premise: the factors alone leave float32 (most products overflow, exp underflows)
    assert np.mean(log_weights > math.log(f32.max)) > 0.9 and log_control < math.log(f32.tiny)
    log_want = log_weights + log_control
    assert np.all(np.isfinite(tr)), f"{np.sum(~np.isfinite(tr))} of {LONG_RAYS} estimates not finite"
    assert np.all(log_want[tr == 0.0] < math.log(f32.tiny))  # 0 only where the estimate underflows
    # float32 (a bound, not a fit): each of the N points and cell faces rounds a distance
    # (<= 2 extent) by at most one ulp, an error sigma c ulp in log T
    steps = n + 2.0 * LONG_EXTENT / period
    tol = steps * LONG_SIGMA * c * float(np.spacing(np.float32(2.0 * LONG_EXTENT)))
    ok = tr > 0.0
    assert np.all(np.abs(np.log(tr[ok]) - log_want[ok]) <= tol[ok]), \
        f"worst {np.max(np.abs(np.log(tr[ok]) - log_want[ok]) / tol[ok]):.3g} x the float32 bound"


def test_lognormal_field_renders_without_nan_at_the_default_box(mi, tmp_path):
    """A periodic lognormal field in the default box (half-width 2 km: horizontal shadow
    rays of optical depth ~100 under the control, the case of the test above): every pixel
    of a tiny ``haze`` render is a number (before the fix, about a third were NaN)."""
    from analysis import constants as C
    from analysis import fields

    path = tmp_path / "lognormal.npy"
    np.save(path, fields.lognormal(LOGNORMAL_SHAPE, LOGNORMAL_SPACING, LOGNORMAL_CV, LOGNORMAL_LENGTH,
                                   LOGNORMAL_SEED))
    period = LOGNORMAL_SHAPE[2] * LOGNORMAL_SPACING[2]
    spec = resolve("inside", {"width": LOGNORMAL_FILM, "height": LOGNORMAL_FILM, "target_rows": 0,
                              "extent": C.LATERAL_EXTENT_M, "density_file": str(path),
                              "density_period": f"{period:g}, {period:g}"})
    image = ic.render_spec(spec, "haze", 1, 1, SEED).passes
    assert np.all(np.isfinite(image)), f"{int(np.sum(~np.isfinite(image)))} of {image.size} pixels not finite"


def _kinks(f, o, d, length):
    """Distances along the ray where the looked-up field is not smooth: the planes of voxel
    centres (linear) or faces (nearest), for quadrature piece by piece."""
    out = []
    for k in range(3):
        if d[k] == 0.0:
            continue
        n, shift = f.shape_xyz[k], 0.5 if f.filter == "linear" else 0.0
        q0, q1 = (f._axis(np, o[k] + t * d[k], k)[0] for t in (0.0, length))
        planes = np.arange(math.floor(min(q0, q1)) - 1, math.ceil(max(q0, q1)) + 2) + shift
        out.append((f.origin[k] + planes / n * f.size[k] - o[k]) / d[k])
    t = np.concatenate(out)
    return np.sort(t[(t > 0.0) & (t < length)])


def test_field_needs_grey_extinction(mi, field_file):
    from plugins.haze_tracking import SlabTracker

    medium = mi.load_dict({"type": "hazeslab", "sigma_t": mi.ScalarColor3f(0.1, 0.2, 0.1), "top": ZMAX,
                           "extent": EXTENT, "density_file": str(field_file)})
    with pytest.raises(ValueError, match="grey"):
        SlabTracker(mi, medium)


# --- The digest ---------------------------------------------------------------------------
def test_digest_covers_the_fields_contents_not_its_path(tmp_path):
    d = _field()
    a, b, c = tmp_path / "a.npy", tmp_path / "b.npy", tmp_path / "c.npy"
    np.save(a, d)
    np.save(b, d)
    d[1, 2, 3] += 0.5
    np.save(c, d)
    key = lambda p: resolve("inside", {**SCENE, "density_file": str(p)}).digest()
    assert key(a) == key(b) != key(c)
    assert key(a) != resolve("inside", SCENE).digest()
    assert load_density(c)[1, 2, 3] == d[1, 2, 3]


# --- Renders -------------------------------------------------------------------------------
def _render(spec, integrator, seed):
    return ic.render_spec(spec, integrator, PASSES, SPP, seed)


@pytest.mark.slow
def test_tiled_field_renders_as_the_field_written_out(mi, tmp_path):
    """A field tiled with period P renders as that field written out over 2 x 4 periods
    spanning the box (the ``haze`` integrator; agreement at the study's significance)."""
    d = _field()
    np.save(tmp_path / "tile.npy", d)
    np.save(tmp_path / "explicit.npy", np.tile(d, (1, 4, 2)))
    tiled = resolve("inside", {**SCENE, "density_file": str(tmp_path / "tile.npy"),
                               "density_period": ",".join(map(str, PERIOD))})
    explicit = resolve("inside", {**SCENE, "density_file": str(tmp_path / "explicit.npy")})
    agreement = ic.compare(_render(explicit, "haze", SEED), _render(tiled, "haze", SEED + PASSES))
    assert agreement.ok, f"tiled against written out: {agreement}"


@pytest.mark.slow
def test_constant_field_renders_as_the_smooth_slab(mi, tmp_path):
    """d = c everywhere renders as the smooth slab with sigma_t c (mfp / c)."""
    c, mfp = 1.7, 10.0
    np.save(tmp_path / "c.npy", np.full(SHAPE, c))
    field = resolve("inside", {**SCENE, "mfp": mfp, "profile": "exponential", "scale_height": 20.0,
                               "density_file": str(tmp_path / "c.npy")})
    smooth = resolve("inside", {**SCENE, "mfp": mfp / c, "profile": "exponential", "scale_height": 20.0})
    agreement = ic.compare(_render(smooth, "haze", SEED), _render(field, "haze", SEED + PASSES))
    assert agreement.ok, f"constant field against the smooth slab: {agreement}"


@pytest.mark.slow
def test_haze_agrees_with_volpath_and_the_test_has_power(mi, field_file, monkeypatch):
    """The ``haze`` integrator against ``volpath`` + ``hazeslab`` on a tiled patchy field;
    then the same with the tracker's extinction scaled by 0.9: the test must fail."""
    spec = resolve("inside", {**SCENE, "density_file": str(field_file), "density_period": "40, 20"})
    ref = _render(spec, "volpath", SEED)
    agreement = ic.compare(ref, _render(spec, "haze", SEED + PASSES))
    assert agreement.ok, f"haze against volpath: {agreement}"

    init = field_tracking.FieldTracker.__init__

    def thinner(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.sigma *= 0.9

    monkeypatch.setattr(field_tracking.FieldTracker, "__init__", thinner)
    wrong = ic.compare(ref, _render(spec, "haze", SEED + PASSES))
    assert not wrong.ok, f"a tracker 10 % thin passed: {wrong}"
