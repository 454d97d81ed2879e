"""Free flights and shadow-ray transmittance in a ``hazeslab`` medium, in Dr.Jit.

The extinction is ``sigma_t(p) = sigma_t0 * f(z) * (1 + A n(p))``
(:mod:`plugins.haze_medium`). Along a ray the smooth part has the closed-form unit
optical depth ``R`` and its inverse (:mod:`plugins.slab_optics`), so:

* **Smooth profiles (A = 0).** A free flight inverts ``R`` at an exponential optical
  depth: no null collisions, no majorant. RGB extinction samples a path in one hero
  channel and weights it by the balance heuristic over the channels' *path* densities
  (hero wavelength sampling; every channel's density is known in closed form, so the
  weights are exact and stay <= 3 x the analog ones). Shadow rays get
  ``exp(-sigma_t0 R)`` exactly.
* **Patchy haze (A > 0).** Free flights use *decomposition tracking* (Kutz et al. 2017):
  the control ``sigma_t0 f (1 - A)`` is sampled in closed form and only the residual
  ``sigma_t0 f A (1 + n) <= 2 A sigma_t0 f`` is tracked, with the profile-shaped bound
  inverted in closed form as well. Shadow rays use *residual ratio tracking* (Novak et al.
  2014) with the smooth profile as the control: ``T = exp(-sigma_t0 R) prod(1 - n/kappa)``
  over the points of a Poisson process of rate ``kappa A sigma_t0 f``
  (:data:`RESIDUAL_RATE`). Patchy haze needs grey extinction.
* **A density field from a file** (``sigma_t0 f(z) d(p)``): delta tracking and residual
  ratio tracking on a coarse grid of the field's bounds, the profile in closed form in
  each cell (:mod:`plugins.field_tracking`). Grey extinction only, as patchy haze.

Distances are along the unit ray direction, in metres; ``t0 <= t1`` bound the part of
the ray inside the medium box.
"""

from __future__ import annotations

from . import slab_optics as so
from .density_field import MAJORANT_BLOCK
from .field_tracking import FieldTracker

#: kappa: rate of residual ratio tracking in units of ``A sigma_t0 f`` [1]. Weights
#: ``1 - n/kappa`` lie in ``[1 - 1/kappa, 1 + 1/kappa]``; the second moment grows as
#: ``exp(A tau <n^2> / kappa)``, the cost as ``kappa A tau``.
RESIDUAL_RATE = 1.0
#: Label of the tracking loops in Dr.Jit's kernel listings.
TRACKING_LABEL = "hazeslab residual tracking"


def _exp_sample(dr, xi, rate):
    """Exponential optical depth ``-log(1 - xi) / rate`` [m] (inf where rate = 0)."""
    return -dr.log(1.0 - xi) / rate


class SlabTracker:
    """Free-flight sampling and transmittance for one ``hazeslab`` medium ``medium``.

    ``mi`` is the Mitsuba module (variant set), ``medium`` the Python ``HazeSlab``;
    ``block``: voxels per cell of a density field's bound grid (:mod:`plugins.field_tracking`).
    """

    def __init__(self, mi, medium, block: int = MAJORANT_BLOCK):
        import drjit as dr  # noqa: PLC0415 - loaded once mi's variant is set

        self.mi, self.dr, self.medium = mi, dr, medium
        self.slab = medium.slab
        self.amplitude = float(medium.noise_amplitude)
        self.sigma_t0 = tuple(float(s) for s in medium.sigma_t0)
        self.albedo = tuple(float(a) for a in medium.albedo)
        self.grey = len(set(self.sigma_t0)) == 1
        #: a pure absorber: free flights are forced through (see :meth:`free_flight`)
        self.absorber = all(a == 0.0 for a in self.albedo)
        if self.amplitude > 0 and not self.grey:
            raise ValueError(f"haze integrator: patchy haze (noise_amplitude={self.amplitude}) needs a grey "
                             f"sigma_t, got {self.sigma_t0}")
        if medium.field is not None and not self.grey:
            raise ValueError(f"haze integrator: a density field (density_file) needs a grey sigma_t, got "
                             f"{self.sigma_t0}")
        self.bbox = medium.bbox
        #: the field's tracking, or None (smooth or patchy haze)
        self.field = FieldTracker(self, block, RESIDUAL_RATE) if medium.field is not None else None

    # --- geometry ------------------------------------------------------------------
    def segment(self, ray, t_end):
        """``(valid, t0, t1)``: the part of ``ray`` [m] inside the box, cut at ``t_end``."""
        dr = self.dr
        hit, mint, maxt = self.bbox.ray_intersect(ray)
        t0 = dr.maximum(mint, 0.0)
        t1 = dr.minimum(maxt, t_end)
        return hit & (t1 > t0), t0, dr.select(hit & (t1 > t0), t1, t0)

    def unit_depth(self, ray, t0, t1):
        """Smooth unit optical depth ``R`` [m] of ``ray`` between ``t0`` and ``t1``."""
        return so.unit_depth(self.dr, self.slab, ray.o.z + t0 * ray.d.z, ray.d.z, t1 - t0)

    def advance(self, ray, t0, u, t1):
        """The ``t`` in ``[t0, t1]`` [m] where ``R(t0, t) = u`` [m] (closed form)."""
        return t0 + so.invert_unit_depth(self.dr, self.slab, ray.o.z + t0 * ray.d.z, ray.d.z, u, t1 - t0)

    def noise(self, p):
        """Noise ``n(p)`` in ``[-1, 1]`` at points ``p``."""
        return self.medium.noise(self.dr, p.x, p.y, p.z)

    # --- shadow rays -----------------------------------------------------------------
    def transmittance(self, sampler, ray, t0, t1, active):
        """Transmittance (Spectrum) of ``ray`` over ``[t0, t1]``: exact if smooth, else
        ``exp(-sigma_t0 R)`` times a residual ratio-tracking estimate (unbiased)."""
        mi, dr = self.mi, self.dr
        if self.field is not None:
            return mi.Spectrum(self.field.transmittance(sampler, ray, t0, t1, active)[0])
        depth = dr.select(active, self.unit_depth(ray, t0, t1), 0.0)
        tr = dr.exp(-mi.Spectrum(self.sigma_t0) * depth)
        if self.amplitude == 0.0:
            return tr
        return tr * self._residual_ratio(sampler, ray, t0, t1, active)

    def _residual_ratio(self, sampler, ray, t0, t1, active):
        dr, mi = self.dr, self.mi
        rate = RESIDUAL_RATE * self.amplitude * self.sigma_t0[0]

        def body(sampler, t, w, act):
            u = _exp_sample(dr, sampler.next_1d(act), rate)
            hit = act & (u < self.unit_depth(ray, t, t1))
            t = dr.select(hit, self.advance(ray, t, u, t1), t)
            w = dr.select(hit, w * (1.0 - self.noise(ray(t)) / RESIDUAL_RATE), w)
            return sampler, t, w, hit

        state = (sampler, mi.Float(t0), mi.Float(1.0), mi.Bool(active))
        _, _, w, _ = dr.while_loop(state, lambda s, t, w, act: act, body, label=TRACKING_LABEL)
        return w

    # --- free flights ----------------------------------------------------------------
    def free_flight(self, sampler, ray, t0, t1, channel, active):
        """``(collided, t, weight, pdf_ratio)``: a real collision at ``t`` [m] in
        ``[t0, t1]`` or none; the throughput factor ``f_k / m`` and the channels' free-flight
        densities ``p_c / m`` (Spectra), both over one common scale ``m`` (the largest
        ``p_c``). Grey extinction: albedo or 1, and 1. The path's estimate for channel k
        is the product of the weights over the mean of the products of the ratios.

        A pure absorber (albedo 0 in every channel) is *forced through*: a collision would
        end the path with weight 0, so the flight's expected weight is the probability of
        no collision, the transmittance; it never collides and carries ``T`` (per channel,
        exact for smooth haze, ratio-tracked for patchy haze). Noise-free where the
        sampled flight was all the noise (a pure absorber in front of a surface or the sky)."""
        if self.absorber:
            tr = self.transmittance(sampler, ray, t0, t1, active)
            return self.mi.Bool(False), self.dr.select(active, t1, t0), tr, self.mi.Spectrum(1.0)
        if self.field is not None:
            collided = self.field.free_flight(sampler, ray, t0, t1, active)[:2]
            albedo = self.dr.select(collided[0], self.mi.Spectrum(self.albedo), self.mi.Spectrum(1.0))
            return (*collided, albedo, self.mi.Spectrum(1.0))
        if self.amplitude == 0.0:
            return self._smooth_flight(sampler, ray, t0, t1, channel, active)
        collided, t, weight = self._patchy_flight(sampler, ray, t0, t1, active)
        return collided, t, weight, self.mi.Spectrum(1.0)

    def _smooth_flight(self, sampler, ray, t0, t1, channel, active):
        mi, dr = self.mi, self.dr
        sigma = mi.Spectrum(self.sigma_t0)
        hero = sigma[0] if self.grey else dr.gather(mi.Float, mi.Float(self.sigma_t0), channel)
        u = _exp_sample(dr, sampler.next_1d(active), hero)
        total = self.unit_depth(ray, t0, t1)
        collided = active & (u < total)
        t = self.advance(ray, t0, dr.select(collided, u, 0.0), t1)
        albedo = dr.select(collided, mi.Spectrum(self.albedo), mi.Spectrum(1.0))
        if self.grey:
            return collided, t, albedo, mi.Spectrum(1.0)
        # log p_c: collision sigma_c f(z) exp(-sigma_c u) (f(z) is common), escape exp(-sigma_c R)
        log_p = dr.select(collided, dr.log(sigma) - sigma * u, -sigma * total)
        ratio = dr.exp(log_p - dr.max(log_p))
        ratio = dr.select(active, ratio, mi.Spectrum(1.0))
        # f_k = albedo_k p_k at a collision, p_k otherwise
        return collided, t, albedo * ratio, ratio

    def _patchy_flight(self, sampler, ray, t0, t1, active):
        mi, dr = self.mi, self.dr
        a, sigma = self.amplitude, self.sigma_t0[0]
        u_c = _exp_sample(dr, sampler.next_1d(active), sigma * (1.0 - a))
        control = active & (u_c < self.unit_depth(ray, t0, t1))
        t_c = dr.select(control, self.advance(ray, t0, dr.select(control, u_c, 0.0), t1), t1)

        def body(sampler, t, real, act):
            u = _exp_sample(dr, sampler.next_1d(act), sigma * 2.0 * a)
            step = act & (u < self.unit_depth(ray, t, t_c))
            t = dr.select(step, self.advance(ray, t, u, t_c), t)
            # residual sigma_t0 f A (1 + n) against its bound 2 A sigma_t0 f
            accept = step & (2.0 * sampler.next_1d(step) < 1.0 + self.noise(ray(t)))
            return sampler, t, real | accept, step & ~accept

        state = (sampler, mi.Float(t0), mi.Bool(False), mi.Bool(active))
        _, t_r, residual, _ = dr.while_loop(state, lambda s, t, r, act: act, body, label=TRACKING_LABEL)
        collided = residual | control
        t = dr.select(residual, t_r, t_c)
        return collided, t, dr.select(collided, mi.Spectrum(self.albedo), mi.Spectrum(1.0))
