"""3-D haze against an independent 3-D solver: the ``haze`` integrator on ``hazeslab``
against ``volpath`` on Mitsuba's C++ ``heterogeneous`` medium with a ``gridvolume`` of
the same field, per pixel, on the study's scene kinds (issue 21).

Each case renders one scene twice, from the kind's own scene file (same camera, sun, sky,
ground and targets, :mod:`hazestudy.scenes`): as it is, with ``haze`` on ``hazeslab``,
and with its ``hazeslab`` block replaced by a ``heterogeneous`` medium
(:func:`heterogeneous_xml`) rendered by ``volpath``; the two are compared by the study's one
agreement test (:func:`hazestudy.checks.integrator_check.compare`).

The C++ medium's extinction is ``scale * grid(p)``, the grid normalised to its maximum
and ``scale`` that maximum [1/m] (its majorant is then ``scale``). The grid is a
``gridvolume`` whose ``to_world`` maps the unit cube onto a box: values at cell
centres, trilinear (or nearest) lookup, clamp (or repeat) wrapping
(:func:`analysis.fields.grid_lookup` is the same lookup in numpy).

* **Procedural noise** (:func:`procedural_grid`): ``sigma_t0 f(z) (1 + A n(p))``
  (:func:`plugins.haze_medium.extinction_field`, profile included) sampled at the cell
  centres of the ``hazeslab`` box. The study's box is 4 km wide; here it is a few noise
  scales each side of the eye (:data:`EXTENT_M`; the same field, laterally cut: the same
  cut in both scenes), so a grid fine enough to resolve the noise's shortest wavelength
  (``noise_scale / 2``) stays small. :func:`sampling_error` measures what
  the grid changes.
* **File fields** (:func:`file_grid`): a density array ``d[iz, iy, ix]`` handed to
  ``hazeslab`` as ``density_file`` (:func:`file_field_overrides`), ``sigma_t = sigma_t0 f(z)
  d(p)``; without a period ``d`` spans the ``hazeslab`` box exactly as the C++ grid does,
  with a period ``(PX, PY)`` it tiles x-y from the box corner ``(-extent, -extent)``, and
  the C++ grid holds its periodic extension over the box plus one wrapped cell each side
  (clamped: inside the box the lookup is the periodic one; z stays clamped as
  ``hazeslab``'s). The C++ grid is ``sigma_t0 d``, so file cases need the uniform profile
  (``f = 1``): another profile would have to be multiplied into the grid, which trilinear
  lookup does not commute with. Cases: a sharp step (nearest), a smooth random field
  (linear) and a periodic tiled one (linear, repeating). They need ``hazeslab``'s
  ``density_file`` (another branch); until it exists they are reported as skipped with
  that reason (:data:`FILE_FIELDS_REASON`).

:func:`run_cases` is the entry point for the study; :data:`PERTURBATIONS` scale one
tracker density or source term by :data:`PERTURBATION` to show that each test can fail.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis import fields
from hazestudy.infra.mitsuba_env import mitsuba
from hazestudy.scenes import KINDS, resolve
from hazestudy.scenes.params import PARAMS
from plugins.haze_medium import extinction_field, slab_box

from . import integrator_check as ic

#: Lateral half-width of every case's box [m]: three default noise scales (20 m), and
#: for ``above_down`` five, which its ground targets need (they must lie on the layer).
EXTENT_M = {"above_down": 100.0}
DEFAULT_EXTENT_M = 60.0
#: Cell spacing of the procedural grid, in noise scales [1]: 1/20 (1 m at the default
#: 20 m scale, 10 cells over the shortest wavelength). Its error (:func:`sampling_error`,
#: docs/PHYSICS.md 8.13): optical depth of chords
#: one mean free path long 0.14 % rms, 0.015 % on average, falling as the spacing squared.
NOISE_SPACING_SCALES = 1.0 / 20.0
#: Film [px] (the probe: rows per depth), samples per pass, passes, base seed.
FILM, PROBE_ROWS, SPP, PASSES, SEED = 16, 2, 64, 8, 2101
#: The C++ side's seeds start this far above the haze side's [1].
CPP_SEED_OFFSET = 1000
#: Film per kind where FILM is too small: ``above`` sees the haze only through the light
#: on its panels, 64 of 16 x 16 pixels, too few for the chi^2 test to resolve an excess.
FILM_BY_KIND = {"above": 32}
#: The factor of :data:`PERTURBATIONS` [1].
PERTURBATION = 0.9
#: Why the file-field cases are skipped while ``hazeslab`` has no ``density_file``.
FILE_FIELDS_REASON = ("hazeslab has no density_file parameter yet (the field branch adds it); "
                      "enable the file cases with file_fields=True once it is merged")


# --- The grid of the C++ medium -------------------------------------------------------
@dataclass(frozen=True)
class Grid:
    """A ``gridvolume``'s extinction: ``values`` (nz, ny, nx) [1/m] at cell centres of the
    box ``lo .. lo + size`` [m, x y z], its ``filter`` and ``wrap``."""
    values: np.ndarray
    lo: tuple
    size: tuple
    filter: str = "linear"
    wrap: str = "clamp"

    @property
    def scale(self) -> float:
        """The C++ medium's ``scale``: the grid's maximum [1/m] (the grid is stored / it)."""
        return float(np.max(self.values))

    @property
    def spacing(self) -> tuple:
        """Cell size (dx, dy, dz) [m]."""
        return tuple(s / n for s, n in zip(self.size, self.values.shape[::-1]))

    def eval(self, points) -> np.ndarray:
        """Extinction [1/m] at ``points`` (..., 3) as the C++ medium sees it (numpy)."""
        return fields.grid_lookup(self.values, self.lo, self.size, points, self.filter, self.wrap)

    def volume_grid(self):
        """``mi.VolumeGrid`` of the normalised values (float32, one channel)."""
        return mitsuba().VolumeGrid((self.values / self.scale)[..., None].astype(np.float32))

    def to_world(self):
        mi = mitsuba()
        return mi.ScalarTransform4f().translate(list(self.lo)).scale(list(self.size))

    @property
    def filter_type(self) -> str:
        return "trilinear" if self.filter == "linear" else "nearest"


def _box(params: dict) -> tuple[tuple, tuple]:
    """``(lo, size)`` [m, x y z] of the ``hazeslab`` box of scene ``params``."""
    e = params["extent"]
    zmin, zmax = slab_box(0.0, params["h"], e, params["profile"], params["edge_width"])
    return (-e, -e, zmin), (2 * e, 2 * e, zmax - zmin)


def _sigma_t0(params: dict) -> float:
    mfp = set(params["mfp"])
    if len(mfp) != 1:
        raise ValueError(f"grid3d: the C++ grid holds one channel; mfp={params['mfp']} must be grey")
    return 1.0 / mfp.pop()


def _centres(lo, size, shape_xyz):
    """Cell centres [m] of the box along x, y, z."""
    return [lo[a] + (np.arange(shape_xyz[a]) + 0.5) * size[a] / shape_xyz[a] for a in range(3)]


def procedural_grid(params: dict, spacing: float) -> Grid:
    """``sigma_t0 f(z) (1 + A n(p))`` at cell centres of spacing ~``spacing`` [m] over the
    ``hazeslab`` box of scene ``params`` (the cell count per axis rounded up)."""
    lo, size = _box(params)
    n = [max(2, math.ceil(s / spacing)) for s in size]
    x, y, z = _centres(lo, size, n)
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    values = extinction_field(xx, yy, zz, _sigma_t0(params), 0.0, params["h"], params["extent"], params["profile"],
                              params["scale_height"], params["edge_width"], params["noise_amplitude"],
                              params["noise_scale"], params["noise_seed"])
    return Grid(values.astype(np.float32), lo, size)


def procedural_field(params: dict, points) -> np.ndarray:
    """The ``hazeslab`` extinction [1/m] of scene ``params`` at ``points`` (..., 3)."""
    p = np.asarray(points, dtype=np.float64)
    return extinction_field(p[..., 0], p[..., 1], p[..., 2], _sigma_t0(params), 0.0, params["h"], params["extent"],
                            params["profile"], params["scale_height"], params["edge_width"],
                            params["noise_amplitude"], params["noise_scale"], params["noise_seed"])


def file_grid(d, params: dict, period=None, filter: str = "linear") -> Grid:
    """The C++ grid of a ``hazeslab`` file field ``d[iz, iy, ix]`` (relative density) in
    scene ``params`` (uniform profile): ``sigma_t0 d`` over the box; with ``period``
    ``(PX, PY)`` [m] its periodic extension from the box corner plus one wrapped cell each
    side in x and y (so the clamped lookup inside the box is the repeating one)."""
    if params["profile"] != "uniform":
        raise ValueError(f"grid3d: a file field's C++ grid needs profile='uniform' (got {params['profile']!r}): "
                         "f(z) d(p) with trilinear d is not a trilinear grid")
    if filter not in fields.FILTERS:
        raise ValueError(f"grid3d: filter={filter!r} must be one of {fields.FILTERS}")
    d = np.asarray(d, dtype=np.float64)
    if d.ndim != 3 or np.any(d < 0) or not np.all(np.isfinite(d)):
        raise ValueError(f"grid3d: the field must be a finite (nz, ny, nx) array >= 0, got shape {d.shape}")
    sigma = _sigma_t0(params)
    lo, size = _box(params)
    if period is None:
        return Grid((sigma * d).astype(np.float32), lo, size, filter)
    nz, ny, nx = d.shape
    cell = (period[0] / nx, period[1] / ny)
    idx, lo_p, size_p = [], list(lo), list(size)
    for a, n in ((0, nx), (1, ny)):
        cells = math.ceil(size[a] / cell[a] - 1e-9)
        i = np.arange(-1, cells + 1)  # one wrapped cell each side
        idx.append(np.mod(i, n))
        lo_p[a], size_p[a] = lo[a] - cell[a], (cells + 2) * cell[a]
    values = d[:, idx[1][:, None], idx[0][None, :]]
    return Grid((sigma * values).astype(np.float32), tuple(lo_p), tuple(size_p), filter)


def file_field_overrides(path, period=None, filter: str = "linear") -> dict:
    """The ``hazeslab`` scene parameters of a file field (the field branch's names)."""
    out = {"density_file": str(path), "density_filter": filter}
    if period is not None:
        out["density_period"] = f"{float(period[0])!r},{float(period[1])!r}"
    return out


def file_fields_supported() -> bool:
    """Whether ``hazeslab`` scenes take a ``density_file`` (the field branch merged)."""
    return "density_file" in PARAMS


# --- The C++ medium, as a dict and as a scene-file block ----------------------------
def heterogeneous_dict(grid: Grid, albedo, g: float) -> dict:
    """``mi.load_dict`` form of the C++ ``heterogeneous`` medium on ``grid``."""
    return {"type": "heterogeneous",
            "sigma_t": {"type": "gridvolume", "grid": grid.volume_grid(), "to_world": grid.to_world(),
                        "filter_type": grid.filter_type, "wrap_mode": grid.wrap},
            "scale": grid.scale, "albedo": float(albedo),
            "phase": {"type": "hg", "g": float(g)} if g else {"type": "isotropic"}}


def heterogeneous_xml(grid: Grid, grid_file) -> str:
    """The scene files' medium block (id ``haze``) as the C++ ``heterogeneous`` medium on
    ``grid`` stored in ``grid_file`` (a ``.vol``); albedo and g stay the file's ``$``
    parameters."""
    (x, y, z), (sx, sy, sz) = grid.lo, grid.size
    return f"""<medium type="heterogeneous" id="haze">
        <volume type="gridvolume" name="sigma_t">
            <string name="filename" value="{grid_file}"/>
            <string name="filter_type" value="{grid.filter_type}"/>
            <string name="wrap_mode" value="{grid.wrap}"/>
            <transform name="to_world">
                <scale value="{sx!r}, {sy!r}, {sz!r}"/>
                <translate value="{x!r}, {y!r}, {z!r}"/>
            </transform>
        </volume>
        <float name="scale" value="{grid.scale!r}"/>
        <rgb name="albedo" value="$albedo"/>
        <phase type="hg">
            <float name="g" value="$g"/>
        </phase>
    </medium>"""


def grid_scene_file(spec, grid: Grid, folder: Path) -> Path:
    """``spec``'s scene file with its medium the C++ one on ``grid`` (written to ``folder``)."""
    grid_file = Path(folder) / "sigma_t.vol"
    grid.volume_grid().write(str(grid_file))
    return ic.swap_medium(spec, heterogeneous_xml(grid, grid_file), Path(folder))


# --- What the grid changes -----------------------------------------------------------
#: Random points and chords of :func:`sampling_error`, its seed, chord length in mean
#: free paths and Gauss-Legendre nodes along a chord.
ERROR_POINTS, ERROR_CHORDS, ERROR_SEED, CHORD_MFP, CHORD_NODES = 200000, 4000, 5, 1.0, 64


def sampling_error(params: dict, grid: Grid) -> dict:
    """The grid's error against the procedural field of scene ``params``.

    Relative extinction error at :data:`ERROR_POINTS` uniform random points of the box:
    rms and max over all of them, and max over those more than one cell from every face
    (within half a cell of a face the clamped lookup holds the outer centre's value, an
    error first order in the spacing; inside it is second order). Relative optical-depth
    error of :data:`ERROR_CHORDS` random chords of :data:`CHORD_MFP` mean free paths
    lying wholly inside the box (random origins and directions, rejection): rms, max,
    and the mean signed error with its standard error (a bias the per-pixel test would
    see)."""
    rng = np.random.default_rng(ERROR_SEED)
    lo, size = (np.array(v, dtype=np.float64) for v in _box(params))
    p = lo + size * rng.random((ERROR_POINTS, 3))
    rel = grid.eval(p) / procedural_field(params, p) - 1.0
    cell = np.array(grid.spacing)
    interior = np.all((p - lo > cell) & (lo + size - p > cell), axis=1)
    length = CHORD_MFP / _sigma_t0(params)
    chords = []
    while sum(len(c) for c in chords) < ERROR_CHORDS:
        o = lo + size * rng.random((ERROR_CHORDS, 3))
        w = rng.standard_normal((ERROR_CHORDS, 3))
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        end = o + length * w
        keep = np.all((end >= lo) & (end <= lo + size), axis=1)
        chords.append(np.stack([o[keep], w[keep]], 1))
    o, w = np.concatenate(chords)[:ERROR_CHORDS].transpose(1, 0, 2)
    s, weights = np.polynomial.legendre.leggauss(CHORD_NODES)
    pts = o[:, None, :] + (0.5 * length * (s + 1.0))[None, :, None] * w[:, None, :]
    tau_rel = (grid.eval(pts) * weights).sum(1) / (procedural_field(params, pts) * weights).sum(1) - 1.0
    return {"spacing_m": [float(v) for v in grid.spacing], "cells": list(grid.values.shape),
            "sigma_rel_rms": float(np.sqrt(np.mean(rel**2))), "sigma_rel_max": float(np.abs(rel).max()),
            "sigma_rel_max_interior": float(np.abs(rel[interior]).max()),
            "tau_rel_rms": float(np.sqrt(np.mean(tau_rel**2))), "tau_rel_max": float(np.abs(tau_rel).max()),
            "tau_rel_mean": float(tau_rel.mean()),
            "tau_rel_mean_se": float(tau_rel.std(ddof=1) / math.sqrt(len(tau_rel)))}


# --- Cases -------------------------------------------------------------------------------
#: Procedural cases: name -> scene overrides (the study's patchy haze, and with a profile).
NOISE_CASES = {"noise": dict(ic.CASES["patchy"]),
               "noise_exponential": {**ic.CASES["patchy"], "profile": "exponential"}}
#: File cases: name -> (field maker of (shape, spacing, params), period in extents or None,
#: filter). The fields span the box (or one period) with CELL_M cells.
FILE_CELL_M = 2.0
FILE_CASES = {
    # the step at world x = +10 m (x0 is measured from the box face at -extent): in the inside views
    "step": (lambda shape, spacing, p: fields.step(shape, spacing, p["extent"] + 10.0, 0.4, 1.6), None, "nearest"),
    "smooth_random": (lambda shape, spacing, p: fields.smooth_random(shape, spacing, 15.0, 0.6, 7), None, "linear"),
    "periodic": (lambda shape, spacing, p: fields.smooth_random(shape, spacing, 10.0, 0.6, 8), 0.5, "linear"),
}


def _film(kind: str, film: int | None) -> dict:
    """Film overrides: ``film`` px, or the kind's own (:data:`FILM_BY_KIND`, else :data:`FILM`)."""
    film = film or FILM_BY_KIND.get(kind, FILM)
    return {"width": film, "height": PROBE_ROWS if kind == "probe" else film}


@dataclass
class Case:
    """One comparison: the scene (``spec``) of both renders, the C++ grid, and what the
    ``hazeslab`` side needs (``haze_overrides`` extra scene parameters)."""
    kind: str
    name: str
    overrides: dict
    grid: Grid


def noise_case(kind: str, name: str, film: int | None = None, spacing_scales: float = NOISE_SPACING_SCALES) -> Case:
    over = {**_film(kind, film), **NOISE_CASES[name], "extent": EXTENT_M.get(kind, DEFAULT_EXTENT_M)}
    params = resolve(kind, over).params
    return Case(kind, name, over, procedural_grid(params, spacing_scales * params["noise_scale"]))


def file_case(kind: str, name: str, folder: Path, film: int | None = None) -> Case:
    """A file-field case; its ``.npy`` written to ``folder``."""
    make, period_frac, filt = FILE_CASES[name]
    over = {**_film(kind, film), "extent": EXTENT_M.get(kind, DEFAULT_EXTENT_M)}
    params = resolve(kind, over).params
    lo, size = _box(params)
    span = (size[0], size[1]) if period_frac is None else (period_frac * size[0], period_frac * size[1])
    shape = (math.ceil(size[2] / FILE_CELL_M), math.ceil(span[1] / FILE_CELL_M), math.ceil(span[0] / FILE_CELL_M))
    spacing = (size[2] / shape[0], span[1] / shape[1], span[0] / shape[2])
    d = make(shape, spacing, params)
    path = Path(folder) / f"{name}.npy"
    np.save(path, d)
    period = None if period_frac is None else span
    over.update(file_field_overrides(path, period, filt))
    return Case(kind, name, over, file_grid(d, params, period, filt))


# --- Power: one tracker density or source term scaled ------------------------------
#: name -> (side, what is scaled by PERTURBATION): the C++ grid's density (its tracker),
#: the C++ scene's sun (a source term), the haze side's single-scattering albedo.
PERTURBATIONS = {"cpp_density": "C++ gridvolume scale", "cpp_sun": "C++ scene's sun irradiance",
                 "haze_albedo": "haze side's single-scattering albedo"}


def _perturbed(case: Case, perturb: str | None) -> tuple[dict, dict, Grid]:
    """``(haze overrides, C++ overrides, C++ grid)`` of ``case`` under ``perturb``."""
    haze, cpp, grid = dict(case.overrides), dict(case.overrides), case.grid
    if perturb is None:
        return haze, cpp, grid
    if perturb not in PERTURBATIONS:
        raise ValueError(f"grid3d: perturb={perturb!r} is not one of {', '.join(PERTURBATIONS)}")
    if perturb == "cpp_density":
        grid = Grid(grid.values * np.float32(PERTURBATION), grid.lo, grid.size, grid.filter, grid.wrap)
    elif perturb == "cpp_sun":
        cpp["sun_irradiance"] = PERTURBATION * PARAMS["sun_irradiance"].default
    else:
        haze["albedo"] = PERTURBATION * PARAMS["albedo"].default
    return haze, cpp, grid


def render_haze(case: Case, spp: int = SPP, passes: int = PASSES, seed: int = SEED, perturb=None) -> ic.Passes:
    """The ``haze`` side of ``case``."""
    return ic.render_spec(resolve(case.kind, _perturbed(case, perturb)[0]), "haze", passes, spp, seed)


def render_cpp(case: Case, spp: int = SPP, passes: int = PASSES, seed: int = SEED + CPP_SEED_OFFSET,
               perturb=None) -> ic.Passes:
    """The C++ side of ``case``: ``volpath`` on the ``heterogeneous`` grid medium."""
    _, over, grid = _perturbed(case, perturb)
    spec = resolve(case.kind, {k: v for k, v in over.items() if not k.startswith("density_")})
    with tempfile.TemporaryDirectory(prefix="hazestudy-grid3d-") as tmp:
        return ic.render_spec(spec, "volpath", passes, spp, seed, file=grid_scene_file(spec, grid, Path(tmp)))


def result(case: Case, haze: ic.Passes, cpp: ic.Passes, perturb=None) -> dict:
    """The comparison of the two renders of ``case`` as a result dict."""
    a = ic.compare(cpp, haze)
    v, m = cpp.var + haze.var, cpp.mean
    noisy = (v > 0) & (m > 0)
    return {"kind": case.kind, "case": case.name, "perturb": perturb, "verdict": a.verdict,
            "chi2_dof": a.chi2_dof, "chi2_se": a.chi2_se, "chi2_band": list(a.chi2_band),
            "mean_rel_diff": a.mean_rel_diff, "mean_rel_diff_se": a.mean_rel_diff_se, "bias_limit": a.bias_limit,
            "pixel_rel_var_median": float(np.median(v[noisy] / m[noisy] ** 2)) if noisy.any() else float("nan"),
            "pixels": a.pixels, "passes": a.passes, "seconds": {"haze": haze.seconds, "cpp": cpp.seconds},
            "grid_cells": list(case.grid.values.shape), "grid_spacing_m": [float(v) for v in case.grid.spacing],
            "text": str(a)}


def run_cases(kinds=tuple(KINDS), cases=tuple(NOISE_CASES) + tuple(FILE_CASES), film: int | None = None, spp: int = SPP,
              passes: int = PASSES, seed: int = SEED, file_fields: bool | None = None,
              perturbations=(), sampling: bool = False) -> list[dict]:
    """Every ``kind`` x ``case``: ``haze`` on ``hazeslab`` against ``volpath`` on the C++
    grid medium (haze seeds ``seed + k``, C++ ``seed + CPP_SEED_OFFSET + k``), and under
    each of ``perturbations`` (:data:`PERTURBATIONS`; the unperturbed side's render
    reused). ``file_fields`` None runs the file cases when ``hazeslab`` takes them
    (:func:`file_fields_supported`), False skips them, True requires them. Returns one
    dict per comparison (:func:`result`; a skipped case has ``verdict`` "skipped" and a
    ``reason``); ``seconds`` are process CPU seconds. With ``sampling`` a procedural
    case's unperturbed result also holds its grid's :func:`sampling_error`."""
    supported = file_fields_supported()
    if file_fields and not supported:
        raise ValueError(f"grid3d: file_fields=True but {FILE_FIELDS_REASON}")
    run_files = supported if file_fields is None else bool(file_fields)
    out = []
    with tempfile.TemporaryDirectory(prefix="hazestudy-grid3d-fields-") as tmp:
        for kind in kinds:
            for name in cases:
                if name in FILE_CASES and not run_files:
                    out.append({"kind": kind, "case": name, "verdict": "skipped",
                                "reason": FILE_FIELDS_REASON if not supported else "file_fields=False"})
                    continue
                case = noise_case(kind, name, film) if name in NOISE_CASES else file_case(kind, name, Path(tmp), film)
                base = {"haze": render_haze(case, spp, passes, seed),
                        "cpp": render_cpp(case, spp, passes, seed + CPP_SEED_OFFSET)}
                out.append(result(case, base["haze"], base["cpp"]))
                if sampling and name in NOISE_CASES:
                    out[-1]["sampling_error"] = sampling_error(resolve(kind, case.overrides).params, case.grid)
                for perturb in perturbations:
                    side = "haze" if perturb.startswith("haze") else "cpp"
                    other = {"haze": render_haze, "cpp": render_cpp}[side](
                        case, spp, passes, seed + (0 if side == "haze" else CPP_SEED_OFFSET), perturb=perturb)
                    pair = {**base, side: other}
                    out.append(result(case, pair["haze"], pair["cpp"], perturb))
    return out
