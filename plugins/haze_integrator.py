"""``haze``: a volumetric path tracer for scenes whose one medium is a ``hazeslab``.

Unlike ``volpath``, which sees a Python medium only through majorants and point
queries, ``haze`` uses what the slab knows in closed form (:mod:`plugins.haze_tracking`):
free flights by inverting the smooth optical depth (no null collisions), exact
transmittance on shadow rays (next-event estimation to the sun and the sky with MIS
against phase/BSDF sampling, power heuristic as volpath), and for patchy haze tracking
only of the noise residual. Russian roulette from depth ``rr_depth`` keeps a path with
probability ``min(max(throughput), 1)`` -- no cap of 0.95 per bounce, so a path's weight
never exceeds 1 at high albedo. A pure absorber (albedo 0) is crossed with forced
transmission: no collision is sampled, the path carries the closed-form transmittance
(its expected weight), so an absorbing layer adds no noise of its own.

The medium is found geometrically: a point is in the haze when it lies in the slab's box
(the ``interior`` of the null-BSDF box shape). Surfaces with a null BSDF are passed
through without restarting the medium segment, so the float32 ray-restart offset at the
box faces (``docs/PHYSICS.md``, 8.7) skips no medium. The scene must hold exactly one
``hazeslab`` as the interior of a shape; emitters are what the scene has (directional
sun, constant sky); area emitters seen directly are not supported (none in the study).

Properties: ``max_depth`` (int, -1 = unbounded), ``rr_depth`` (int), as ``volpath``.
"""

from __future__ import annotations

from .haze_tracking import SlabTracker

#: A ray crosses the convex medium box at most twice [1].
MAX_NULL_CROSSINGS = 2
#: A shadow ray is unoccluded if its first opaque hit is beyond (1 - this) x its length [1].
SHADOW_EPSILON = 1e-4
#: ``volpath``'s defaults for the two depth properties [1].
DEFAULT_MAX_DEPTH, DEFAULT_RR_DEPTH = -1, 5
#: Label of the path loop in Dr.Jit's kernel listings.
PATH_LABEL = "haze path"


def _int_property(props, name, default):
    return int(props[name]) if name in props else int(default)


def mis_weight(dr, pdf_a, pdf_b):
    """Power heuristic ``a^2 / (a^2 + b^2)`` (0 where undefined), as volpath."""
    a2, b2 = dr.square(pdf_a), dr.square(pdf_b)
    w = a2 / (a2 + b2)
    return dr.select(dr.isfinite(w), w, 0.0)


def first_opaque(mi, dr, scene, ray, active):
    """The first hit of ``ray`` with a non-null BSDF, and its distance [m] (inf if none).

    Null-BSDF faces are crossed by new rays, but the distance is measured from the
    original origin: the caller's medium segment never starts at a restarted origin.
    """
    si = scene.ray_intersect(ray, active)
    for _ in range(MAX_NULL_CROSSINGS):
        null = active & si.is_valid() & mi.has_flag(si.bsdf().flags(), mi.BSDFFlags.Null)
        si = dr.select(null, scene.ray_intersect(si.spawn_ray(ray.d), null), si)
    return si, dr.select(si.is_valid(), dr.dot(si.p - ray.o, ray.d), dr.inf)


def find_slab(scene):
    """The scene's one medium, which must be a ``hazeslab`` (else ValueError)."""
    media = {id(m): m for s in scene.shapes() for m in (s.interior_medium(), s.exterior_medium()) if m is not None}
    slabs = [m for m in media.values() if hasattr(m, "slab")]
    if len(slabs) != 1 or len(media) != 1:
        raise ValueError(f"haze: the scene needs exactly one medium, a hazeslab; found {len(media)} media, "
                         f"{len(slabs)} hazeslab")
    return slabs[0]


def next_event(mi, dr, scene, tracker, sampler, beta, it, vertex, in_medium, on_surface):
    """Emitter sampling from ``it`` with the exact transmittance to the emitter (Spectrum).

    ``vertex = (mei, phase, phase_ctx, si, bsdf, ctx)``: the medium and surface vertex,
    one of them active per lane (``in_medium`` / ``on_surface``).
    """
    mei, phase, phase_ctx, si, bsdf, ctx = vertex
    nee = in_medium | on_surface
    ds, em_weight = scene.sample_emitter_direction(it, sampler.next_2d(nee), False, nee)
    phase_val, phase_pdf = phase.eval_pdf(phase_ctx, mei, ds.d, in_medium)
    bsdf_val, bsdf_pdf = bsdf.eval_pdf(ctx, si, si.to_local(ds.d), on_surface)
    value = dr.select(in_medium, mi.Spectrum(phase_val), bsdf_val)
    pdf = dr.select(ds.delta, 0.0, dr.select(in_medium, phase_pdf, bsdf_pdf))
    shadow = dr.select(in_medium, mi.Ray3f(it.p, ds.d), si.spawn_ray(ds.d))
    blocker, t_block = first_opaque(mi, dr, scene, shadow, nee)
    visible = nee & ~(blocker.is_valid() & (t_block < ds.dist * (1.0 - SHADOW_EPSILON)))
    valid, s0, s1 = tracker.segment(shadow, ds.dist)
    tr = tracker.transmittance(sampler, shadow, s0, s1, visible & valid)
    contrib = beta * value * em_weight * tr * mis_weight(dr, ds.pdf, pdf)
    return dr.select(visible & (ds.pdf > 0.0), contrib, 0.0)


# A class factory: the class derives from mi.SamplingIntegrator, which exists only once
# the application has handed over Mitsuba with its variant set; hence its length.
def _make_class(mi):
    """The ``haze`` integrator class for the Mitsuba module ``mi`` (its variant set)."""
    import drjit as dr  # noqa: PLC0415 - Dr.Jit is loaded once mi's variant is set

    class HazeIntegrator(mi.SamplingIntegrator):
        """See the module docstring."""

        def __init__(self, props):
            mi.SamplingIntegrator.__init__(self, props)
            max_depth = _int_property(props, "max_depth", DEFAULT_MAX_DEPTH)
            rr_depth = _int_property(props, "rr_depth", DEFAULT_RR_DEPTH)
            if max_depth < -1 or rr_depth < 0:
                raise ValueError(f"haze: max_depth={max_depth} must be >= -1 and rr_depth={rr_depth} >= 0")
            self.max_depth = 2**32 - 1 if max_depth == -1 else max_depth
            self.rr_depth = rr_depth
            self._tracker = None

        def tracker(self, scene):
            """The :class:`SlabTracker` of the scene's one ``hazeslab`` (found once)."""
            if self._tracker is None:
                self._tracker = SlabTracker(mi, find_slab(scene))
            return self._tracker

        def aov_names(self):
            return []

        def to_string(self):
            return f"HazeIntegrator[max_depth={self.max_depth}, rr_depth={self.rr_depth}]"

        def sample(self, scene, sampler, ray, medium=None, active=True):
            tracker = self.tracker(scene)
            channel = mi.UInt32(0)
            if not tracker.grey:
                channel = mi.UInt32(dr.minimum(3.0 * sampler.next_1d(active), 2.0))
            state = (sampler, mi.Ray3f(ray), mi.Spectrum(1.0), mi.Spectrum(0.0), mi.UInt32(0), mi.Bool(active),
                     dr.zeros(mi.Interaction3f), mi.Float(1.0), mi.Bool(True), mi.Spectrum(1.0))

            def body(*s):
                return self._bounce(scene, tracker, channel, *s)

            out = dr.while_loop(state, lambda *s: s[5], body, label=PATH_LABEL)
            return out[3], mi.Bool(True), []

        # One path vertex. A Dr.Jit loop body: the free flight, the sky seen by the
        # sampled direction, next-event estimation and the next direction are one
        # masked step, so it is longer than a plain function.
        def _bounce(self, scene, tracker, channel, sampler, ray, beta, L, depth, active, prev_it, prev_pdf,
                    direct, ratio):
            # Russian roulette on the throughput, no cap (continue with min(max beta, 1))
            q = dr.minimum(dr.max(beta), 1.0)
            rr = active & (depth > self.rr_depth)
            active &= ~rr | (sampler.next_1d(active) < q)
            beta = dr.select(rr & active, beta / q, beta)

            si, t_surface = first_opaque(mi, dr, scene, ray, active)
            valid, t0, t1 = tracker.segment(ray, t_surface)
            collided, t, weight, pdf_ratio = tracker.free_flight(sampler, ray, t0, t1, channel, active & valid)
            # hero-channel MIS over path densities: beta = f_k / mean_c p_c, mean(ratio) kept at 1
            ratio *= pdf_ratio
            scale = dr.mean(ratio)
            beta, ratio = beta * weight / scale, ratio / scale
            in_medium = active & collided
            on_surface = active & ~collided & si.is_valid()
            escaped = active & ~collided & ~si.is_valid()

            # the sky (environment) reached by the sampled direction, MIS against NEE
            emitter = si.emitter(scene, escaped)
            ds = mi.DirectionSample3f(scene, si, prev_it)
            em_pdf = scene.pdf_emitter_direction(prev_it, ds, escaped & ~direct)
            mis = dr.select(direct, 1.0, mis_weight(dr, prev_pdf, em_pdf))
            L = dr.select(escaped, L + beta * mis * emitter.eval(si, escaped), L)

            depth = dr.select(in_medium, depth + 1, depth)
            in_medium &= depth < self.max_depth
            mei = dr.zeros(mi.MediumInteraction3f)
            mei.t, mei.p, mei.wi = t, ray(t), -ray.d
            mei.sh_frame = mi.Frame3f(mei.wi)
            phase_ctx = mi.PhaseFunctionContext(sampler)
            phase = tracker.medium.phase_function()
            bsdf = si.bsdf(ray)
            ctx = mi.BSDFContext()
            nee_surface = on_surface & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth) & (depth + 1 < self.max_depth)

            it = dr.zeros(mi.Interaction3f)
            it.t, it.p = dr.select(in_medium, t, si.t), dr.select(in_medium, mei.p, si.p)
            it.n = dr.select(in_medium, mi.Normal3f(0.0), si.n)
            L += next_event(mi, dr, scene, tracker, sampler, beta, it, (mei, phase, phase_ctx, si, bsdf, ctx),
                            in_medium, nee_surface)

            wo, phase_weight, phase_pdf = phase.sample(phase_ctx, mei, sampler.next_1d(in_medium),
                                                       sampler.next_2d(in_medium), in_medium)
            bs, bsdf_weight = bsdf.sample(ctx, si, sampler.next_1d(on_surface), sampler.next_2d(on_surface),
                                          on_surface)
            in_medium &= phase_pdf > 0.0
            on_surface &= bs.pdf > 0.0
            beta = dr.select(in_medium, beta * phase_weight, dr.select(on_surface, beta * bsdf_weight, beta))
            ray = dr.select(in_medium, mi.Ray3f(mei.p, wo), dr.select(on_surface, si.spawn_ray(si.to_world(bs.wo)), ray))
            scattered = in_medium | on_surface
            prev_it = dr.select(scattered, it, prev_it)
            prev_pdf = dr.select(in_medium, phase_pdf, dr.select(on_surface, bs.pdf, prev_pdf))
            direct = dr.select(in_medium, False, dr.select(on_surface, mi.has_flag(bs.sampled_type,
                                                                                   mi.BSDFFlags.Delta), direct))
            depth = dr.select(on_surface, depth + 1, depth)
            active = scattered & dr.any(beta != 0.0)
            return sampler, ray, beta, L, depth, active, prev_it, prev_pdf, direct, ratio

    return HazeIntegrator


def register(mi) -> None:
    """Register ``haze`` with the Mitsuba module ``mi`` (its variant set; called once by
    :func:`plugins.register_all`)."""
    cls = _make_class(mi)
    mi.register_integrator("haze", lambda props: cls(props))
