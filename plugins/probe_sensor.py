"""``probe``: a sensor whose film rows measure the mean radiance at points on a vertical line.

The film's rows form ``len(z_values)`` equal blocks; block ``i`` belongs to the point
``(x, y, z_i)``; every sample of that block
leaves the point in a direction drawn uniformly from the unit sphere (pdf ``1/(4 pi)``)
with weight 1, so each pixel is an unbiased estimate of the mean radiance

    N(z_i) = 1/(4 pi) * integral over the sphere of L(z_i, w) dw  =  fluence / (4 pi),

the quantity of the paper's eq. (6). All pixels of a block estimate the same number: the
block mean is the estimate, the spread across pixels (or passes) its noise.

A delta (``directional``) emitter is never hit by such rays: its direct part
``E_sun * exp(-tau_sun(z)) / (4 pi)`` is not in the image and must be added
analytically (:func:`hazestudy.scenes.probe_direct_sun`).

Properties
----------
``z_values`` (string): comma-separated heights z_i [scene units], one per block of film rows.
``x``, ``y`` (float, default 0): the lateral position of the line.
``medium`` (reference): the medium the points lie in (required inside a medium).
A ``film`` child (height a multiple of the number of z values) and a ``sampler`` child as usual.
"""

from __future__ import annotations

import drjit as dr

#: The plugin class, built by :func:`register` once the variant is set.
ProbeSensor = None


def _parse_z_values(text: str) -> list[float]:
    try:
        values = [float(v) for v in str(text).replace(" ", "").split(",") if v]
    except ValueError as exc:
        raise ValueError(f"probe: z_values must be comma-separated numbers, not {text!r}") from exc
    if not values:
        raise ValueError("probe: z_values is empty")
    return values


def _make_class(mi):
    class ProbeSensor(mi.Sensor):
        def __init__(self, props):
            super().__init__(props)
            self.z_list = _parse_z_values(props.get("z_values", ""))
            self.x = float(props.get("x", 0.0))
            self.y = float(props.get("y", 0.0))
            rows = self.film().size()[1]
            if rows % len(self.z_list):
                raise ValueError(
                    f"probe: film height {rows} must be a multiple of the number of z_values ({len(self.z_list)})"
                )
            self.z_values = mi.Float(self.z_list)
            self.m_needs_sample_3 = True  # the direction comes from the "aperture" sample

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            rows = len(self.z_list)
            row = mi.UInt32(dr.clip(dr.floor(sample2.y * rows), 0, rows - 1))
            z = dr.gather(mi.Float, self.z_values, row, active)
            origin = mi.Point3f(self.x, self.y, z)
            direction = mi.warp.square_to_uniform_sphere(sample3)
            ray = mi.Ray3f(origin, direction)
            ray.time = time
            # uniform sphere: L / (4 pi pdf) = L, the weight is 1
            return ray, mi.Spectrum(1.0)

        def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
            ray, weight = self.sample_ray(time, sample1, sample2, sample3, active)
            return mi.RayDifferential3f(ray), weight

        def bbox(self):
            zs = self.z_list
            return mi.ScalarBoundingBox3f([self.x, self.y, min(zs)], [self.x, self.y, max(zs)])

        def to_string(self):
            return f"ProbeSensor[x={self.x}, y={self.y}, z_values={self.z_list}]"

    return ProbeSensor


def register(mi) -> None:
    """Register ``probe`` with the Mitsuba module ``mi`` (its variant set; called by
    :func:`plugins.register_all`)."""
    global ProbeSensor
    ProbeSensor = _make_class(mi)
    mi.register_sensor("probe", lambda props: ProbeSensor(props))
