"""``hazestudy render --engine disort``: noise-free images of plane-parallel scenes.

Without density noise the haze slab is laterally uniform, lit by a sun, a uniform sky and
a Lambertian ground; with albedo and g constant in height its radiance field depends on
height only through the vertical optical depth ``tau(z)`` (docs/PHYSICS.md). One
discrete-ordinates solution per channel (:mod:`analysis.disort`) then gives every pixel
of the same camera as the path tracer, pixel-aligned with :mod:`hazestudy.engines.pathtracer`:

* a ray that ends on the sky or the ground sees ``I(tau_eye, w)``, the field at the eye's
  optical depth arriving from the view direction ``w`` (the ground is the solver's lower
  boundary); above the layer the eye sees the field at the top, ``tau = 0``;
* a ray that ends on a target panel at distance ``d``:
  ``L = I(tau_eye, w) + T (L_panel - I(tau_panel, w))`` (the in-scatter of the segment is
  the difference of the field at its two ends), ``T = exp(-tau_segment)``,
  ``L_panel = albedo / pi * E(tau_panel, n)``, ``E`` the attenuated direct sun on the
  panel's plane plus the diffuse field over its hemisphere. This assumes the panel does
  not disturb the light around it (it shadows and reflects in the path tracer): the
  one place where the two references differ by construction.

Each pixel is the mean of ``SUBPIXEL_RAYS`` x ``SUBPIXEL_RAYS`` stratified rays through
its footprint (the path tracer's box filter). The probe's film holds the diffuse mean
radiance ``N(z)`` (fluence / 4 pi without the direct sun, as the Mitsuba probe). The
file is the render format with a ``var`` layer of zeros (the solver has no sampling
noise; its stated accuracy is in the header) and no passes.
"""

from __future__ import annotations

import datetime
import math
import sys
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from analysis import disort, exr
from hazestudy.engines.geometry import trace
from plugins.haze_medium import extinction_profile, optical_depth

from hazestudy.infra.digests import product_code
from hazestudy.engines.renderfile import cached_digest, output_path
from hazestudy.scenes import SceneError, SceneSpec

#: Rays per pixel side: SUBPIXEL_RAYS^2 stratified rays average each pixel's footprint.
SUBPIXEL_RAYS = 3
#: Discrete-ordinates streams (docs/PHYSICS.md: 64 agreed with 128 to 7e-6 at g = 0.85).
STREAMS = 64
#: A ray closer to horizontal than this (|w_z|) has its segment optical depth from the
#: local extinction times length instead of the vertical optical depth over |w_z| [1].
FLAT_MU = 1e-9
#: Depths per panel normal at which panel irradiance and the field behind it are solved;
#: the panel rays' own depths are interpolated from them (:func:`panel_terms`) [1].
PANEL_TAU_NODES = 17
#: Height below which a surface hit is the ground, not a target panel [m].
GROUND_Z_TOL = 1e-3
#: What the header says about target panels.
PANEL_APPROXIMATION = ("panel pixels: L = I(tau_eye, w) + T (albedo/pi E(tau_panel, n) - I(tau_panel, w)); "
                       "the panel is assumed not to disturb the light field around it")


def plane_parallel_reason(params: dict) -> str | None:
    """Why a scene is *not* plane-parallel (None if it is): the engine's domain."""
    if float(params.get("noise_amplitude", 0.0)) > 0:
        return (f"noise_amplitude={params['noise_amplitude']:g}: patchy haze is not plane-parallel; "
                "render it with --engine mitsuba")
    if params.get("density_file"):
        return (f"density_file={params['density_file']}: a 3-D density field is not plane-parallel; "
                "render it with --engine mitsuba")
    return None


def render_settings() -> dict:
    """Everything besides the scene that determines the image (part of the digest)."""
    return {"engine": "disort", "streams": STREAMS, "subpixel_rays": SUBPIXEL_RAYS, "code": product_code("disort"),
            "solver": disort.solver_version()}


# ----------------------------------------------------------------- the slab per channel
def _tau_of_z(params: dict, z, channel: int) -> np.ndarray:
    """Vertical optical depth from height ``z`` up to the top of the medium [1]."""
    z = np.asarray(z, dtype=np.float64)
    return optical_depth(z, np.full_like(z, np.inf), 1.0 / params["mfp"][channel], 0.0, params["h"],
                         params["profile"], params["scale_height"], params["edge_width"])


def slabs(params: dict) -> list:
    """One :class:`analysis.disort.Slab` per RGB channel."""
    return [disort.Slab(tau=float(_tau_of_z(params, 0.0, c)), albedo=params["albedo"][c], g=params["g"],
                        sun_elevation_deg=params["sun_elevation"], sun_irradiance=params["sun_irradiance"],
                        sky_radiance=params["sky_radiance"][c], ground_albedo=params["ground_albedo"][c],
                        streams=STREAMS) for c in range(3)]


@lru_cache(maxsize=256)
def _solve(slab):
    return disort.solve(slab)


def solutions(params: dict) -> list:
    """Solved slabs per channel (a grey scene is solved once)."""
    return [_solve(s) for s in slabs(params)]


# ----------------------------------------------------------------- pixels
def _offsets(n: int) -> tuple:
    u = (np.arange(n) + 0.5) / n
    return tuple((float(x), float(y)) for y in u for x in u)


def _segment_tau(params, channel, z0, z1, length, mu) -> np.ndarray:
    """Optical depth of the straight segment from height z0 to z1 of given length."""
    vertical = np.abs(_tau_of_z(params, z0, channel) - _tau_of_z(params, z1, channel))
    flat = np.abs(mu) < FLAT_MU
    local = extinction_profile(z0, 1.0 / params["mfp"][channel], 0.0, params["h"], params["profile"],
                               params["scale_height"], params["edge_width"]) * length
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(flat, local, vertical / np.where(flat, 1.0, np.abs(mu)))


def ray_radiance(params: dict, sols: list, origin, d, p, n, albedo, sky) -> np.ndarray:
    """Radiance (..., 3) of rays from ``origin`` along unit ``d`` ending at ``p`` (normal
    ``n``, Lambertian ``albedo`` (..., 3)) or on the sky (``sky``), as the module says."""
    sun_az = math.radians(params["sun_azimuth"])
    mu = np.clip(d[..., 2], -1.0, 1.0)
    phi_view = np.degrees(np.arctan2(d[..., 1], d[..., 0]) - sun_az)
    z_eye = float(origin[2])
    hit_z = np.where(sky, z_eye, p[..., 2])
    panel = ~sky & (hit_z > GROUND_Z_TOL)
    length = np.where(sky, 0.0, np.linalg.norm(p - origin, axis=-1))
    # the panel's normal facing the eye, in the solver's frame (x toward the sun's azimuth)
    nn = np.where((np.sum(n * d, axis=-1) > 0)[..., None], -n, n)
    c, s = math.cos(-sun_az), math.sin(-sun_az)
    n_solver = np.stack([c * nn[..., 0] - s * nn[..., 1], s * nn[..., 0] + c * nn[..., 1], nn[..., 2]], axis=-1)
    out = np.empty(mu.shape + (3,))
    for ch, sol in enumerate(sols):
        same = next((c for c in range(ch) if sols[c] is sol and np.array_equal(albedo[..., c], albedo[..., ch])
                     and params["mfp"][c] == params["mfp"][ch]), None)
        if same is not None:  # a grey scene: the channel is a copy
            out[..., ch] = out[..., same]
            continue
        tau_eye = np.full(mu.shape, float(_tau_of_z(params, z_eye, ch)))
        L = sol.radiance(tau_eye, mu, phi_view)
        if np.any(panel):
            zp = hit_z[panel]
            tau_p = _tau_of_z(params, zp, ch)
            T = np.exp(-_segment_tau(params, ch, np.full(zp.shape, z_eye), zp, length[panel], mu[panel]))
            E, I_behind = panel_terms(sol, tau_p, mu[panel], phi_view[panel], n_solver[panel])
            L_panel = albedo[panel][:, ch] / math.pi * E
            L[panel] = L[panel] + T * (L_panel - I_behind)
        out[..., ch] = L
    return out


def _lagrange4(nodes: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Cubic (4-point Lagrange) interpolation on uniform ``nodes`` (m,) of ``values``
    (..., m) at ``t`` (...,): each row is interpolated at its own ``t``."""
    m = nodes.size
    values = np.broadcast_to(values, np.shape(t) + (m,))
    h = (nodes[-1] - nodes[0]) / (m - 1)
    k = np.clip(np.floor((t - nodes[0]) / h).astype(int) - 1, 0, m - 4)
    x = (t - nodes[0]) / h - k  # in [0, 3] for the four nodes k .. k + 3
    out = np.zeros(np.shape(t))
    for j in range(4):
        w = np.ones(np.shape(t))
        for i in range(4):
            if i != j:
                w = w * (x - i) / (j - i)
        out = out + w * np.take_along_axis(values, (k + j)[..., None], axis=-1)[..., 0]
    return out


def panel_terms(sol, tau_p, mu, phi, normals, nodes: int = PANEL_TAU_NODES):
    """Per panel ray: irradiance ``E(tau_p, n)`` on the panel and the field ``I(tau_p, w)``
    arriving from behind it. Panels are planar (a few distinct normals) and their rays span
    a range of depths: both are tabulated per normal on ``nodes`` uniform depths and
    interpolated by 4-point Lagrange (error ~ (range / nodes)^4, tested against the
    exact values), instead of solving a depth per ray."""
    E = np.empty(tau_p.shape)
    I = np.empty(tau_p.shape)
    keys = np.round(normals, 9)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    for k, n in enumerate(uniq):
        sel = inv.ravel() == k
        t = tau_p[sel]
        lo, hi = float(t.min()), float(t.max())
        if hi - lo <= 1e-9 * max(1.0, hi):  # one depth (a panel above the layer: tau = 0)
            E[sel] = sol.irradiance(np.array([lo]), n[None, :])[0]
            I[sel] = sol.radiance(t, mu[sel], phi[sel])
            continue
        if sel.sum() <= nodes:
            E[sel] = sol.irradiance(t, np.broadcast_to(n, t.shape + (3,)))
            I[sel] = sol.radiance(t, mu[sel], phi[sel])
            continue
        grid = np.linspace(lo, hi, nodes)
        E[sel] = _lagrange4(grid, sol.irradiance(grid, np.broadcast_to(n, grid.shape + (3,))), t)
        table = sol.radiance(grid[None, :], mu[sel][:, None], phi[sel][:, None])
        I[sel] = _lagrange4(grid, table, t)
    return E, I


def image(spec: SceneSpec, subpixel: int = SUBPIXEL_RAYS) -> np.ndarray:
    """The (H, W, 3) image of an image scene (camera kinds)."""
    params = spec.params
    sols = solutions(params)
    w, h = spec.film_size
    rays = trace(spec.load(), w, h, _offsets(subpixel))
    L = ray_radiance(params, sols, rays["origin"], rays["d"], rays["p"], rays["n"], rays["albedo"], rays["sky"])
    return L.mean(axis=0)


def probe_image(spec: SceneSpec) -> np.ndarray:
    """The probe's film: block i = diffuse mean radiance at z_i (no direct sun), (H, W, 3)."""
    params = spec.params
    z = np.asarray(spec.derived["probe"]["z_m"], dtype=np.float64)
    rows = int(spec.derived["probe"]["rows_per_depth"])
    N = np.stack([sol.mean_intensity(_tau_of_z(params, z, ch))[0] for ch, sol in enumerate(solutions(params))], -1)
    return np.repeat(N[:, None, None, :], rows, axis=1).reshape(len(z) * rows, 1, 3).repeat(params["width"], axis=1)


# ----------------------------------------------------------------- the render
def render(spec: SceneSpec, out=None, force: bool = False, stream=None) -> Path:
    """Solve ``spec``, write the EXR (mean, zero variance, metadata), return its path.

    Reused when a file with the same digest exists (unless ``force``). Raises
    :class:`~hazestudy.scenes.SceneError` for scenes that are not plane-parallel."""
    reason = plane_parallel_reason(spec.params)
    if reason:
        raise SceneError(f"--engine disort: {reason}", "noise_amplitude", spec.params.get("noise_amplitude"))
    stream = stream if stream is not None else sys.stderr
    settings = render_settings()
    digest = spec.digest(settings)
    path = output_path(spec, digest, out, prefix="disort-")
    if path.is_file() and not force and cached_digest(path) == digest:
        print(f"disort {spec.kind}: reusing {path} (same digest {digest[:12]})", file=stream, flush=True)
        return path
    t0 = time.perf_counter()
    mean = probe_image(spec) if spec.kind == "probe" else image(spec)
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(mean)):
        raise RuntimeError(f"disort {spec.kind}: {np.count_nonzero(~np.isfinite(mean))} non-finite pixel values")
    meta = spec.metadata()
    meta.update({
        "engine": "disort", "seeds": [], "wall_time_s": wall, "pass_times_s": [],
        "solver": {**sols_meta(spec.params), "subpixel_rays": SUBPIXEL_RAYS ** 2},
        "panel_approximation": PANEL_APPROXIMATION if spec.targets else None,
        "variance": "zero: a deterministic solution (accuracy stated under solver)",
        "digest": digest, "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    })
    exr.write_exr(path, {"": mean, "var": np.zeros_like(mean)}, meta)
    print(f"disort {spec.kind}: wrote {path} ({wall:.2f} s)", file=stream, flush=True)
    return path


def sols_meta(params: dict) -> dict:
    return solutions(params)[0].metadata()
