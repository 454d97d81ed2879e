"""The ``table`` method under a moving sun: tables solved at a grid of sun elevations,
blended linearly to the sun of the frame, and what that blend costs in colour.

A table (:mod:`analysis.corrected.table`) is solved for one sun. A shader whose sun moves
either rebuilds it (:func:`analysis.corrected.table.build_table`, seconds) or keeps tables at
grid elevations ``e_lo < e_hi`` and fetches ``(1 - w) T(e_lo) + w T(e_hi)`` (two filtered
fetches per lookup, or one blended upload per frame), with ``w`` linear in the variable
of :data:`VARIABLES`:

* ``elevation``: ``w = (e - e_lo) / (e_hi - e_lo)``;
* ``mu0``: the same in ``sin(e)``, the cosine of the sun's zenith angle.

:func:`interpolation_error` scores the blended table's image against the image of the
table solved at that sun, both by :func:`analysis.corrected.methods.table_radiance` on the
same geometry: CIEDE2000 as CIELAB relative to the scene white under that sun (the
corrected methods show their linear radiance: the display model of the report). At a
grid node (``w`` = 0 or 1) the blend is that node's table and the error is 0.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from analysis import perception
from analysis.corrected.methods import table_radiance
from analysis.corrected.physics import ScenePhysics
from analysis.corrected.table import DisortTable

#: Interpolation variable -> its value at a sun elevation [deg].
VARIABLES = {"elevation": lambda e: float(e), "mu0": lambda e: math.sin(math.radians(e))}


def weight(elevation: float, lo: float, hi: float, variable: str = "elevation") -> float:
    """The blend weight of the upper node ``hi`` for a sun at ``elevation`` [deg] between
    nodes ``lo < hi`` [deg], linear in ``variable`` (:data:`VARIABLES`)."""
    if variable not in VARIABLES:
        raise ValueError(f"interpolation variable {variable!r}: choose from {', '.join(VARIABLES)}")
    if not lo < hi:
        raise ValueError(f"sun grid nodes must satisfy lo < hi, got {lo}, {hi}")
    f = VARIABLES[variable]
    return (f(elevation) - f(lo)) / (f(hi) - f(lo))


def blend(lo: DisortTable, hi: DisortTable, w: float) -> DisortTable:
    """``(1 - w) lo + w hi`` of two tables of one resolution and one haze: only the sun may
    differ between them (checked through their optical depths; a table does not record
    its albedo or g, which the caller keeps)."""
    if lo.resolution != hi.resolution:
        raise ValueError(f"tables of different resolutions: {lo.resolution} and {hi.resolution}")
    if not np.allclose(lo.tau_total, hi.tau_total, rtol=1e-12):
        raise ValueError("tables of different hazes (optical depths differ): only the sun may change between them")
    if w == 0:
        return lo
    if w == 1:
        return hi
    return dataclasses.replace(lo, radiance=(1 - w) * lo.radiance + w * hi.radiance,
                               irradiance=(1 - w) * lo.irradiance + w * hi.irradiance)


def at_sun(physics: ScenePhysics, elevation_deg: float) -> ScenePhysics:
    """``physics`` with its sun at ``elevation_deg`` [deg] (azimuth kept)."""
    return dataclasses.replace(physics, sun_elevation_deg=float(elevation_deg))


def interpolation_error(geometry, physics: ScenePhysics, white, exact: DisortTable, lo: DisortTable,
                        hi: DisortTable, w: float, mask=None) -> np.ndarray:
    """CIEDE2000 per pixel of the image of ``blend(lo, hi, w)`` against the image of
    ``exact`` (the table solved for ``physics``' sun), on ``geometry`` with its sun set to
    ``physics``' sun, both as CIELAB relative to ``white`` (3,); the pixels of ``mask``
    (default all) as a 1-D array."""
    g = dataclasses.replace(geometry, sun_dir=physics.sun_dir)
    truth = table_radiance(g, physics, exact)
    got = table_radiance(g, physics, blend(lo, hi, w))
    de = perception.delta_e_2000(perception.reference_lab(got, white), perception.reference_lab(truth, white))
    return de[mask] if mask is not None else de.ravel()
