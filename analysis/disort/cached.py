"""The module's API: one cached :class:`~analysis.disort.solution.Solution` per slab."""

from __future__ import annotations

import numpy as np

from .slab import Slab
from .solution import IRRADIANCE_ORDER, Solution

_CACHE: dict = {}


#: Solutions kept by :func:`solve` (the least recently used dropped first) [1].
CACHE_SIZE = 64


def solve(slab: Slab) -> Solution:
    """The :class:`Solution` of ``slab``, cached per slab (a frozen, hashable dataclass)."""
    if not isinstance(slab, Slab):
        raise TypeError(f"slab: expected Slab, got {type(slab).__name__}")
    sol = _CACHE.pop(slab, None) or Solution(slab)
    _CACHE[slab] = sol
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    return sol


def radiance(slab: Slab, tau, mu_view, phi_view_deg) -> np.ndarray:
    """:meth:`Solution.radiance` of the cached solution of ``slab``."""
    return solve(slab).radiance(tau, mu_view, phi_view_deg)


def mean_intensity(slab: Slab, tau) -> tuple:
    """:meth:`Solution.mean_intensity` (diffuse, total) of the cached solution of ``slab``."""
    return solve(slab).mean_intensity(tau)


def irradiance(slab: Slab, tau, normal, order: int = IRRADIANCE_ORDER) -> np.ndarray:
    """:meth:`Solution.irradiance` of the cached solution of ``slab``."""
    return solve(slab).irradiance(tau, normal, order)
