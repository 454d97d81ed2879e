"""``perturbation``: the random walk of ``dL = L - L0`` (docs/PHYSICS.md 15.6) in Dr.Jit, for a
``hazeslab`` of the uniform profile, grey, with the noise and no surfaces but the ground.

A camera ray from the eye along view direction ``v`` scores ``L0_d(z_eye, v) + dL``: the
plane-parallel field from the tables (``B`` x table ``smooth`` + the solver's closed-form
parts, here in Dr.Jit: the TMS single-scattered sun, the uncollided sky and ground) plus
the walk. The walk (direction = view direction, as :mod:`analysis.perturbation.walk`,
whose numpy walk it ports) tracks the layer ``0 <= z <= h`` with a constant majorant
``sigma_bar >= max((1 + a) sigma_t, sigma_t0)`` (delta tracking), laterally without end:
the true ``sigma_t`` is the medium's own (``hazeslab``'s ``density``, zero outside its box), so
beyond the box the volume score is ``-sigma_t0 (j0 - L0_d)`` (15.2). At each tentative
collision it scores ``beta (sigma_t - sigma_t0)/sigma_bar (j0 - L0_d)``; a real one
(probability ``sigma_t / sigma_bar``) scores the sun's NEE difference ``beta w p(v . s) E
(T - T0)`` (``T`` = ``T0`` x the ratio-tracked residual along the sun ray, rate
``residual_bar``) and bounces by HG; the ground (the plane ``z = 0``) scores ``beta A/pi E
mu0 (T - T0)`` and bounces by the cosine; through the top the walk ends. Russian roulette
from ``rr_depth`` bounces on the largest channel of ``beta``, as ``haze``. One loop
iteration is one tentative collision or one boundary event (megakernel).

The tables and the scene's constants come from the application (plugins import only
:mod:`analysis.constants`): :meth:`set_field` hands them in after loading. Debug
properties ``volume_scale`` and ``sun_scale`` (default 1) scale the two sources (the
power test). The medium's ``sigma_t0`` may differ from the slab's (the exact check of
``tests/test_perturbation_engine.py``: a medium 1.1 x the slab's). Not covered: panels and other surfaces (15.4), density files, other profiles.
"""

from __future__ import annotations

import math

#: Label of the walk's loops in Dr.Jit's kernel listings.
WALK_LABEL, SUN_LABEL = "perturbation walk", "perturbation sun ratio tracking"
#: Smallest |cos| used for a view direction's boundary distances (avoids 0 / 0) [1].
MU_TINY = 1e-12


def _float_property(props, name, default):
    return float(props[name]) if name in props else float(default)


def _make_class(mi):
    """The ``perturbation`` integrator class for the Mitsuba module ``mi`` (its variant set)."""
    import drjit as dr  # noqa: PLC0415 - Dr.Jit is loaded once mi's variant is set

    def hg(cos_t, g):
        return (1.0 - g * g) / (4.0 * math.pi * dr.power(1.0 + g * g - 2.0 * g * cos_t, 1.5))

    def relexp(x):
        """``(1 - exp(-x)) / x`` for x >= 0, its series below 1e-6."""
        small = x < 1e-6
        safe = dr.select(small, 1.0, x)
        return dr.select(small, 1.0 - 0.5 * x, (1.0 - dr.exp(-safe)) / safe)  # (Dr.Jit has no expm1)

    class PerturbationIntegrator(mi.SamplingIntegrator):
        """See the module docstring."""

        def __init__(self, props):
            mi.SamplingIntegrator.__init__(self, props)
            self.rr_depth = int(props["rr_depth"]) if "rr_depth" in props else 5
            self.volume_scale = _float_property(props, "volume_scale", 1.0)
            self.sun_scale = _float_property(props, "sun_scale", 1.0)
            self.f = None

        def set_field(self, field: dict) -> None:
            """Hand in the tables and constants (keys: ``smooth``, ``source`` textures,
            ``fetch(tex, x, mu, phi)``, ``medium`` (the ``hazeslab``), ``h`` [m],
            ``sigma_t0`` (the slab's) and ``sigma_scene`` (the medium's ``sigma_t0``) [1/m], ``majorant``
            ``>= sigma_scene (1 + a)`` and ``> 0``, ``residual_bar`` [1/m], ``albedo``, ``g``, ``ground_albedo``, ``E``,
            ``sun_dir`` (3,), ``tau_total``, ``shrink`` (1 - f w), ``sky``, ``ground``
            (the solver's ground radiance), per channel tuples where the solver's differ)."""
            self.f = dict(field)
            for name in ("albedo", "ground_albedo"):  # per channel
                self.f[name] = mi.Color3f(self.f[name])

        def aov_names(self):
            return []

        def to_string(self):
            return f"PerturbationIntegrator[rr_depth={self.rr_depth}]"

        # --- the plane-parallel field, Dr.Jit ---------------------------------------
        def _coords(self, p, d):
            f = self.f
            x = dr.clip((f["h"] - p.z) / f["h"], 0.0, 1.0)
            mu = dr.clip(d.z, -1.0, 1.0)
            sx, sy = f["sun_h"]
            dot, cross = d.x * sx + d.y * sy, dr.abs(d.x * sy - d.y * sx)
            phi = dr.select((dr.abs(dot) + cross) == 0.0, 0.0, dr.atan2(cross, dot))
            return x, mu, phi

        def _sun_cos(self, d):
            s = self.f["sun_dir"]
            return d.x * s[0] + d.y * s[1] + d.z * s[2]

        def _radiance(self, x, mu, phi, cos_s):
            """``L0_d`` (Color3f) arriving from view ``(mu, phi)`` at relative depth ``x``."""
            f = self.f
            mu0 = f["sun_dir"][2]
            T = mi.Color3f(f["tau_total"])
            k = mi.Color3f(f["shrink"])
            tp, Tp = k * T * x, k * T
            m = dr.maximum(dr.abs(mu), MU_TINY)
            down = mu > 0.0  # looking up: the light propagates downward
            a, b = 1.0 / mu0, 1.0 / m
            G_up = mu0 / (mu0 + m) * (dr.exp(-tp * a) - dr.exp(-Tp * a - (Tp - tp) * b))
            G_down = b * tp * dr.exp(-dr.minimum(a, b) * tp) * relexp(dr.abs(b - a) * tp)
            G = dr.select(down, G_down, G_up)
            I1 = f["E"] * f["albedo"] / k * hg(cos_s, f["g"]) * G
            edge = dr.select(down, mi.Color3f(f["sky"]) * dr.exp(-tp / m),
                             mi.Color3f(f["ground"]) * dr.exp(-(Tp - tp) / m))
            B = 1.0 - dr.exp(-dr.select(down, tp, Tp - tp) / m)
            return B * f["fetch"](f["smooth"], x, mu, phi) + I1 + edge

        def _in_scatter(self, x, mu, phi, cos_s):
            """``j0`` (Color3f): the tabulated diffuse in-scatter plus the direct beam's."""
            f = self.f
            mu0 = f["sun_dir"][2]
            direct = f["albedo"] * hg(cos_s, f["g"]) * f["E"] * dr.exp(-mi.Color3f(f["tau_total"]) * x / mu0)
            return f["fetch"](f["source"], x, mu, phi) + direct

        def _sigma_t(self, p, active):
            return self.f["sigma_scene"] * self.f["medium"].density(p, active)

        def _sun_difference(self, sampler, p, active):
            """``T - T0`` toward the sun from ``p`` (in the layer): ratio tracking of the
            residual ``sigma_t - sigma_t0`` at rate ``residual_bar`` (Float)."""
            f = self.f
            s = mi.Vector3f(f["sun_dir"])
            length = dr.maximum(f["h"] - p.z, 0.0) / f["sun_dir"][2]
            T0 = dr.exp(-f["sigma_t0"] * length)
            rb = f["residual_bar"]

            def body(sampler, t, w, act):
                t = t - dr.log(1.0 - sampler.next_1d(act)) / rb
                hit = act & (t < length)
                y = p + s * t
                w = dr.select(hit, w * (1.0 - (self._sigma_t(y, hit) - f["sigma_t0"]) / rb), w)
                return sampler, t, w, hit

            out = dr.while_loop((sampler, mi.Float(0.0), mi.Float(1.0), mi.Bool(active)), lambda *s: s[-1], body,
                                label=SUN_LABEL)
            return T0 * (out[2] - 1.0)

        # --- the walk ------------------------------------------------------------------
        def sample(self, scene, sampler, ray, medium=None, active=True):
            if self.f is None:
                raise RuntimeError("perturbation: set_field was not called (the engine hands the tables in)")
            f = self.f
            h = f["h"]
            o, d = mi.Point3f(ray.o), mi.Vector3f(ray.d)
            x, mu, phi = self._coords(o, d)
            L0 = self._radiance(x, mu, phi, self._sun_cos(d))
            # an eye above the layer starts the walk where its ray enters the top
            above = o.z > h
            t_in = dr.select(above & (d.z < 0.0), (h - o.z) / d.z, 0.0)
            o = mi.Point3f(dr.select(above, o + d * t_in, o))
            alive = mi.Bool(active) & ~(above & (d.z >= 0.0))
            state = (sampler, o, d, mi.Color3f(1.0), mi.Color3f(0.0), mi.UInt32(0), alive)
            out = dr.while_loop(state, lambda *s: s[-1], lambda *s: self._step(*s), label=WALK_LABEL)
            return L0 + out[4], mi.Bool(True), []

        # One tentative collision or boundary event of the walk (a Dr.Jit loop body).
        def _step(self, sampler, o, d, beta, score, depth, active):
            f = self.f
            h, sig0 = f["h"], f["sigma_t0"]
            sbar = f["majorant"]
            t = -dr.log(1.0 - sampler.next_1d(active)) / sbar
            t_top = dr.select(d.z > 0.0, (h - o.z) / d.z, dr.inf)
            t_gnd = dr.select(d.z < 0.0, -o.z / d.z, dr.inf)
            top = active & (t >= t_top) & (t_top <= t_gnd)
            gnd = active & (t >= t_gnd) & ~top
            coll = active & ~(top | gnd)

            p = mi.Point3f(dr.select(gnd, mi.Point3f(o.x + d.x * t_gnd, o.y + d.y * t_gnd, 0.0), o + d * t))
            st = self._sigma_t(p, coll)
            x, mu, phi = self._coords(p, d)
            cos_s = self._sun_cos(d)
            src = self._in_scatter(x, mu, phi, cos_s) - self._radiance(x, mu, phi, cos_s)
            score = dr.select(coll, score + beta * ((st - sig0) / sbar * self.volume_scale) * src, score)
            real = coll & (sampler.next_1d(coll) * sbar < st)

            # the sun's T - T0 at a real collision and at the ground
            nee = real | gnd
            dT = self._sun_difference(sampler, p, nee) * (f["E"] * self.sun_scale)
            mu0 = f["sun_dir"][2]
            score = dr.select(real, score + beta * (f["albedo"] * hg(cos_s, f["g"]) * dT), score)
            score = dr.select(gnd, score + beta * (f["ground_albedo"] / math.pi * mu0 * dT), score)

            # the next direction: HG about d, or the cosine about +z at the ground
            u1, u2 = sampler.next_1d(nee), sampler.next_1d(nee)
            g = f["g"]
            if abs(g) < 1e-6:
                ct = 1.0 - 2.0 * u1
            else:
                sq = (1.0 - g * g) / (1.0 - g + 2.0 * g * u1)
                ct = (1.0 + g * g - sq * sq) / (2.0 * g)
            ct = dr.clip(ct, -1.0, 1.0)
            st_ = dr.sqrt(dr.maximum(1.0 - ct * ct, 0.0))
            ps = 2.0 * math.pi * u2
            local = mi.Vector3f(st_ * dr.cos(ps), st_ * dr.sin(ps), ct)
            d_hg = mi.Frame3f(d).to_world(local)
            d_gnd = mi.warp.square_to_cosine_hemisphere(mi.Point2f(u1, u2))
            d = dr.normalize(dr.select(real, d_hg, dr.select(gnd, d_gnd, d)))
            beta = dr.select(real, beta * f["albedo"], dr.select(gnd, beta * f["ground_albedo"], beta))
            o = mi.Point3f(p)
            d = mi.Vector3f(d)
            depth = dr.select(nee, depth + 1, depth)

            # Russian roulette on the throughput, as haze (continue with min(max beta, 1))
            q = dr.minimum(dr.max(beta), 1.0)
            rr = nee & (depth >= self.rr_depth)
            keep = ~rr | (sampler.next_1d(rr) < q)
            beta = dr.select(rr & keep, beta / q, beta)
            active = active & ~top & keep & (dr.max(beta) > 0.0)
            return sampler, o, d, beta, score, depth, active

    return PerturbationIntegrator


_CLASS = {}


def register(mi) -> None:
    """Register ``perturbation`` with ``mi`` (its variant set; called by
    :mod:`hazestudy.engines.perturbation`, not by :func:`plugins.register_all`)."""
    if "cls" not in _CLASS:
        _CLASS["cls"] = _make_class(mi)
        mi.register_integrator("perturbation", lambda props: _CLASS["cls"](props))
