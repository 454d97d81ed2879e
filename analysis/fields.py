"""Reproducible 3-D density fields for tests and the atlas, their measured statistics, and
their lookup by Mitsuba's ``gridvolume`` convention (numpy, float64 maths).

Every generator returns a float32 array ``d[iz, iy, ix]`` (shape ``(nz, ny, nx)``) of
relative density >= 0 on a regular grid of cell spacing ``spacing = (dz, dy, dx)`` [m]
(cell centres; the arrays are what ``hazeslab``'s ``density_file`` and a ``gridvolume``
hold). Random fields are drawn from ``numpy.random.default_rng(seed)``: the same seed
gives the same array. Periodic fields are periodic over the array in all three axes.

* :func:`step`: ``c1`` for cell centres with ``x < x0``, ``c2`` beyond (a sharp edge).
* :func:`smooth_random`: ``d = 1 + a G / max|G|`` with ``G`` a periodic Gaussian field of
  autocorrelation ``exp(-(r / L)^2)``: sample mean exactly 1, range exactly
  ``[1 - a, 1 + a]`` (the extreme attained), autocorrelation that of ``G``.
* :func:`lognormal`: ``d = exp(G) / mean(exp(G))`` with ``G`` a periodic Gaussian field
  of variance ``s^2 = ln(1 + CV^2)`` and exponential autocorrelation
  ``exp(-r / l_G)``: sample mean exactly 1, coefficient of variation ``CV`` and
  autocorrelation ``rho_d(r) = (exp(s^2 rho_G(r)) - 1) / (exp(s^2) - 1)``, whose 1/e
  distance is the requested correlation length ``L`` (``l_G`` solved from it,
  :func:`lognormal_gaussian_length`). At ``CV = 1`` 6.5 % of the volume has ``d < 0.2``
  (``Phi((ln 0.2 + s^2/2) / s)``): clear gaps.

Definitions used throughout: the coefficient of variation is ``std(d) / mean(d)``
over the cells (population std, :func:`measured_cv`); the correlation length is the
distance at which the periodic autocorrelation ``<d'(x) d'(x + r)> / <d'^2>`` along an
axis first falls to ``1/e``, linearly interpolated between cells
(:func:`correlation_length`). Both are sample statistics of one finite array, so they
scatter about their targets by the field's sampling error: roughly
``sqrt(V_corr / V)`` relative, with ``V_corr ~ L^3`` the correlation volume and ``V``
the array's volume (tests/test_grid3d.py measures the scatter over seeds).

:func:`grid_lookup` evaluates an array as a ``gridvolume`` whose ``to_world`` maps the
unit cube onto the box ``[lo, lo + size]``: values at cell centres, ``linear``
(trilinear) or ``nearest`` filtering, ``clamp`` or ``repeat`` wrapping (Dr.Jit's
``Texture3f``: position ``u n - 1/2``, neighbours clamped or wrapped).
"""

from __future__ import annotations

import math

import numpy as np

#: Filters and wrap modes of :func:`grid_lookup` (``gridvolume``'s names: trilinear is linear).
FILTERS, WRAPS = ("linear", "nearest"), ("clamp", "repeat")
#: The autocorrelation level that defines the correlation length [1].
CORRELATION_LEVEL = math.exp(-1.0)


def _check_grid(shape, spacing):
    shape = tuple(int(n) for n in shape)
    spacing = tuple(float(s) for s in np.broadcast_to(spacing, 3))
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"fields: shape={shape!r} must be three positive cell counts (nz, ny, nx)")
    if not all(math.isfinite(s) and s > 0 for s in spacing):
        raise ValueError(f"fields: spacing={spacing!r} must be three lengths > 0 [m]")
    return shape, np.array(spacing)


def _wavenumbers(shape, spacing):
    """Angular wavenumbers [1/m] of the periodic grid, broadcast to ``shape``'s axes."""
    return np.meshgrid(*(2.0 * np.pi * np.fft.fftfreq(n, d) for n, d in zip(shape, spacing)), indexing="ij")


def _periodic_distance(shape, spacing):
    """Minimum-image distance [m] of every cell from cell (0, 0, 0) on the periodic grid."""
    axes = [np.minimum(np.arange(n), n - np.arange(n)) * d for n, d in zip(shape, spacing)]
    z, y, x = np.meshgrid(*axes, indexing="ij")
    return np.sqrt(x * x + y * y + z * z)


def _gaussian_field(shape, spacing, spectrum, rng):
    """Zero-mean periodic Gaussian field of the (non-negative) spectral weights ``spectrum``
    (circulant embedding), returned with sample mean 0 and sample variance 1."""
    white = np.fft.fftn(rng.standard_normal(shape))
    g = np.fft.ifftn(white * np.sqrt(np.maximum(spectrum, 0.0))).real
    g -= g.mean()
    std = g.std()
    if not std > 0:
        raise ValueError("fields: the spectrum has no power on this grid (correlation length far beyond the array?)")
    return g / std


def step(shape, spacing, x0, c1, c2) -> np.ndarray:
    """A sharp edge across x: ``c1`` where a cell centre's ``x < x0`` [m], ``c2`` beyond.

    ``x`` is measured from the array's lower face (cell ``ix`` has centre
    ``(ix + 1/2) dx``). Statistics: mean ``c1 f + c2 (1 - f)`` with ``f`` the fraction of
    columns below ``x0``; no randomness."""
    shape, spacing = _check_grid(shape, spacing)
    if not (c1 >= 0 and c2 >= 0 and math.isfinite(c1) and math.isfinite(c2)):
        raise ValueError(f"fields.step: c1={c1!r}, c2={c2!r} must be finite densities >= 0")
    xc = (np.arange(shape[2]) + 0.5) * spacing[2]
    row = np.where(xc < float(x0), float(c1), float(c2))
    return np.broadcast_to(row, shape).astype(np.float32)


def smooth_random(shape, spacing, correlation_length, amplitude, seed) -> np.ndarray:
    """Periodic, smooth, positive: ``d = 1 + a G / max|G|``, ``G`` Gaussian of
    autocorrelation ``exp(-(r / L)^2)`` (Gaussian-filtered white noise; ``L`` [m] the
    1/e distance, :data:`CORRELATION_LEVEL`).

    Statistics: sample mean exactly 1, ``min = 1 - a`` or ``max = 1 + a`` exactly (the
    other within it), autocorrelation that of ``G`` (1/e at ``L``, up to sampling error),
    standard deviation ``a / (max|G| / std G)`` (about ``a / 4`` on ~1e5 independent
    volumes). ``amplitude`` a in ``[0, 1)`` keeps ``d > 0``."""
    shape, spacing = _check_grid(shape, spacing)
    if not 0.0 <= amplitude < 1.0:
        raise ValueError(f"fields.smooth_random: amplitude={amplitude!r} must lie in [0, 1) (d > 0)")
    if not correlation_length > 0:
        raise ValueError(f"fields.smooth_random: correlation_length={correlation_length!r} must be > 0 [m]")
    k = _wavenumbers(shape, spacing)
    k2 = sum(c * c for c in k)
    # exp(-(r/L)^2) has the spectrum exp(-k^2 L^2 / 4) (up to a constant the normalisation removes)
    g = _gaussian_field(shape, spacing, np.exp(-k2 * correlation_length**2 / 4.0), np.random.default_rng(seed))
    return (1.0 + amplitude * g / np.abs(g).max()).astype(np.float32)


def lognormal_gaussian_length(cv, correlation_length) -> float:
    """``l_G`` [m] of the Gaussian field under :func:`lognormal`: its exponential
    autocorrelation ``exp(-r / l_G)`` makes ``rho_d`` fall to 1/e at ``correlation_length``."""
    s2 = math.log1p(cv * cv)
    rho_g = math.log1p(math.expm1(s2) * CORRELATION_LEVEL) / s2
    return correlation_length / -math.log(rho_g)


def lognormal(shape, spacing, cv, correlation_length, seed) -> np.ndarray:
    """Periodic lognormal field of unit mean, coefficient of variation ``cv`` and
    correlation length ``correlation_length`` [m] (1/e distance of its own
    autocorrelation); see the module docstring for the exact definitions.

    ``G`` is a periodic Gaussian field (spectral synthesis from the FFT of its
    minimum-image exponential covariance, negative spectral weights clipped) normalised
    to sample mean 0 and sample variance ``s^2 = ln(1 + cv^2)`` exactly; ``d = exp(G) /
    mean(exp(G))``. ``cv = 0`` gives ones. Targets are met up to the sampling error of
    one finite array (its scatter over seeds is a few per cent for ~1e3 correlation
    volumes)."""
    shape, spacing = _check_grid(shape, spacing)
    if not (math.isfinite(cv) and cv >= 0):
        raise ValueError(f"fields.lognormal: cv={cv!r} must be >= 0")
    if not correlation_length > 0:
        raise ValueError(f"fields.lognormal: correlation_length={correlation_length!r} must be > 0 [m]")
    if cv == 0:
        return np.ones(shape, np.float32)
    s2 = math.log1p(cv * cv)
    cov = np.exp(-_periodic_distance(shape, spacing) / lognormal_gaussian_length(cv, correlation_length))
    g = _gaussian_field(shape, spacing, np.fft.fftn(cov).real, np.random.default_rng(seed))
    d = np.exp(math.sqrt(s2) * g)
    return (d / d.mean()).astype(np.float32)


def measured_cv(d) -> float:
    """Coefficient of variation ``std(d) / mean(d)`` over all cells (population std) [1]."""
    d = np.asarray(d, dtype=np.float64)
    return float(d.std() / d.mean())


def autocorrelation(d, axis: int) -> np.ndarray:
    """Periodic autocorrelation of ``d - mean(d)`` along ``axis`` at lags ``0 .. n // 2``
    cells, averaged over the other axes, normalised to 1 at lag 0."""
    d = np.asarray(d, dtype=np.float64)
    f = np.fft.fft(d - d.mean(), axis=axis)
    acf = np.fft.ifft(f * np.conj(f), axis=axis).real
    acf = acf.mean(axis=tuple(a for a in range(d.ndim) if a != axis % d.ndim))
    return acf[: len(acf) // 2 + 1] / acf[0]


def _crossing(rho, spacing: float) -> float:
    """Distance [m] at which ``rho`` (lags 0, 1, ... cells) first falls below 1/e, linearly
    interpolated between lags (NaN if it never does)."""
    below = np.nonzero(rho < CORRELATION_LEVEL)[0]
    if not below.size:
        return float("nan")
    i = below[0]
    return float((i - 1 + (rho[i - 1] - CORRELATION_LEVEL) / (rho[i - 1] - rho[i])) * spacing)


def correlation_length(d, spacing, axes=(0, 1, 2)) -> float:
    """Mean over ``axes`` of the distance [m] at which the autocorrelation along each
    axis first falls to 1/e (linear interpolation between lags; NaN if it never does
    within half the array)."""
    spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), 3)
    return float(np.mean([_crossing(autocorrelation(d, a), spacing[a]) for a in axes]))


def expected_correlation_length(rho, shape, spacing, axes=(0, 1, 2)) -> float:
    """What :func:`correlation_length` measures on average for a field of autocorrelation
    ``rho(r)`` (a function of distance [m]) on this periodic grid: the sample
    autocorrelation is biased low by the subtraction of the sample mean, to
    ``(rho(r) - rho_bar) / (1 - rho_bar)`` with ``rho_bar`` the mean of ``rho`` over the
    grid (first order in ``rho_bar``, the correlation volume over the array's)."""
    shape, spacing = _check_grid(shape, spacing)
    rho_bar = float(np.mean(rho(_periodic_distance(shape, spacing))))
    out = []
    for a in axes:
        lags = np.arange(shape[a] // 2 + 1) * spacing[a]
        out.append(_crossing((rho(lags) - rho_bar) / (1.0 - rho_bar), spacing[a]))
    return float(np.mean(out))


def lognormal_autocorrelation(cv, correlation_length):
    """``rho_d(r)`` of :func:`lognormal` as a function of distance [m]."""
    s2 = math.log1p(cv * cv)
    length = lognormal_gaussian_length(cv, correlation_length)
    return lambda r: np.expm1(s2 * np.exp(-np.asarray(r, dtype=np.float64) / length)) / math.expm1(s2)


def smooth_random_autocorrelation(correlation_length):
    """``rho(r) = exp(-(r / L)^2)`` of :func:`smooth_random` as a function of distance [m]."""
    return lambda r: np.exp(-(np.asarray(r, dtype=np.float64) / correlation_length) ** 2)


def grid_lookup(d, lo, size, points, filter: str = "linear", wrap: str = "clamp") -> np.ndarray:
    """``d`` (nz, ny, nx) evaluated at ``points`` (..., 3) [m, x y z] as a ``gridvolume``
    on the box ``[lo, lo + size]`` (3-vectors, x y z): cell ``(ix, iy, iz)`` holds the
    value at the box's ``((i + 1/2) / n)`` point; ``linear`` interpolates trilinearly
    between cell centres, ``nearest`` takes the cell containing the point; ``clamp``
    repeats the edge cells beyond the outer centres, ``repeat`` tiles the array."""
    if filter not in FILTERS or wrap not in WRAPS:
        raise ValueError(f"fields.grid_lookup: filter={filter!r} must be one of {FILTERS}, wrap={wrap!r} of {WRAPS}")
    d = np.asarray(d, dtype=np.float64)
    n = np.array(d.shape[::-1])  # nx, ny, nz
    u = (np.asarray(points, dtype=np.float64) - np.asarray(lo, float)) / np.asarray(size, float) * n

    def index(i, axis):
        return np.mod(i, n[axis]) if wrap == "repeat" else np.clip(i, 0, n[axis] - 1)

    if filter == "nearest":
        i = np.floor(u).astype(np.int64)
        return d[index(i[..., 2], 2), index(i[..., 1], 1), index(i[..., 0], 0)]
    u = u - 0.5
    i0 = np.floor(u).astype(np.int64)
    w = u - i0
    out = 0.0
    for corner in range(8):
        o = np.array([(corner >> a) & 1 for a in range(3)])
        weight = np.prod(np.where(o == 1, w, 1.0 - w), axis=-1)
        i = i0 + o
        out = out + weight * d[index(i[..., 2], 2), index(i[..., 1], 1), index(i[..., 0], 0)]
    return out
