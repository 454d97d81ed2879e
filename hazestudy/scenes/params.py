"""The user-facing scene parameters: their specs (unit, type, bounds), parsing, and the
one error type that names a bad parameter and its value."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis import constants as C
from plugins.density_field import FILTERS, FieldError, load_density, parse_period


class SceneError(ValueError):
    """Bad scene input; ``.param`` and ``.value`` name the culprit."""
    def __init__(self, message: str, param: str | None = None, value=None):
        super().__init__(message)
        self.param = param
        self.value = value


@dataclass(frozen=True)
class ParamSpec:
    """One user-facing parameter: ``type`` is float, int, rgb, choice, list, file (a
    density field's ``.npy``, checked whole: :func:`plugins.density_field.load_density`)
    or period (two lengths > 0)."""
    name: str
    default: object
    unit: str
    type: str
    lo: float | None = None  #: smallest allowed value (per element)
    hi: float | None = None  #: largest allowed value
    lo_open: bool = False  #: True: the value must exceed ``lo``
    hi_open: bool = False
    doc: str = ""
    choices: tuple = ()

    def parse(self, raw):
        """Parse ``raw`` (text or number) into a JSON-able value, checking the range."""
        try:
            if self.type == "choice":
                value = str(raw).strip()
                if value not in self.choices:
                    raise ValueError(f"must be one of {', '.join(self.choices)}")
                return value
            if self.type == "file":  # the path made absolute: the medium reads it from anywhere
                load_density(str(raw).strip())
                return str(Path(str(raw).strip()).resolve())
            if self.type == "period":
                return list(parse_period(raw))
            if self.type == "int":
                f = float(raw)
                if not f.is_integer():
                    raise ValueError("must be an integer")
                value = int(f)
                self._check(value)
                return value
            items = _split(raw)
            values = [float(v) for v in items]
            if not values or not all(math.isfinite(v) for v in values):
                raise ValueError("must be finite numbers")
            for v in values:
                self._check(v)
            if self.type == "float":
                if len(values) != 1:
                    raise ValueError("must be one number")
                return values[0]
            if self.type == "rgb":
                if len(values) == 1:
                    values = values * 3
                if len(values) != 3:
                    raise ValueError("must be one number or three (r,g,b)")
                return values
            if self.type == "list":
                return values
        except FieldError as exc:  # names the parameter and the value itself
            raise SceneError(str(exc), self.name, raw) from None
        except (TypeError, ValueError) as exc:
            raise SceneError(f"parameter {self.name}={raw!r}: {exc}", self.name, raw) from exc
        raise AssertionError(self.type)

    def _check(self, v):
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            raise ValueError(f"must be {'>' if self.lo_open else '>='} {self.lo:g} {self.unit}".rstrip())
        if self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)):
            raise ValueError(f"must be {'<' if self.hi_open else '<='} {self.hi:g} {self.unit}".rstrip())


def _split(raw) -> list:
    if isinstance(raw, (list, tuple, np.ndarray)):
        return list(raw)
    return [s for s in str(raw).replace(";", ",").split(",") if s.strip()]


_INF = math.inf


#: Every user-facing parameter (a kind uses a subset: :data:`KINDS`).
PARAMS: dict[str, ParamSpec] = {p.name: p for p in (
    ParamSpec("h", C.LAYER_TOP_M, "m", "float", 0, _INF, lo_open=True, doc="layer top height"),
    ParamSpec("mfp", C.MEAN_FREE_PATH_M, "m", "rgb", 0, _INF, lo_open=True,
              doc="mean free path lambda = 1/sigma_t at the profile maximum (ground), per channel"),
    ParamSpec("angstrom", C.ANGSTROM, "", "float", 0, 4,
              doc="Angstrom exponent of the extinction (0 grey, fog; ~1-1.5 haze): mfp_c = mfp (wl_c/"
                  f"{C.REFERENCE_WAVELENGTH_NM:g} nm)^angstrom at wl = "
                  + "/".join(f"{w:g}" for w in C.CHANNEL_WAVELENGTHS_NM) + " nm"),
    ParamSpec("visibility", None, "m", "float", 0, _INF, lo_open=True,
              doc=f"meteorological visibility at {C.REFERENCE_WAVELENGTH_NM:g} nm, instead of mfp: "
                  f"mfp = visibility / {C.KOSCHMIEDER:g}"),
    ParamSpec("albedo", C.ALBEDO, "", "rgb", 0, 1, doc="single-scattering albedo, per channel"),
    ParamSpec("g", C.HG_G, "", "float", -1, 1, lo_open=True, hi_open=True, doc="Henyey-Greenstein asymmetry"),
    ParamSpec("profile", C.PROFILE, "", "choice", doc="density profile",
              choices=("uniform", "exponential", "soft_top")),
    ParamSpec("scale_height", C.SCALE_HEIGHT_M, "m", "float", 0, _INF, lo_open=True,
              doc="scale height of the exponential profile"),
    ParamSpec("edge_width", C.EDGE_WIDTH_M, "m", "float", 0, _INF, lo_open=True,
              doc="width of the soft top edge"),
    ParamSpec("noise_amplitude", C.NOISE_AMPLITUDE, "", "float", 0, 1, hi_open=True,
              doc="relative amplitude of the 3-D density noise"),
    ParamSpec("noise_scale", C.NOISE_SCALE_M, "m", "float", 0, _INF, lo_open=True, doc="noise feature size"),
    ParamSpec("noise_seed", 0, "", "int", 0, 2**31 - 1, doc="seed of the noise field"),
    ParamSpec("density_file", None, "", "file",
              doc="3-D density field d[iz, iy, ix] (.npy, float32/64, >= 0) multiplying the profile's extinction; "
                  "spans the box, or tiles it with density_period"),
    ParamSpec("density_period", None, "m", "period",
              doc="PX,PY: the field's x-y extent is one period, repeating from the box corner (-extent, -extent)"),
    ParamSpec("density_filter", FILTERS[0], "", "choice", doc="field lookup (gridvolume's trilinear, or nearest)",
              choices=FILTERS),
    ParamSpec("extent", C.LATERAL_EXTENT_M, "m", "float", 0, _INF, lo_open=True,
              doc="lateral half-width of the layer and the ground"),
    ParamSpec("sun_elevation", C.SUN_ELEVATION_DEG, "deg", "float", 0, 90, lo_open=True,
              doc="sun elevation above the horizon"),
    ParamSpec("sun_azimuth", C.SUN_AZIMUTH_DEG, "deg", "float", -360, 360,
              doc="sun azimuth from +x (the view azimuth) towards +y"),
    ParamSpec("sun_irradiance", C.SUN_IRRADIANCE, "W m^-2", "float", 0, _INF,
              doc="sun irradiance on a plane normal to it"),
    ParamSpec("sky_radiance", C.SKY_RADIANCE, "W m^-2 sr^-1", "rgb", 0, _INF, doc="uniform sky radiance"),
    ParamSpec("ground_albedo", C.GROUND_ALBEDO, "", "rgb", 0, 1, doc="Lambertian ground albedo"),
    ParamSpec("target_albedo", C.TARGET_ALBEDO, "", "rgb", 0, 1, doc="Lambertian target albedo"),
    ParamSpec("target_distances", list(C.TARGET_DISTANCES_MFP), "lambda", "list", 0, _INF, lo_open=True,
              doc="camera-frame depths of the target columns, in units of the channel-mean lambda"),
    ParamSpec("target_rows", C.TARGET_ROWS, "", "int", 0, 64,
              doc="rows of target panels (0: none, the same view without panels)"),
    ParamSpec("target_columns", C.TARGET_COLUMNS, "", "int", 1, 64, doc="columns of ground targets"),
    ParamSpec("eye_z", None, "m", "float", doc="camera height above the ground (default per kind)"),
    ParamSpec("view_elevation", None, "deg", "float", -90, 90,
              doc="view elevation phi, positive looking up (default per kind)"),
    ParamSpec("fov", C.FOV_DEG, "deg", "float", 0, 170, lo_open=True, doc="horizontal field of view"),
    ParamSpec("width", C.WIDTH_PX, "px", "int", 1, C.MAX_FILM_PX, doc="film width"),
    ParamSpec("height", C.HEIGHT_PX, "px", "int", 1, C.MAX_FILM_PX,
              doc="film height (probe: rows per depth)"),
    ParamSpec("probe_depths", list(C.PROBE_DEPTHS_M), "m", "list", 0, _INF,
              doc="probe depths below the layer top"),
)}


#: Relative tolerance within which per-channel ``mfp`` values already follow the Angstrom
#: law of the given exponent (a resolved scene's own parameters, read back from a render's
#: header, resolve to themselves) [1].
ANGSTROM_CONSISTENT_RTOL = 1e-9


def angstrom_factors(angstrom: float) -> np.ndarray:
    """``(wl_c / wl_ref)^angstrom`` per channel (3,): the channel's mean free path over the
    one at the reference wavelength (extinction ~ wl^-angstrom) [1]."""
    wl = np.asarray(C.CHANNEL_WAVELENGTHS_NM, dtype=np.float64)
    return (wl / C.REFERENCE_WAVELENGTH_NM) ** float(angstrom)


def chromatic_mfp(p: dict, given: set) -> dict:
    """Resolve the extinction parameters of parsed ``p`` in place (``given``: the names the
    caller set) and return what the derived record keeps.

    ``visibility`` (at the reference wavelength) stands for ``mfp = visibility /
    KOSCHMIEDER``; a non-zero ``angstrom`` spreads the reference ``mfp`` over the channels
    (:func:`angstrom_factors`). Afterwards ``p["mfp"]`` is per channel and
    ``p["visibility"]`` is None (it is absorbed into ``mfp``), so the resolved parameters
    resolve to themselves. Refused (:class:`SceneError`): ``mfp`` and ``visibility``
    together; unequal per-channel ``mfp`` with a non-zero ``angstrom`` (unless they
    already follow its law: a resolved scene's own values)."""
    a, vis = float(p.get("angstrom") or 0.0), p.get("visibility")
    if vis is not None and "mfp" in given:
        fail("visibility", vis, f"give mfp or visibility, not both (visibility = {C.KOSCHMIEDER:g} mfp at "
             f"{C.REFERENCE_WAVELENGTH_NM:g} nm)")
    mfp = [vis / C.KOSCHMIEDER] * 3 if vis is not None else [float(m) for m in p["mfp"]]
    factors = angstrom_factors(a)
    if a != 0.0 and len(set(mfp)) > 1:
        ref = np.asarray(mfp) / factors
        if not np.allclose(ref, ref[1], rtol=ANGSTROM_CONSISTENT_RTOL, atol=0.0):
            fail("mfp", mfp, f"per-channel values with angstrom={a:g}: give mfp at "
                 f"{C.REFERENCE_WAVELENGTH_NM:g} nm as one number (the exponent sets the channels) or angstrom=0")
        mfp_ref = float(ref[1])
    else:  # grey at the reference, spread by the exponent; or per channel as given (angstrom 0)
        mfp_ref = mfp[0] if len(set(mfp)) == 1 else None
        if a != 0.0:
            mfp = (mfp_ref * factors).tolist()
    p["mfp"], p["visibility"] = [float(m) for m in mfp], None
    return {"angstrom": a, "mfp_reference_m": mfp_ref, "reference_wavelength_nm": C.REFERENCE_WAVELENGTH_NM,
            "channel_wavelengths_nm": list(C.CHANNEL_WAVELENGTHS_NM),
            "visibility_reference_m": None if mfp_ref is None else C.KOSCHMIEDER * mfp_ref}


def fail(param, value, why):
    raise SceneError(f"parameter {param}={fmt(value)}: {why}", param, value)


def fmt(v):
    return ",".join(f"{x:g}" for x in v) if isinstance(v, list) else (f"{v:g}" if isinstance(v, float) else repr(v))


def floats_text(v) -> str:
    """A float or RGB value as Mitsuba's XML reads it (``"0.1, 0.2, 0.3"``)."""
    return ", ".join(repr(float(x)) for x in v)
