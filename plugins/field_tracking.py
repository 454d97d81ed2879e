"""Free flights and shadow-ray transmittance through a ``hazeslab`` whose density is a 3-D
field from a file, in Dr.Jit: a coarse grid of the field's bounds traversed along the ray
(3-D DDA), the smooth profile in closed form inside each cell.

The extinction is ``sigma_t(p) = sigma_t0 f(z) d(p)`` (:mod:`plugins.density_field`). Cell
``k`` of the coarse grid (:meth:`~plugins.density_field.DensityField.bounds`, uniform in
space, ``MAJORANT_BLOCK`` voxels a side, repeating with the field's period) has bounds
``lo_k <= d <= hi_k`` of the *looked-up* field. Inside a cell ``sigma_t0 f(z) c`` for a
constant ``c`` has the closed-form optical depth ``sigma_t0 c R`` (:mod:`plugins.slab_optics`,
``R`` the profile's unit optical depth) and its inverse, so the profile costs no null
collisions and the grid only has to follow the field:

* **Free flights**: delta tracking against the piecewise majorant ``sigma_t0 f(z) hi_k``
  (Woodcock; unbiased for any bound ``>= sigma_t``), restarted at each cell face (the
  exponential is memoryless). A tentative collision with uniform ``xi`` is real if
  ``xi hi_k < d``; where ``xi hi_k < lo_k`` it is real without looking the field up. Where
  the field is thin, ``hi_k`` is small: few tentative collisions there, none in a cell where
  it is zero.
* **Shadow rays**: residual ratio tracking (Novak et al. 2014) with the control
  ``sigma_t0 f(z) c_k``, a constant per cell, and a residual bound ``r_k >= |d - c_k|``:
  ``T = exp(-sigma_t0 sum_k c_k R_k) prod_i (1 - (d(x_i) - c_k) / (kappa r_k))`` over a
  Poisson process of rate ``kappa sigma_t0 f(z) r_k`` (``kappa`` =
  :data:`plugins.haze_tracking.RESIDUAL_RATE`); weights lie in ``[1 - 1/kappa, 1 +
  1/kappa]`` and the estimate's relative variance is ``exp(sigma_t0 int f (d - c)^2 /
  (kappa r)) - 1``. The control (:data:`CONTROLS`) is the cell's *middle* ``c_k = (lo_k +
  hi_k) / 2``, ``r_k = (hi_k - lo_k) / 2`` (``"mid"``, the default), or its *minimum*
  ``c_k = lo_k``, ``r_k = hi_k - lo_k`` (``"min"``: weights in ``[0, 1]``, twice the
  rate). For ``d`` spread over the cell's range the middle halves the exponent; the
  minimum wins only where a cell's range is set by rare peaks (a lognormal field under one
  global cell). Measured (``hazestudy bench field``, lognormal field, CV 1, 32 % clear):
  at 2 voxels a cell the middle's relative variance is 7 against 46 for the minimum; under
  one global bound 322 against 18. A global constant (the field's mean or minimum) would
  leave the clear gaps with a residual as large as the control; per cell, a cell where the
  field is constant (zero in a gap) is crossed exactly, without a point.

Float32 range. The mid control's weights exceed 1 wherever ``d`` lies below the cell's
middle, which in a skewed field (lognormal: mean near the minimum, the peaks setting the
maximum) is most of the way; the product then estimates ``exp(sigma_t0 int f (c - d))``,
the exponential of an optical depth, and the control's factor ``exp(-sigma_t0 sum_k c_k
R_k)`` an even smaller one. Along a ray whose control optical depth is in the hundreds
(2 km of haze at a 10 m mean free path: the default box's horizontal shadow rays; measured:
NaN on 2 % of random rays from near the centre, a third to nine tenths of a tiny render's
pixels, none in a 200 m box) the product passed float32's maximum (``2**128``,
``e**88.7``) while the factor underflowed (Dr.Jit's float32 ``exp`` is 0 below about
``-87.3``), and ``inf * 0`` made the estimate NaN though the transmittance, their product,
is a plain (tiny) number. So the product is kept as ``w 2**(64 m)``: whenever
``w`` exceeds :data:`WEIGHT_RESCALE` it is divided by it (exact, a power of two) and ``m``
counted, and with both scales in one exponent ``x = m 64 ln 2 - sigma_t0 sum_k c_k R_k``
the estimate is ``w exp(x)`` where ``exp(x)`` is a normal float32 number at most 1
(:data:`LOG_FLOAT32_TINY` ``<= x <= 0``), else ``exp(log w + x)`` (``w`` up to ``2**65``
times a factor that alone underflows is still a number). A ray whose product never exceeds
``2**64`` and whose control depth stays below 87 (every ray of a uniform field, where ``w =
1``) gets ``m = 0`` and the same float32 operations, bit for bit, as before the rescaling;
beyond 87 a ray that came out 0 (``w`` times an underflowed factor) now gets its tiny value.

Both are one ``dr.while_loop`` whose step either samples in the current cell or crosses
into the next (the face nearest along the ray). Cell indices along x and y are global
integers wrapped modulo the cell count where the field is periodic, clamped to the grid
otherwise; z is always clamped. The loop ends at ``t1``, the segment's end in the box.
Distances are along the unit ray direction [m]. ``hazestudy bench field`` measures the
grid against one global bound (``block`` >= the field's size).
"""

from __future__ import annotations

import math

import numpy as np

from .density_field import MAJORANT_BLOCK

#: Relative head-room on the cells' maxima against float32 rounding of the interpolation [1].
BOUND_SAFETY = 1e-6
#: Controls of the shadow rays' residual ratio tracking (module docstring); first: default.
CONTROLS = ("mid", "min")
#: The shadow rays' product of weights is divided by this power of two whenever it exceeds
#: it, the divisions counted in an exponent (its natural log: ``LOG_WEIGHT_RESCALE``), so
#: that it stays finite in float32 (module docstring, "Float32 range") [1].
WEIGHT_RESCALE = 2.0**64
LOG_WEIGHT_RESCALE = 64.0 * math.log(2.0)
#: Natural log of float32's smallest normal number: Dr.Jit's float32 ``exp`` returns 0
#: below it (no subnormals; measured on Dr.Jit 1.5, LLVM) [1].
LOG_FLOAT32_TINY = math.log(float(np.finfo(np.float32).tiny))
#: Label of the field's tracking loops in Dr.Jit's kernel listings.
FIELD_LABEL = "hazeslab field tracking"


def _exp_sample(dr, xi, rate):
    """Exponential unit optical depth ``-log(1 - xi) / rate`` [m] (inf where rate = 0)."""
    return -dr.log(1.0 - xi) / rate


class FieldTracker:
    """Tracking through the field of ``tracker``'s medium (a :class:`plugins.haze_tracking.SlabTracker`,
    whose closed forms ``unit_depth`` and ``advance`` it uses) on a coarse grid of
    ``block`` voxels a side, the shadow rays' ``control`` one of :data:`CONTROLS`."""

    def __init__(self, tracker, block: int = MAJORANT_BLOCK, residual_rate: float = 1.0,
                 control: str = CONTROLS[0]):
        mi, dr = tracker.mi, tracker.dr
        self.mi, self.dr, self.tracker = mi, dr, tracker
        medium = tracker.medium
        self.field, self.flat = medium.field, medium.field_flat
        self.sigma = tracker.sigma_t0[0]
        self.kappa = float(residual_rate)
        lo, hi = self.field.bounds(block)
        self.cells = self.field.cells(block)  # (cx, cy, cz)
        self.lo = mi.Float(lo.ravel().astype(np.float32))
        self.hi = mi.Float((hi.ravel() * (1.0 + BOUND_SAFETY)).astype(np.float32))
        if control not in CONTROLS:
            raise ValueError(f"field tracking: control={control!r} is not one of {CONTROLS}")
        c, r = (0.5 * (lo + hi), 0.5 * (hi - lo)) if control == "mid" else (lo, hi - lo)
        self.control = mi.Float(c.ravel().astype(np.float32))
        self.residual = mi.Float((r.ravel() * (1.0 + BOUND_SAFETY)).astype(np.float32))
        f = self.field
        self.origin = f.origin
        self.width = tuple(f.size[k] / self.cells[k] for k in range(3))
        self.wrap = (f.periodic, f.periodic, False)

    # --- the coarse grid along a ray --------------------------------------------------
    def _start(self, ray, t0):
        """Cell indices ``[ix, iy, iz]`` (Int32) of the point ``ray(t0)``."""
        dr, mi = self.dr, self.mi
        p = ray(t0)
        idx = []
        for k, c in enumerate((p.x, p.y, p.z)):
            i = mi.Int32(dr.floor((c - self.origin[k]) * (1.0 / self.width[k])))
            idx.append(i if self.wrap[k] else dr.clip(i, 0, self.cells[k] - 1))
        return idx

    def _cell(self, idx):
        """Flat index into the bound grids of the global cell indices ``idx``."""
        dr = self.dr
        out = []
        for k, i in enumerate(idx):
            n = self.cells[k]
            if self.wrap[k]:
                m = i % n
                out.append(dr.select(m < 0, m + n, m))
            else:
                out.append(dr.clip(i, 0, n - 1))
        cx, cy, _ = self.cells
        return self.mi.UInt32((out[2] * cy + out[1]) * cx + out[0])

    def _faces(self, ray, idx):
        """Distances [m] to the cell's next face along each axis (inf where ``d_k = 0``)."""
        dr = self.dr
        out = []
        for k, (o, d) in enumerate(zip((ray.o.x, ray.o.y, ray.o.z), (ray.d.x, ray.d.y, ray.d.z))):
            face = self.origin[k] + self.mi.Float(idx[k] + dr.select(d > 0.0, 1, 0)) * self.width[k]
            out.append(dr.select(d == 0.0, math.inf, (face - o) / d))
        return out

    def _step(self, ray, idx, faces, cross):
        """Indices after crossing the nearest face where ``cross``."""
        dr = self.dr
        tx, ty, tz = faces
        on = [cross & (tx <= ty) & (tx <= tz)]
        on.append(cross & ~on[0] & (ty <= tz))
        on.append(cross & ~on[0] & ~on[1])
        dirs = (ray.d.x, ray.d.y, ray.d.z)
        return [dr.select(on[k], idx[k] + dr.select(dirs[k] > 0.0, 1, -1), idx[k]) for k in range(3)]

    def _segment(self, ray, t, t1, idx):
        """``(cell, faces, t_exit)``: the cell's flat index, its face distances and where
        the ray leaves it (in ``[t, t1]``)."""
        dr = self.dr
        faces = self._faces(ray, idx)
        t_exit = dr.clip(dr.minimum(dr.minimum(faces[0], faces[1]), faces[2]), t, t1)
        return self._cell(idx), faces, t_exit

    def _value(self, ray, t, active):
        return self.tracker.medium.field_value(ray(t), active)

    # --- free flights -------------------------------------------------------------------
    def free_flight(self, sampler, ray, t0, t1, active):
        """``(collided, t, tentative, lookups)``: delta tracking on the grid (module
        docstring); the counts (UInt32) of tentative collisions and field lookups."""
        mi, dr, tr = self.mi, self.dr, self.tracker

        def body(sampler, t, ix, iy, iz, real, tentative_n, lookups, act):
            idx = [ix, iy, iz]
            cell, faces, t_exit = self._segment(ray, t, t1, idx)
            hi = dr.gather(mi.Float, self.hi, cell, act)
            lo = dr.gather(mi.Float, self.lo, cell, act)
            u = _exp_sample(dr, sampler.next_1d(act), self.sigma * hi)
            tentative = act & (u < tr.unit_depth(ray, t, t_exit))
            t_new = dr.select(tentative, tr.advance(ray, t, dr.select(tentative, u, 0.0), t_exit), t_exit)
            xi = sampler.next_1d(tentative) * hi
            look = tentative & (xi >= lo)
            accept = tentative & ((xi < lo) | (look & (xi < self._value(ray, t_new, look))))
            cross = act & ~tentative
            ix, iy, iz = self._step(ray, idx, faces, cross)
            done = accept | (cross & (t_exit >= t1))
            tentative_n += dr.select(tentative, 1, 0)
            lookups += dr.select(look, 1, 0)
            return (sampler, dr.select(act, t_new, t), ix, iy, iz, real | accept, tentative_n, lookups,
                    act & ~done)

        ix, iy, iz = self._start(ray, t0)
        state = (sampler, mi.Float(t0), ix, iy, iz, mi.Bool(False), mi.UInt32(0), mi.UInt32(0), mi.Bool(active))
        out = dr.while_loop(state, lambda *s: s[-1], body, label=FIELD_LABEL)
        _, t, _, _, _, collided, tentative_n, lookups, _ = out
        return collided, dr.select(collided, t, t1), tentative_n, lookups

    # --- shadow rays -------------------------------------------------------------------
    def transmittance(self, sampler, ray, t0, t1, active):
        """``(T, points)``: the residual ratio-tracking estimate of the transmittance over
        ``[t0, t1]`` (Float) and its number of field lookups (UInt32)."""
        mi, dr, tr = self.mi, self.dr, self.tracker

        def body(sampler, t, ix, iy, iz, depth, w, shift, points, act):
            idx = [ix, iy, iz]
            cell, faces, t_exit = self._segment(ray, t, t1, idx)
            c = dr.gather(mi.Float, self.control, cell, act)
            h = dr.gather(mi.Float, self.residual, cell, act) * self.kappa
            rest = tr.unit_depth(ray, t, t_exit)
            u = _exp_sample(dr, sampler.next_1d(act), self.sigma * h)
            point = act & (u < rest)
            t_new = dr.select(point, tr.advance(ray, t, dr.select(point, u, 0.0), t_exit), t_exit)
            depth += dr.select(act, c * dr.select(point, u, rest), 0.0)
            d = self._value(ray, t_new, point)
            w = dr.select(point, w * (1.0 - (d - c) / h), w)
            big = w > WEIGHT_RESCALE  # exact: a power of two (module docstring)
            w = dr.select(big, w * (1.0 / WEIGHT_RESCALE), w)
            shift += dr.select(big, LOG_WEIGHT_RESCALE, 0.0)
            cross = act & ~point
            ix, iy, iz = self._step(ray, idx, faces, cross)
            points += dr.select(point, 1, 0)
            return (sampler, dr.select(act, t_new, t), ix, iy, iz, depth, w, shift, points,
                    act & ~(cross & (t_exit >= t1)))

        ix, iy, iz = self._start(ray, t0)
        state = (sampler, mi.Float(t0), ix, iy, iz, mi.Float(0.0), mi.Float(1.0), mi.Float(0.0), mi.UInt32(0),
                 mi.Bool(active))
        out = dr.while_loop(state, lambda *s: s[-1], body, label=FIELD_LABEL)
        depth, w, shift, points = out[5], out[6], out[7], out[8]
        # the weights' scale and the control's depth meet in one exponent; where its exp
        # would leave float32's normal range, w joins it as a log (module docstring)
        x = shift - self.sigma * depth
        plain = (x >= LOG_FLOAT32_TINY) & (x <= 0.0)
        return dr.select(plain, w * dr.exp(x), dr.exp(dr.log(w) + x)), points
