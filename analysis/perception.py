"""The perceptual side of the comparison: one display model for every method, CIE L*a*b*
in one frame per scene, the scene white.

The frame. Every image is expressed relative to one white ``W`` per scene, fixed by the
scene and never by a fit parameter: the radiance of a white Lambertian surface lit by
the scene's sun and sky above the layer (:func:`scene_white`)::

    W = (E_sun sin(sun_elevation) + pi L_sky) / pi      per channel

(:func:`analysis.model.physical_params` gives the same number as its ``n0``). A frame
that moved with the model's fitted ``N0`` would let a fit change the white instead of
matching the image; the model's ``N0`` enters the model's image, never the frame.

The display model (docs/PHYSICS.md, "3.6 Perception, (9)-(10): one display model").
What a viewer sees of a pixel is fixed by the *linear radiance* the display shows,
the same for the reference and for every method:

* the shown radiance ``L`` (linear, Rec.709/sRGB primaries) is divided channel by
  channel by ``W`` (a von Kries white balance to the scene's light), taken to XYZ with
  the sRGB matrix and to L*a*b* with the white ``(1, 1, 1)`` -> D65
  (:func:`shown_lab`). A pixel as bright as ``W`` in every channel is ``L* = 100,
  a* = b* = 0``; the CIE lightness function is the perceptual (compressive) step, one
  for every image.
* The reference shows its radiance. A corrected method shows its radiance. The paper's
  methods show :func:`analysis.model.display`: ``T direct + (1 - T) S_shown``, where the
  Weber-Fechner step (9) acts on the stray light alone, as the paper writes it: the
  haze colour ``N0 max(1 + a ln(N_stray/N0), clamp)`` is a value on the Weber-Fechner
  (logarithmic) lightness scale anchored at the layer-top light ``N0``, and the display
  shows the stray radiance that value stands for on that scale,
  ``S_shown = N0 exp((max(1 + a ln(N_stray/N0), clamp) - 1) / a) = max(N_stray, N0
  e^((clamp - 1)/a))``. The transmitted direct term ``T direct`` is a radiance and is
  shown as one.

Under this model a method whose pixels equal the reference's linear radiance scores 0,
and ``a`` cancels wherever the factor is not clamped: it survives only as the floor
``N0 e^((clamp - 1)/a)`` of the shown stray light (``clamp`` 0 for ``exact`` and
``paper``, ``SIMULATOR_WF_CLAMP`` for ``simulator``). No image pins ``a``: it is a
display preference (the calibration holds it at ``SIMULATOR_A``). Read instead as CIE
lightness, the haze colour would make ``a`` mimic the cube root of CIELAB, whose
logarithmic slope (:func:`cielab_log_slope`) is fixed by CIELAB, not by the haze.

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

from .model import physical_params

#: sRGB / Rec.709 primaries, D65 white: linear RGB -> CIE XYZ (Y of white = 1).
RGB_TO_XYZ = np.asarray(colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ, dtype=np.float64)
#: XYZ of the white ``rgb = (1, 1, 1)``, i.e. of the scene white ``W`` after the white balance.
WHITE_XYZ = RGB_TO_XYZ.sum(axis=1)
#: CIE constants of the lightness function: epsilon = (6/29)^3, kappa = (29/3)^3.
CIE_EPSILON = 216.0 / 24389.0
CIE_KAPPA = 24389.0 / 27.0
#: One just-noticeable difference in CIEDE2000 (the metric is scaled so that 1 is about
#: the smallest difference an observer sees side by side) [CIEDE2000 units].
JND_DE00 = 1.0
#: The same threshold in the older CIELAB distance dE*ab (CIE76), about 2.3 [CIELAB units].
JND_DEAB = 2.3


def scene_white(scene_params: dict | None = None) -> np.ndarray:
    """The scene's perceptual white ``W`` (3,) [radiance units]: one frame per scene.

    ``W = (E_sun max(sin(sun_elevation), 0) + pi L_sky) / pi`` per channel, the radiance
    of a white Lambertian surface under the scene's sun (irradiance ``sun_irradiance``
    on a plane normal to it, elevation ``sun_elevation`` [deg]) and uniform sky
    (``sky_radiance``) above the layer; missing keys take the study's defaults. The same
    number as ``analysis.model.physical_params(scene_params).n0``, which computes it.
    """
    return np.asarray(physical_params(scene_params).n0, dtype=np.float64)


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

    ``rgb_rel`` is linear radiance divided channel by channel by the white ``W``; the white
    is ``rgb_rel = (1, 1, 1)`` (D65 XYZ). Broadcasts over leading axes.
    """
    rgb_rel = np.asarray(rgb_rel, dtype=np.float64)
    xyz = rgb_rel @ RGB_TO_XYZ.T
    fx, fy, fz = np.moveaxis(_f(xyz / WHITE_XYZ), -1, 0)
    return np.stack([116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)], axis=-1)


def reference_lab(radiance: np.ndarray, white: np.ndarray) -> np.ndarray:
    """L*a*b* of a linear reference (..., 3) relative to the white ``white`` (..., 3).

    ``white`` is the scene white :func:`scene_white` (calibration and report), in the
    units of ``radiance``.
    """
    return lab_from_relative_rgb(np.asarray(radiance, dtype=np.float64) / np.asarray(white, dtype=np.float64))


def shown_lab(shown: np.ndarray, white: np.ndarray) -> np.ndarray:
    """L*a*b* of the radiance a display shows (..., 3) in the frame of ``white`` (..., 3):
    the one display model (module docstring), for the reference and every method alike."""
    return reference_lab(shown, white)


def cielab_log_slope(y: float | np.ndarray = 1.0) -> np.ndarray:
    """The Weber-Fechner ``a`` that CIE lightness itself implies at relative luminance ``y``:
    ``d(L*/L*(y)) / d ln Y`` = ``(116/3) y^(1/3) / L*(y)`` above the linear segment [1].

    Reading the paper's haze colour ``1 + a ln(N_stray/N0)`` as CIE lightness relative to
    the top's would make a fitted ``a`` approach this slope at ``y = N0 / W`` (
    116/300 at the white): a property of CIELAB, not of the haze."""
    y = np.asarray(y, dtype=np.float64)
    lstar = 116.0 * _f(y) - 16.0
    return (116.0 / 3.0) * np.cbrt(y) / lstar


def lab_residual(lab_model: np.ndarray, lab_ref: np.ndarray, scale: float | np.ndarray) -> np.ndarray:
    """Smooth perceptual residual ``(Lab_model - Lab_ref) / scale`` (..., 3) [1].

    ``scale`` in CIELAB units (broadcasts); the squared norm of the residual is
    ``(dE*ab / scale)^2``.
    """
    return (np.asarray(lab_model) - np.asarray(lab_ref)) / scale


def delta_e_2000(lab_model: np.ndarray, lab_ref: np.ndarray) -> np.ndarray:
    """CIEDE2000 colour difference map (...,) between two L*a*b* images (colour-science)."""
    return np.asarray(colour.delta_E(np.asarray(lab_model), np.asarray(lab_ref), method="CIE 2000"))


def delta_e_map(radiance: np.ndarray, shown: np.ndarray, white: np.ndarray) -> np.ndarray:
    """CIEDE2000 map between a linear reference and the radiance a method's display shows
    (:func:`analysis.model.display` for the paper's methods, the image for a corrected
    one), both relative to the scene white ``white``: 0 where they agree."""
    return delta_e_2000(shown_lab(shown, white), reference_lab(radiance, white))


#: The CIEDE2000 parametric factors k_L, k_C, k_H (reference conditions: 1) [1].
DE2000_K = (1.0, 1.0, 1.0)


def delta_e_2000_terms(lab_model: np.ndarray, lab_ref: np.ndarray) -> dict:
    """CIEDE2000 split into its lightness, chroma and hue terms (..., each), model minus
    reference, after Sharma, Wu and Dalal (2005), "The CIEDE2000 color-difference formula:
    implementation notes", Color Res. Appl. 30, eqs. (2)-(22):

    ``lightness = dL' / (k_L S_L)``, ``chroma = dC' / (k_C S_C)``, ``hue = dH' / (k_H S_H)``
    (signed) and the rotation factor ``R_T``, which couples chroma and hue in the blue
    region, so that ``total = sqrt(lightness^2 + chroma^2 + hue^2 + R_T chroma hue)`` is
    the CIEDE2000 of :func:`delta_e_2000` (colour-science; tests/test_colour_haze.py
    checks the recombination). A grey lambda on a chromatic haze errs where the channels'
    attenuation differs: in chroma and hue, which a lightness-only figure would not show.
    """
    lab_model = np.asarray(lab_model, dtype=np.float64)
    lab_ref = np.asarray(lab_ref, dtype=np.float64)
    L1, a1, b1 = np.moveaxis(lab_ref, -1, 0)
    L2, a2, b2 = np.moveaxis(lab_model, -1, 0)
    kL, kC, kH = DE2000_K
    c_bar = 0.5 * (np.hypot(a1, b1) + np.hypot(a2, b2))
    G = 0.5 * (1.0 - np.sqrt(c_bar**7 / (c_bar**7 + 25.0**7)))
    a1p, a2p = (1.0 + G) * a1, (1.0 + G) * a2
    c1p, c2p = np.hypot(a1p, b1), np.hypot(a2p, b2)
    h1p = np.where(c1p == 0, 0.0, np.degrees(np.arctan2(b1, a1p)) % 360.0)
    h2p = np.where(c2p == 0, 0.0, np.degrees(np.arctan2(b2, a2p)) % 360.0)
    zero = (c1p * c2p) == 0
    dh = h2p - h1p
    dh = np.where(zero, 0.0, np.where(dh > 180.0, dh - 360.0, np.where(dh < -180.0, dh + 360.0, dh)))
    dL, dC = L2 - L1, c2p - c1p
    dH = 2.0 * np.sqrt(c1p * c2p) * np.sin(np.radians(dh) / 2.0)
    L_bar, cp_bar = 0.5 * (L1 + L2), 0.5 * (c1p + c2p)
    hsum = h1p + h2p
    h_bar = np.where(zero, hsum, np.where(np.abs(h1p - h2p) <= 180.0, 0.5 * hsum,
                                          np.where(hsum < 360.0, 0.5 * (hsum + 360.0), 0.5 * (hsum - 360.0))))
    hr = np.radians(h_bar)
    T = (1.0 - 0.17 * np.cos(hr - np.radians(30.0)) + 0.24 * np.cos(2.0 * hr)
         + 0.32 * np.cos(3.0 * hr + np.radians(6.0)) - 0.20 * np.cos(4.0 * hr - np.radians(63.0)))
    d_theta = 30.0 * np.exp(-(((h_bar - 275.0) / 25.0) ** 2))
    RC = 2.0 * np.sqrt(cp_bar**7 / (cp_bar**7 + 25.0**7))
    SL = 1.0 + 0.015 * (L_bar - 50.0) ** 2 / np.sqrt(20.0 + (L_bar - 50.0) ** 2)
    SC = 1.0 + 0.045 * cp_bar
    SH = 1.0 + 0.015 * cp_bar * T
    RT = -np.sin(np.radians(2.0 * d_theta)) * RC
    lt, ct, ht = dL / (kL * SL), dC / (kC * SC), dH / (kH * SH)
    total = np.sqrt(np.maximum(lt**2 + ct**2 + ht**2 + RT * ct * ht, 0.0))
    return {"lightness": lt, "chroma": ct, "hue": ht, "rotation": RT, "total": total}
