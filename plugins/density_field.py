"""A 3-D density field from a file for ``hazeslab``: loading and checking a NumPy ``.npy``,
its lookup (nearest or trilinear, in Mitsuba ``gridvolume``'s voxel convention) and a
coarse grid of its bounds for tracking.

The extinction with a field is ``sigma_t(p) = sigma_t0 f(z) d(p)`` (:mod:`plugins.haze_medium`):
``d`` multiplies the profile; it is dimensionless, finite and ``>= 0``.

File. ``d[iz, iy, ix]`` (z slowest, x fastest: the C order of a ``(nz, ny, nx)`` array,
as ``gridvolume``'s ``data[((z ny) + y) nx + x]``), float32 or float64 (other dtypes,
object arrays and pickles refused), every axis ``>= 1`` voxel (one voxel along an axis
is constant along it, in both filters, as ``gridvolume``).

Where the field lies. Without a period it spans the medium box
(:func:`plugins.haze_medium.slab_box`): ``x, y`` in ``[-extent, extent]``, ``z`` in
``[zmin, zmax]``, mapped to the unit cube as a ``gridvolume`` whose ``to_world`` maps its
unit cube onto that box: ``u = (x + extent) / (2 extent)``, likewise ``v`` in y and
``w = (z - zmin) / (zmax - zmin)``. With a period ``(PX, PY)`` [m] the field's x-y extent
is one period, repeating from the box corner: ``u = (x + extent) / PX`` (taken mod 1 by
the index wrap below), ``v = (y + extent) / PY``; ``w`` as before.

Lookup (Dr.Jit 1.5, ``include/drjit/texture_impl.h``, ``tex_eval`` and ``tex_wrap``, which
``gridvolume`` (``src/volumes/grid.cpp``) calls through ``Texture3f::eval`` on ``m_to_local * p``):
with ``n`` voxels along an axis and unit coordinate ``u``,

* ``nearest``: ``i = floor(u n)``, value ``d[i]``;
* ``linear`` (``gridvolume``'s ``trilinear``): ``q = u n - 0.5`` (voxel centres at
  ``(i + 0.5) / n``), ``i = floor(q)``, ``a = q - i``; the value is
  ``sum over the 8 corners of d[i + b] prod_axes (a if b else 1 - a)``;

and every integer index is wrapped per axis: *clamp* ``clip(i, 0, n - 1)`` (``wrap_mode``
``clamp``, Mitsuba's default: the edge voxels extend to the box faces) in z always and in
x, y without a period; *repeat* (the Euclidean ``i mod n``, ``wrap_mode`` ``repeat``) in
x, y with a period, so trilinear lookup across a tile seam blends the last voxel with the
first. (A ``gridvolume`` has one wrap mode for all axes; its twin of a periodic field is
the field written out over the periods that cover the box, with ``clamp``: the two differ
only within half a voxel of the box's lateral faces, where the tiled field wraps and the
written-out one clamps.)

:func:`lookup` is written once for ``xp`` = numpy (float64, the tests, the model and the
grid-medium twin) and ``xp`` = Dr.Jit (float32, the plugin), with the field's voxels as a
flat array (:attr:`DensityField.flat`, or its ``mi.Float`` copy) gathered by index.

Bounds for tracking. :meth:`DensityField.bounds` gives, on a coarse grid of cells of
``block`` voxels per axis (uniform in space, the cells tiling the box or one period), the
minimum and maximum of ``d`` over each cell: over every voxel that the lookup at any
point of the cell reads, wrapped as the lookup wraps, so they bound the interpolated field,
not only its samples. ``linear``: the cell's voxels and one more on each side, plus
:data:`BOUND_SLACK` of float32 slack (it rarely adds a voxel). ``nearest``: the cell's own
voxels only, so one-voxel cells are the voxels themselves and a cell in a gap stays zero
beside a patch; a point that float32 rounding of the coordinate puts across a cell face
that is also a voxel face (within ~1e-6 voxel of it) reads its neighbour, which may
exceed the cell's maximum: a tentative collision lands there with probability ~1e-6 per
face, a bias far below what any render resolves (the tracker tests: none measured).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .slab_optics import where

#: Lookup filters accepted by ``density_filter`` (``linear`` is ``gridvolume``'s
#: ``trilinear``); the first is the default.
FILTERS = ("linear", "nearest")
#: Voxel dtypes accepted in the file (``gridvolume`` stores float32).
DTYPES = ("float32", "float64")
#: Voxels per coarse bound cell along each axis (the majorant grid's resolution), chosen
#: by ``hazestudy bench field`` among 1, 2, 4, 8, 16 and one global cell: at 1 the shadow
#: rays are 3.6 x as efficient as at 2 and 46 x one global bound, free flights within 6 %
#: of the fastest (2); the tracker then holds four float32 grids of the field's size [voxels].
MAJORANT_BLOCK = 1
#: Slack of the bound cells' voxel ranges against float32 rounding of the lookup's
#: coordinate (a point the DDA places in a cell may read a voxel this far outside): this
#: many voxels, plus :data:`BOUND_SLACK_ULPS` float32 ulps of the largest voxel coordinate
#: in the box (a tiled field's coordinate grows with the number of periods) [voxels].
BOUND_SLACK, BOUND_SLACK_ULPS = 1e-3, 16


#: The first bytes of every ``.npy`` file (NumPy's format, version-independent).
NPY_MAGIC = b"\x93NUMPY"


class FieldError(ValueError):
    """A density file or its period that cannot be used; the message is one line."""


def load_density(path) -> np.ndarray:
    """The field of the ``.npy`` file ``path`` as a C-ordered float64 ``(nz, ny, nx)``
    array, checked: :class:`FieldError` says in one line what is wrong."""
    p = Path(path)
    name = f"density_file={str(p)!r}"
    if not p.is_file():
        raise FieldError(f"{name}: no such file" if not p.exists() else f"{name}: not a file")
    with open(p, "rb") as fh:
        magic = fh.read(len(NPY_MAGIC))
    if magic != NPY_MAGIC:
        what = "an .npz archive" if magic.startswith(b"PK") else "not a NumPy .npy file (no .npy header)"
        raise FieldError(f"{name}: {what}; write the field (nz, ny, nx) with numpy.save")
    try:
        data = np.load(p, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise FieldError(f"{name}: unreadable .npy ({str(exc).splitlines()[0] if str(exc) else exc!r}); "
                         "write the field with numpy.save") from None
    if data.dtype.name not in DTYPES:
        raise FieldError(f"{name}: dtype {data.dtype.name}; give {' or '.join(DTYPES)}")
    if data.ndim != 3:
        raise FieldError(f"{name}: shape {data.shape} has {data.ndim} axes; give a 3-D array (nz, ny, nx)")
    if min(data.shape) < 1:
        raise FieldError(f"{name}: shape {data.shape}: every axis needs >= 1 voxel")
    bad = ~np.isfinite(data)
    if bad.any():
        raise FieldError(f"{name}: {int(bad.sum())} voxel(s) not finite, the first at [iz, iy, ix] = "
                         f"{list(map(int, np.argwhere(bad)[0]))}")
    if (data < 0).any():
        raise FieldError(f"{name}: {int((data < 0).sum())} voxel(s) negative (min {float(data.min()):g} at "
                         f"[iz, iy, ix] = {list(map(int, np.unravel_index(np.argmin(data), data.shape)))}); "
                         "a density is >= 0")
    return np.ascontiguousarray(data, dtype=np.float64)


def content_digest(path) -> str:
    """SHA-256 of the field's contents (dtype, shape and voxels as read), not of its path
    or of how ``numpy.save`` laid the header out."""
    data = np.load(Path(path), allow_pickle=False)
    h = hashlib.sha256(f"{data.dtype.str}|{data.shape}|".encode())
    h.update(np.ascontiguousarray(data).tobytes())
    return h.hexdigest()


def parse_period(raw) -> tuple[float, float] | None:
    """``density_period`` as ``(PX, PY)`` [m], or None where ``raw`` is empty or None;
    :class:`FieldError` unless two finite numbers > 0."""
    if raw is None:
        return None
    items = list(raw) if isinstance(raw, (list, tuple, np.ndarray)) else \
        [s for s in str(raw).replace(";", ",").split(",") if s.strip()]
    if not items:
        return None
    try:
        values = [float(v) for v in items]
    except (TypeError, ValueError):
        values = []
    if len(values) != 2 or not all(math.isfinite(v) and v > 0 for v in values):
        raise FieldError(f"density_period={raw!r}: give two finite periods > 0, PX,PY [m]")
    return values[0], values[1]


def check_filter(name: str) -> str:
    if name not in FILTERS:
        raise FieldError(f"density_filter={name!r}: give one of {', '.join(FILTERS)}")
    return name


# --- integer helpers for numpy and Dr.Jit -----------------------------------------
def _floor_int(xp, q):
    if xp is np:
        return np.floor(q).astype(np.int64)
    return xp.int32_array_t(type(q))(xp.floor(q))


def _wrap(xp, i, n: int, periodic: bool):
    """gridvolume's index wrap: repeat (Euclidean mod) or clamp to ``[0, n - 1]``."""
    if not periodic:
        return xp.clip(i, 0, n - 1)
    m = i % n
    return where(xp, m < 0, m + n, m)


def _gather(xp, flat, index, active):
    if xp is np:
        return flat[index]
    return xp.gather(type(flat), flat, xp.uint32_array_t(type(index))(index), active)


@dataclass(frozen=True)
class DensityField:
    """A checked field ``data`` (float64, ``(nz, ny, nx)``) placed in space: the lower
    corner ``origin`` and the ``size`` [m] of what it spans (one period in x and y when
    ``periodic``), the ``span`` [m] of the medium box, and its ``filter``. Built by
    :func:`field_for_box`."""

    data: np.ndarray
    origin: tuple
    size: tuple
    span: tuple
    periodic: bool
    filter: str

    @property
    def shape_xyz(self) -> tuple:
        """Voxels per axis ``(nx, ny, nz)``."""
        nz, ny, nx = self.data.shape
        return nx, ny, nz

    @property
    def flat(self) -> np.ndarray:
        """The voxels flattened in lookup order, ``((iz ny) + iy) nx + ix``."""
        return self.data.ravel()

    @property
    def max(self) -> float:
        return float(self.data.max())

    def _axis(self, xp, coord, k: int):
        """Unit coordinate of ``coord`` [m] along axis ``k`` times its voxel count."""
        n = self.shape_xyz[k]
        u = (coord - self.origin[k]) * (1.0 / self.size[k])
        return u * float(n), n, self.periodic and k < 2

    def lookup(self, xp, x, y, z, flat=None, active=True):
        """``d`` at points ``(x, y, z)`` [m] (module docstring's rule). ``flat``: the voxels
        as :attr:`flat` (numpy, the default) or as a Dr.Jit array (``xp`` = drjit);
        ``active`` masks Dr.Jit's gathers."""
        flat = self.flat if flat is None else flat
        nx, ny, _ = self.shape_xyz
        axes = [self._axis(xp, c, k) for k, c in enumerate((x, y, z))]
        if self.filter == "nearest":
            ix, iy, iz = (_wrap(xp, _floor_int(xp, q), n, per) for q, n, per in axes)
            return _gather(xp, flat, (iz * ny + iy) * nx + ix, active)
        corners = []  # per axis: (index 0, index 1, weight 0, weight 1)
        for q, n, per in axes:
            q = q - 0.5
            i = _floor_int(xp, q)
            a = q - (i.astype(np.float64) if xp is np else type(q)(i))
            corners.append((_wrap(xp, i, n, per), _wrap(xp, i + 1, n, per), 1.0 - a, a))
        total = 0.0
        for corner in range(8):  # x fastest, as tex_eval's corner loop
            bx, by, bz = corner & 1, (corner >> 1) & 1, (corner >> 2) & 1
            (ix, wx), (iy, wy), (iz, wz) = ((c[b], c[2 + b]) for c, b in zip(corners, (bx, by, bz)))
            total = total + _gather(xp, flat, (iz * ny + iy) * nx + ix, active) * (wx * wy * wz)
        return total

    def cells(self, block: int = MAJORANT_BLOCK) -> tuple:
        """Coarse cells per axis ``(cx, cy, cz)`` for ``block`` voxels per cell."""
        return tuple(max(1, math.ceil(n / block)) for n in self.shape_xyz)

    def bounds(self, block: int = MAJORANT_BLOCK) -> tuple[np.ndarray, np.ndarray]:
        """``(dmin, dmax)``, each ``(cz, cy, cx)``: bounds of the *looked-up* field over
        each coarse cell (module docstring); ``block`` >= every axis gives one cell, the
        global bounds."""
        lo, hi = self.data, self.data
        for k, c in enumerate(self.cells(block)):
            n = self.shape_xyz[k]
            axis = 2 - k  # data axes are (z, y, x)
            per = self.periodic and k < 2
            width = n / c
            pad = 0.5 if self.filter == "linear" else 0.0
            slack = BOUND_SLACK + BOUND_SLACK_ULPS * 2.0**-24 * n * self.span[k] / self.size[k]
            mins, maxs = [], []
            for j in range(c):
                if pad:  # linear: the voxel below and above, with float32 slack
                    first = math.floor(j * width - pad - slack)
                    last = math.floor((j + 1) * width - pad + slack) + 1
                else:  # nearest: the cell's own voxels (tight; module docstring)
                    first, last = math.floor(j * width), math.ceil((j + 1) * width) - 1
                idx = np.arange(first, last + 1)
                idx = np.mod(idx, n) if per else np.clip(idx, 0, n - 1)
                mins.append(np.take(lo, idx, axis=axis).min(axis=axis))
                maxs.append(np.take(hi, idx, axis=axis).max(axis=axis))
            lo, hi = np.stack(mins, axis=axis), np.stack(maxs, axis=axis)
        return lo, hi


def field_for_box(data: np.ndarray, extent: float, zmin: float, zmax: float, period=None,
                  filter: str = FILTERS[0]) -> DensityField:
    """``data`` (checked, :func:`load_density`) placed in the medium box ``|x|, |y| <=
    extent``, ``zmin <= z <= zmax`` [m], or tiled with ``period`` ``(PX, PY)`` [m] from
    the corner ``(-extent, -extent)``."""
    check_filter(filter)
    e = float(extent)
    size_xy = (2.0 * e, 2.0 * e) if period is None else (float(period[0]), float(period[1]))
    height = float(zmax) - float(zmin)
    return DensityField(data=data, origin=(-e, -e, float(zmin)), size=(*size_xy, height),
                        span=(2.0 * e, 2.0 * e, height), periodic=period is not None, filter=filter)
