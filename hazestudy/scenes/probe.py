"""The light-profile probe: its depths and the direct sun it cannot see."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .params import fail

if TYPE_CHECKING:  # the spec imports this module to build itself
    from .spec import SceneSpec


from plugins.haze_medium import optical_depth


def place_probe(spec: SceneSpec) -> None:
    p = spec.params
    h = p["h"]
    for d in p["probe_depths"]:
        if not 0 <= d < h:
            fail("probe_depths", p["probe_depths"], f"depth {d:g} m must lie in [0, h = {h:g} m)")
    z = [h - d for d in p["probe_depths"]]
    n = len(z)
    spec.xml.update({"z_values": ", ".join(repr(v) for v in z), "width": p["width"], "height": n * p["height"]})
    spec.derived["probe"] = {
        "z_m": z, "depths_m": p["probe_depths"], "rows_per_depth": p["height"],
        "direct_sun": probe_direct_sun(p).tolist(),
        "direct_sun_note": "E_sun exp(-tau_sun(z)) / (4 pi), not in the image (delta light); "
                           "smooth profile (noise ignored)",
    }


def probe_direct_sun(params: dict) -> np.ndarray:
    """Direct-sun part of the mean radiance, ``E_sun exp(-tau(z)/sin(e)) / (4 pi)``, (n_depths, 3).

    ``tau(z)`` is the vertical optical depth from ``z`` to the top of the medium box
    (:func:`plugins.haze_medium.optical_depth`, smooth profile: the noise is ignored).
    """
    z = np.array([params["h"] - d for d in params["probe_depths"]], dtype=np.float64)
    sigma_t = [1.0 / m for m in params["mfp"]]
    tau = optical_depth(z, np.full_like(z, math.inf), sigma_t, 0.0, params["h"], params["profile"],
                        params["scale_height"], params["edge_width"])
    sin_e = math.sin(math.radians(params["sun_elevation"]))
    return params["sun_irradiance"] * np.exp(-tau / sin_e) / (4.0 * math.pi)
