"""Discrete-ordinates reference for the plane-parallel haze slab (DISORT via ``disortpp``).

A homogeneous layer of vertical optical depth ``T`` (top ``tau = 0``, ground
``tau = T``), single-scattering albedo ``w`` and Henyey-Greenstein asymmetry ``g``,
lit by a sun of irradiance ``E`` (on a plane normal to the beam) at elevation ``h``
(``mu0 = sin h``), an isotropic sky of radiance ``L_sky`` on the layer top, and a
Lambertian ground of albedo ``A``. The transfer equation solved is

    mu dI/dtau = I - w int p(w_in . w_out) I dOmega' - w E p(Theta) exp(-tau / mu0),

``p`` the HG phase function normalised to 1 over the sphere (Mitsuba's convention),
``p(c) = (1 - g^2) / (4 pi (1 + g^2 - 2 g c)^1.5)``. All radiances are in the units of
``E`` per steradian (equivalently of ``L_sky``); no factor pi anywhere.

Conventions of this module (the caller's, not DISORT's). A *view direction* ``v`` is
where an eye looks; the radiance it sees propagates along ``-v``. ``mu_view = v_z``
(positive looking up); ``phi_view`` is the azimuth of ``v`` measured from the azimuth
of the sun's *position* (0 = looking toward the sun), in degrees. Irradiance normals
use a frame with x toward the sun's azimuth and z up. Internally DISORT works with the
propagation cosine ``mu_d = -mu_view`` and relative azimuth ``phi_d - phi_beam``, which
equals ``phi_view``; the scattering angle is
``cos Theta = mu_view mu0 + sqrt(1 - mu_view^2) sqrt(1 - mu0^2) cos phi_view``.

How a pixel's value is made (measured in ``tests/test_disort.py``):

* DISORT (``disortpp``, delta-M, Nakajima-Tanaka TMS/IMS intensity correction) gives the
  diffuse intensity on a table of propagation cosines (``MU_*``: log-spaced down to
  ``MU_MIN`` and then uniform) times ``streams + 1`` azimuths in [0, 180] deg, at each
  optical depth asked for.
* From the table the closed-form, sharp parts are subtracted: the TMS single scattering
  of the sun (exact HG, delta-M-scaled depth, see :func:`single_scatter`; it equals the
  solver's own TMS term to 1e-11), the uncollided sky ``L_sky exp(-tau'/|mu|)`` and the
  uncollided ground ``I_g exp(-(T' - tau')/mu)``. What remains is the delta-M multiple
  scattering (plus the solver's small IMS term): a cosine series of degree
  ``streams - 1`` in azimuth, recovered exactly by a DCT-I of the ``streams + 1``
  azimuths, and smooth in ``s(|mu|)`` once divided by ``B = 1 - exp(-d'/|mu|)`` (``d'``
  the scaled optical distance to the boundary the light comes from): a cubic spline in
  ``s`` per Fourier term. The closed-form parts are added back at the pixel's own
  direction. Against the solver asked for the exact directions: <= 2e-5 relative
  (``MU_STEP`` 0.5: 2e-6, 1.0: 9e-5), boundaries and grazing angles included.
* Depths are never interpolated: every depth asked for is solved for (one DISORT run
  for all new depths of a call) and its table cached. Interpolating in depth to 1e-4
  would need nodes closer than ~3 % of the distance to the nearer boundary (the
  solver's fast modes ``exp(-k tau)``, ``k`` up to ~1/mu_min, die out only over a few
  ``1/k``), i.e. hundreds of depths, each as costly as an exact one.

Horizontal views: DISORT forbids ``mu = 0``; the table stops at ``MU_MIN = 1e-8`` and
``|mu| < MU_MIN`` uses it (the field is linear in ``mu`` there, so the error is about
``MU_MIN |dI/dmu| / I``: 1e-8 inside, ~1e-8 / d at an optical distance d from a
boundary). Inside the layer ``mu_view = 0`` is the mean of the two limits (they agree).
On a boundary it belongs to the outside: at the top (``tau = 0``) a view with
``mu_view >= 0`` never enters the layer and sees ``L_sky``; at the ground (``tau = T``)
a view with ``mu_view <= 0`` sees the ground's radiance ``I_g = A/pi (F_dir + F_down)``.

Albedo 1 is passed to DISORT as 1: the solver dithers it internally (measured: albedo 1
and ``1 - 1e-12`` agree to 1e-8 relative at ``T = 1000``; ``R + T = 1`` to 1e-8).
A sun cosine equal to a quadrature cosine is handled by the solver (continuous to 1e-7).

Streams: 64 is enough for ``|g| <= 0.9`` (against 128: 8e-6); ``g = 0.95`` needs 128
(64 is off by 1.5 % in the aureole at ``tau = 0.5``).

Why ``disortpp``: measured here against ``nanodisort`` 0.3.0 (cdisort bindings) and
``PythonicDISORT`` 1.8 on one slab (tau 10, albedo 0.99, g 0.85, 64 streams, against 128):
disortpp and nanodisort agree with each other to 2e-11 and with 128 streams to 3.6e-7
(6e-6 at tau 1000, albedo 1); PythonicDISORT's cosine interpolation is off by 8e-3
(1.5e-3 at tau 1000). disortpp solved in 0.17 s against nanodisort's 0.31 s, accepts
albedo exactly 1 (dithered internally) and a sun cosine equal to a quadrature cosine
(nanodisort stops with an error there); PythonicDISORT refuses albedo 1. Licences:
disortpp and nanodisort GPL-3.0-or-later, PythonicDISORT MIT. ``pydisort`` 1.8.13 was
not tried (it needs a torch download of several GB). disortpp applies an intensity
correction only with ``intensity_corr_buras=True``; with ``intensity_corr_nakajima=True``
and no phase-function table that is the older Nakajima-Tanaka correction, which works
(with the nakajima flag alone nothing is corrected and the aureole is off by 1.4e-3).

The package: :mod:`.slab` (the slab and its closed forms) -> :mod:`.solution` (the solved,
tabulated field; the hemisphere quadrature of its irradiance in :mod:`.quadrature`) ->
:mod:`.cached` (one solution per slab).
"""

from __future__ import annotations

from .cached import CACHE_SIZE, irradiance, mean_intensity, radiance, solve
from .slab import DEFAULT_STREAMS, Slab, beam_path_factor, hg_phase, single_scatter
from .solution import IRRADIANCE_ORDER, Solution, solver_version

__all__ = ["CACHE_SIZE", "irradiance", "mean_intensity", "radiance", "solve", "DEFAULT_STREAMS", "Slab",
           "beam_path_factor", "hg_phase", "single_scatter", "IRRADIANCE_ORDER", "Solution", "solver_version"]
