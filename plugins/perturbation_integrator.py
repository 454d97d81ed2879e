"""``perturbation``: the random walk of ``dL = L - L0`` (docs/PHYSICS.md 15.6) in Dr.Jit, for a
``hazeslab`` of the uniform profile, grey, with the noise or a density file, the ground and
target panels in the layer.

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
mu0 (T - T0)`` and bounces by the cosine; a panel (15.4; a scene of the panels alone,
intersected once per flight direction, the distance carried through null collisions)
scores its surface source ``a/pi [E0(z, n) + E (T - T0) max(0, n . s)] - L0_d(z, -v)`` (``E0``
the slab's irradiance on the face's normal: a table in depth per normal, plus the direct
beam in closed form; the back face black, ``a = 0``, as the scene's one-sided ``diffuse``) and bounces by the cosine about the
face's normal with weight ``a``; every sun ray also tests the panels (``T = 0`` in their
shadow); through the top the walk ends. Russian roulette
from ``rr_depth`` bounces on the largest channel of ``beta``, as ``haze``. One loop
iteration is one tentative collision or one boundary event (megakernel).

The tables and the scene's constants come from the application (plugins import only
:mod:`analysis.constants`): :meth:`set_field` hands them in after loading. Debug
properties ``volume_scale``, ``sun_scale``, ``surface_scale`` (default 1) scale the three
sources (the power tests); ``zeroth_order`` (default 0) keeps only the panels' surface source
carried to the eye by extinction alone, no walk: 15.5's check against ``--engine disort``. The medium's ``sigma_t0`` may differ from the slab's (the exact check of
``tests/test_perturbation_engine.py``: a medium 1.1 x the slab's). A density file is the medium's own (``density`` looks it up; the
majorant and ``residual_bar`` come from its voxels' range). Not covered: surfaces outside the layer, other profiles.
"""

from __future__ import annotations

import math

#: Label of the walk's loops in Dr.Jit's kernel listings.
WALK_LABEL, SUN_LABEL = "perturbation walk", "perturbation sun ratio tracking"
#: Smallest |cos| used for a view direction's boundary distances (avoids 0 / 0) [1].
MU_TINY = 1e-12
#: Two panel normals are the same when their cosine exceeds 1 - this [1].
NORMAL_MATCH = 1e-4
#: A walk leaving a panel starts this far off it along the face normal, x (1 + |p|_max) [m/m].
SPAWN_OFFSET = 1e-5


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
            self.surface_scale = _float_property(props, "surface_scale", 1.0)
            self.zeroth_order = _float_property(props, "zeroth_order", 0.0) > 0.0
            self.f = None

        def set_field(self, field: dict) -> None:
            """Hand in the tables and constants (keys: ``smooth``, ``source`` textures,
            ``fetch(tex, x, mu, phi)``, ``medium`` (the ``hazeslab``), ``h`` [m],
            ``sigma_t0`` (the slab's) and ``sigma_scene`` (the medium's ``sigma_t0``) [1/m], ``majorant``
            ``>= sigma_scene (1 + a)`` and ``> 0``, ``residual_bar`` [1/m], ``albedo``, ``g``, ``ground_albedo``, ``E``,
            ``sun_dir`` (3,), ``tau_total``, ``shrink`` (1 - f w), ``sky``, ``ground``
            (the solver's ground radiance), per channel tuples where the solver's differ);
            ``panels``: None (no surfaces but the ground) or a dict ``scene`` (a Mitsuba scene
            of the panels alone), ``albedo`` (front, per channel), ``back_albedo``,
            ``normals`` (K face normals, world: the fronts and the backs), ``x_lo``, ``x_hi`` and ``irradiance``
            (K x 3 arrays of the slab's diffuse irradiance on each normal at uniform relative
            depths ``x_lo .. x_hi``)."""
            self.f = dict(field)
            for name in ("albedo", "ground_albedo"):  # per channel
                self.f[name] = mi.Color3f(self.f[name])
            panels = self.f.get("panels")
            if panels is not None:
                panels = dict(panels)
                panels["albedo"], panels["back_albedo"] = mi.Color3f(panels["albedo"]), mi.Color3f(panels["back_albedo"])
                panels["irradiance"] = [[mi.Float(list(map(float, ch))) for ch in k] for k in panels["irradiance"]]
                panels["nodes"] = len(panels["irradiance"][0][0])
                self.f["panels"] = panels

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
            residual ``sigma_t - sigma_t0`` at rate ``residual_bar``; ``T = 0`` where a panel
            blocks the sun ray (Float)."""
            f = self.f
            s = mi.Vector3f(f["sun_dir"])
            if f.get("panels") is not None:
                blocked = f["panels"]["scene"].ray_test(mi.Ray3f(p, s), active)
                active = mi.Bool(active) & ~blocked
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
            if f.get("panels") is not None:
                return dr.select(blocked, -T0, T0 * (out[2] - 1.0))
            return T0 * (out[2] - 1.0)

        # --- the panels (15.3) -----------------------------------------------------------
        def _panel_hit(self, o, d, active):
            """Distance [m] to the first panel along ``(o, d)`` (inf if none) and its face normal."""
            si = self.f["panels"]["scene"].ray_intersect(mi.Ray3f(o, d), active)
            hit = active & si.is_valid()
            return dr.select(hit, si.t, dr.inf), mi.Vector3f(si.n)

        def _panel_irradiance(self, x, n):
            """The slab's diffuse irradiance (Color3f) at relative depth ``x`` on the panel
            normal of the K tabulated ones (fronts and backs) that ``n`` is."""
            P = self.f["panels"]
            m = P["nodes"]
            u = dr.clip((x - P["x_lo"]) / max(P["x_hi"] - P["x_lo"], 1e-12), 0.0, 1.0) * (m - 1)
            i = mi.UInt32(dr.minimum(dr.floor(u), m - 2.0))
            w = u - mi.Float(i)
            out = mi.Color3f(0.0)
            for nk, table in zip(P["normals"], P["irradiance"]):
                match = (n.x * nk[0] + n.y * nk[1] + n.z * nk[2]) > 1.0 - NORMAL_MATCH
                val = [(1.0 - w) * dr.gather(mi.Float, ch, i) + w * dr.gather(mi.Float, ch, i + 1) for ch in table]
                out = dr.select(match, mi.Color3f(*val), out)
            return out

        def _surface_source(self, p, d, n, front, dT):
            """The surface's ``a/pi [E0 + E (T - T0) max(0, n . s)] - L0_d(p, -d)`` (15.3) at a
            panel point ``p`` met along view direction ``d`` (Color3f), ``n`` the face's normal
            (toward the walk), ``dT`` the sun's ``T - T0`` (already times ``E``)."""
            f, P = self.f, self.f["panels"]
            x, mu, phi = self._coords(p, d)
            cos_n = dr.maximum(self._sun_cos(n), 0.0)
            T0 = dr.exp(-mi.Color3f(f["tau_total"]) * x / f["sun_dir"][2])
            E0 = self._panel_irradiance(x, n) + f["E"] * T0 * cos_n
            a = dr.select(front, P["albedo"], P["back_albedo"])
            src = a / math.pi * E0 - self._radiance(x, mu, phi, self._sun_cos(d))
            return src * self.surface_scale + a / math.pi * (cos_n * dT)

        def _zeroth(self, o, d, active):
            """15.5: the panel's surface source carried to the eye by extinction alone
            (``exp(-sigma_t t)``, the medium's own ``sigma_t`` of a plane-parallel haze in the
            layer), no sun difference, no walk (Color3f)."""
            f = self.f
            if f.get("panels") is None:
                return mi.Color3f(0.0)
            t, n = self._panel_hit(o, d, active)
            hit = active & dr.isfinite(t)
            front = dr.dot(n, d) < 0.0
            n = dr.select(front, n, -n)
            p = o + d * dr.select(hit, t, 0.0)
            seg = dr.select(dr.abs(d.z) > MU_TINY,
                            dr.abs(dr.clip(p.z, 0.0, f["h"]) - dr.clip(o.z, 0.0, f["h"])) / dr.abs(d.z), t)
            src = self._surface_source(p, d, n, front, mi.Float(0.0))
            return dr.select(hit, dr.exp(-f["sigma_scene"] * seg) * src, 0.0)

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
            if self.zeroth_order:
                return L0 + self._zeroth(o, d, alive), mi.Bool(True), []
            # the distance to the next panel along the flight and its normal, found again
            # after each change of direction (``stale``), carried through null collisions
            state = (sampler, o, d, mi.Color3f(1.0), mi.Color3f(0.0), mi.UInt32(0), mi.Float(dr.inf),
                     mi.Vector3f(0.0, 0.0, 1.0), mi.Bool(True), alive)
            out = dr.while_loop(state, lambda *s: s[-1], lambda *s: self._step(*s), label=WALK_LABEL)
            return L0 + out[4], mi.Bool(True), []

        # One tentative collision or boundary event of the walk (a Dr.Jit loop body).
        def _step(self, sampler, o, d, beta, score, depth, t_srf, n_srf, stale, active):
            f = self.f
            h, sig0 = f["h"], f["sigma_t0"]
            sbar = f["majorant"]
            panels = f.get("panels") is not None
            if panels:
                need = active & stale
                t_new, n_new = self._panel_hit(o, d, need)
                t_srf, n_srf = dr.select(need, t_new, t_srf), dr.select(need, n_new, n_srf)
            t = -dr.log(1.0 - sampler.next_1d(active)) / sbar
            t_top = dr.select(d.z > 0.0, (h - o.z) / d.z, dr.inf)
            t_gnd = dr.select(d.z < 0.0, -o.z / d.z, dr.inf)
            srf = active & (t >= t_srf) & (t_srf <= dr.minimum(t_top, t_gnd)) if panels else mi.Bool(False)
            top = active & ~srf & (t >= t_top) & (t_top <= t_gnd)
            gnd = active & ~srf & (t >= t_gnd) & ~top
            coll = active & ~(top | gnd | srf)

            p = mi.Point3f(dr.select(gnd, mi.Point3f(o.x + d.x * t_gnd, o.y + d.y * t_gnd, 0.0), o + d * t))
            front = dr.dot(n_srf, d) < 0.0
            n_face = dr.select(front, n_srf, -n_srf)  # toward the side the walk came from
            if panels:
                p_s = o + d * t_srf
                p_s = p_s + n_face * (SPAWN_OFFSET * (1.0 + dr.max(dr.abs(p_s))))
                p = mi.Point3f(dr.select(srf, p_s, p))
            st = self._sigma_t(p, coll)
            x, mu, phi = self._coords(p, d)
            cos_s = self._sun_cos(d)
            src = self._in_scatter(x, mu, phi, cos_s) - self._radiance(x, mu, phi, cos_s)
            score = dr.select(coll, score + beta * ((st - sig0) / sbar * self.volume_scale) * src, score)
            real = coll & (sampler.next_1d(coll) * sbar < st)

            # the sun's T - T0 at a real collision and at the ground; a panel's source (15.3)
            nee = real | gnd | srf
            dT = self._sun_difference(sampler, p, nee) * (f["E"] * self.sun_scale)
            mu0 = f["sun_dir"][2]
            score = dr.select(real, score + beta * (f["albedo"] * hg(cos_s, f["g"]) * dT), score)
            score = dr.select(gnd, score + beta * (f["ground_albedo"] / math.pi * mu0 * dT), score)
            if panels:
                score = dr.select(srf, score + beta * self._surface_source(p, d, n_face, front, dT), score)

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
            d_new = dr.select(real, d_hg, d_gnd)
            if panels:
                d_new = dr.select(srf, mi.Frame3f(n_face).to_world(d_gnd), d_new)
                a_srf = dr.select(front, f["panels"]["albedo"], f["panels"]["back_albedo"])
                beta = dr.select(srf, beta * a_srf, beta)
            d = dr.normalize(dr.select(nee, d_new, d))
            beta = dr.select(real, beta * f["albedo"], dr.select(gnd, beta * f["ground_albedo"], beta))
            o = mi.Point3f(p)
            d = mi.Vector3f(d)
            depth = dr.select(nee, depth + 1, depth)
            t_srf = dr.select(coll & ~real, t_srf - t, t_srf)
            stale = nee

            # Russian roulette on the throughput, as haze (continue with min(max beta, 1))
            q = dr.minimum(dr.max(beta), 1.0)
            rr = nee & (depth >= self.rr_depth)
            keep = ~rr | (sampler.next_1d(rr) < q)
            beta = dr.select(rr & keep, beta / q, beta)
            active = active & ~top & keep & (dr.max(beta) > 0.0)
            return sampler, o, d, beta, score, depth, t_srf, n_srf, stale, active

    return PerturbationIntegrator


_CLASS = {}


def register(mi) -> None:
    """Register ``perturbation`` with ``mi`` (its variant set; called by
    :mod:`hazestudy.engines.perturbation`, not by :func:`plugins.register_all`)."""
    if "cls" not in _CLASS:
        _CLASS["cls"] = _make_class(mi)
        mi.register_integrator("perturbation", lambda props: _CLASS["cls"](props))
