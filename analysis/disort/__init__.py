"""Discrete-ordinates reference for the plane-parallel haze slab (DISORT via ``disortpp``).

A homogeneous layer of vertical optical depth ``T`` (top ``tau = 0``, ground ``tau = T``),
albedo ``w``, Henyey-Greenstein ``g``, under a sun, an isotropic sky and a Lambertian
ground; radiances in the units of the sun's irradiance per steradian. A *view direction*
is where an eye looks (``mu_view > 0`` looking up, azimuth from the sun's position).
The package: :mod:`.slab` (the slab and its closed forms) -> :mod:`.solution` (the solved,
tabulated field; the hemisphere quadrature of its irradiance in :mod:`.quadrature`) ->
:mod:`.cached` (one solution per slab). The equation, the conventions in full, how a
pixel's value is made, its measured accuracy and why ``disortpp``: docs/DISORT.md.
"""

from __future__ import annotations

from .cached import CACHE_SIZE, irradiance, mean_intensity, radiance, solve
from .slab import DEFAULT_STREAMS, Slab, beam_path_factor, hg_phase, single_scatter
from .solution import IRRADIANCE_ORDER, Solution, solver_version

__all__ = ["CACHE_SIZE", "irradiance", "mean_intensity", "radiance", "solve", "DEFAULT_STREAMS", "Slab",
           "beam_path_factor", "hg_phase", "single_scatter", "IRRADIANCE_ORDER", "Solution", "solver_version"]
