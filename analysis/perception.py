"""The perceptual side of the comparison: CIE L*a*b* relative to the light at the layer top.

Two images are compared in CIELAB (CIE 1976 L*a*b*), both relative to ``N0``, the
mean radiance at the layer top (the paper's ``rgb_light``):

* The reference (linear radiance, Rec.709/sRGB primaries) is divided channel by
  channel by ``N0`` (a von Kries white balance to the light at the layer top), taken
  to XYZ with the sRGB matrix and to L*a*b* with the white ``(1, 1, 1)`` -> D65. A
  pixel as bright as ``N0`` in every channel is ``L* = 100, a* = b* = 0``.
* The model's display value ``v = rgb_haze / rgb_light`` (eqs. 9/10, one value per
  channel) is a *perceptual lightness*: the Weber-Fechner law makes equal steps of
  ``v`` equal perceived steps. It is decoded as ``L* = 100 v`` per channel with the
  inverse CIE lightness function (CIE 15:2004, eq. 8.1 inverted)::

      Y / Yn = ((L* + 16) / 116)^3          for L* > 8
      Y / Yn = L* / kappa, kappa = 24389/27  for L* <= 8   (linear, also below 0)

  giving a linear value relative to ``N0``, which then goes through the same
  XYZ -> L*a*b* conversion as the reference. A grey display value ``v`` therefore
  decodes to exactly ``L* = 100 v``.

CIEDE2000 maps (:func:`delta_e_2000`) are colour-science's
``colour.delta_E(..., method="CIE 2000")``. CIEDE2000 is not smooth (hue terms,
``|.|``), so the likelihood uses :func:`lab_residual`: the CIELAB difference vector
``(dL*, da*, db*)`` (CIE 1976 components, ``|residual| = dE*ab``), divided by a
stated scale in CIELAB units.

The XYZ -> Lab conversion here is written in numpy so that it broadcasts over a
leading walker axis (calibration calls it thousands of times); the tests check it
against colour-science.
"""

from __future__ import annotations

import colour
import numpy as np

#: sRGB / Rec.709 primaries, D65 white: linear RGB -> CIE XYZ (Y of white = 1).
RGB_TO_XYZ = np.asarray(colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ, dtype=np.float64)
#: XYZ of the white ``rgb = (1, 1, 1)``, i.e. of ``N0`` after the white balance.
WHITE_XYZ = RGB_TO_XYZ.sum(axis=1)
#: CIE constants of the lightness function: epsilon = (6/29)^3, kappa = (29/3)^3.
CIE_EPSILON = 216.0 / 24389.0
CIE_KAPPA = 24389.0 / 27.0
#: CIELAB units per unit of display value v (L* = 100 v).
LIGHTNESS_PER_DISPLAY = 100.0


def _f(t: np.ndarray) -> np.ndarray:
    """CIE ``f(t)``: cube root above epsilon, the linear segment below (also for t < 0)."""
    t = np.asarray(t, dtype=np.float64)
    return np.where(t > CIE_EPSILON, np.cbrt(t), (CIE_KAPPA * t + 16.0) / 116.0)


def luminance_from_lightness(lstar: np.ndarray) -> np.ndarray:
    """Inverse CIE lightness: ``L*`` [0..100, extended linearly below 8] -> ``Y / Yn`` [1]."""
    lstar = np.asarray(lstar, dtype=np.float64)
    return np.where(lstar > CIE_KAPPA * CIE_EPSILON, ((lstar + 16.0) / 116.0) ** 3, lstar / CIE_KAPPA)


def lab_from_relative_rgb(rgb_rel: np.ndarray) -> np.ndarray:
    """CIE L*a*b* of linear sRGB values relative to the white (..., 3) -> (..., 3).

    ``rgb_rel`` is linear radiance divided channel by channel by ``N0``; the white
    is ``rgb_rel = (1, 1, 1)`` (D65 XYZ). Broadcasts over leading axes.
    """
    rgb_rel = np.asarray(rgb_rel, dtype=np.float64)
    xyz = rgb_rel @ RGB_TO_XYZ.T
    fx, fy, fz = np.moveaxis(_f(xyz / WHITE_XYZ), -1, 0)
    return np.stack([116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)], axis=-1)


def reference_lab(radiance: np.ndarray, n0: np.ndarray) -> np.ndarray:
    """L*a*b* of a linear reference (..., 3) relative to the layer-top light ``n0`` (..., 3)."""
    return lab_from_relative_rgb(np.asarray(radiance, dtype=np.float64) / np.asarray(n0, dtype=np.float64))


def display_relative_rgb(display: np.ndarray) -> np.ndarray:
    """Decode display values ``v`` (eqs. 9/10) per channel to linear values relative to N0."""
    return luminance_from_lightness(LIGHTNESS_PER_DISPLAY * np.asarray(display, dtype=np.float64))


def display_lab(display: np.ndarray) -> np.ndarray:
    """L*a*b* of the model's display image (..., 3), decoded as in the module docstring."""
    return lab_from_relative_rgb(display_relative_rgb(display))


def lab_residual(lab_model: np.ndarray, lab_ref: np.ndarray, scale: float | np.ndarray) -> np.ndarray:
    """Smooth perceptual residual ``(Lab_model - Lab_ref) / scale`` (..., 3) [1].

    ``scale`` in CIELAB units (broadcasts); the squared norm of the residual is
    ``(dE*ab / scale)^2``.
    """
    return (np.asarray(lab_model) - np.asarray(lab_ref)) / scale


def delta_e_2000(lab_model: np.ndarray, lab_ref: np.ndarray) -> np.ndarray:
    """CIEDE2000 colour difference map (...,) between two L*a*b* images (colour-science)."""
    return np.asarray(colour.delta_E(np.asarray(lab_model), np.asarray(lab_ref), method="CIE 2000"))


def delta_e_map(radiance: np.ndarray, display: np.ndarray, n0: np.ndarray) -> np.ndarray:
    """CIEDE2000 map between a linear reference and a model display image, both relative to n0."""
    return delta_e_2000(display_lab(display), reference_lab(radiance, n0))
