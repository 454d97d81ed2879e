"""Assemble and write one method's GLSL ``#version 330 core`` shader, its tables and a README."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.atomic import atomic_folder

from .methods import EXPORTERS, PATCHY_EXPORTERS
from .uniforms import Sampler

GLSL_VERSION = "#version 330 core"
#: The per-pixel entry point every exported shader defines.
SIGNATURE = "vec3 haze_pixel(float eye_z, vec3 view_dir, float dist, vec3 albedo, vec3 normal, vec3 sun_dir)"
_HERE = Path(__file__).parent


def glsl_source(name: str) -> str:
    """Text of one of this package's ``.glsl`` files."""
    return (_HERE / name).read_text()


@dataclass(frozen=True)
class ShaderExport:
    """One method's shader: ``library`` defines :data:`SIGNATURE` (no ``main``);
    ``textures`` maps sampler uniform names to float32 (depth, height, width, channels)
    tables (RGBA, or one channel), uploaded as :meth:`sampler` says (LINEAR, CLAMP_TO_EDGE
    unless ``samplers`` names the texture)."""

    method: str
    library: str
    textures: dict = field(default_factory=dict)
    notes: tuple = ()
    #: sampler uniform name -> :class:`Sampler` (textures not named: ``Sampler()``).
    samplers: dict = field(default_factory=dict)

    def sampler(self, name: str) -> "Sampler":
        """How texture ``name`` is filtered and wrapped."""
        return self.samplers.get(name, Sampler())

    def fragment(self) -> str:
        """A complete fragment shader: the library plus :file:`harness.glsl` (geometry textures in)."""
        return self.library + "\n" + glsl_source("harness.glsl")

    def file_names(self) -> list:
        """The names :meth:`write` writes, in order."""
        return [f"haze_{self.method}.glsl", *(f"{n}.npy" for n in self.textures), "harness.glsl", "README.md"]

    def write(self, out_dir) -> list:
        """Write ``haze_<method>.glsl``, one ``<sampler>.npy`` per table, ``harness.glsl`` and
        ``README.md`` into ``out_dir`` as one unit (all land or none: a full disk leaves no half
        export), and list them in :data:`MANIFEST` there. A folder holding files an export did
        not write is refused (:class:`ExportConflict`), so no user's file is ever replaced; the
        files of an earlier export there are replaced."""
        out = Path(out_dir)
        earlier = check_export_folder(out)
        arrays = {n: np.ascontiguousarray(a, dtype=np.float32) for n, a in self.textures.items()}
        texts = {f"haze_{self.method}.glsl": self.library, "harness.glsl": glsl_source("harness.glsl"),
                 "README.md": readme(self)}
        names = self.file_names()
        needed = sum(len(t.encode()) for t in texts.values()) + sum(a.nbytes + 128 for a in arrays.values())
        with atomic_folder(out, needed) as tmp:
            for name, text in texts.items():
                (tmp / name).write_text(text)
            for name, arr in arrays.items():
                np.save(tmp / f"{name}.npy", arr)
            (tmp / MANIFEST).write_text("".join(f"{n}\n" for n in names))
        for stale in earlier - set(names):
            (out / stale).unlink(missing_ok=True)
        return [out / n for n in names]


#: The list of files an export wrote, beside them (how a later export knows them as its own).
MANIFEST = ".hazestudy-export"


class ExportConflict(ValueError):
    """The export's folder is a file, or holds files that no export wrote."""


def check_export_folder(out) -> set:
    """The names an earlier export wrote in ``out`` (empty if new or empty); raise
    :class:`ExportConflict` if ``out`` is a file or holds any other file."""
    out = Path(out)
    if not out.exists():
        return set()
    if not out.is_dir():
        raise ExportConflict(f"{out}: exists and is not a folder; give a new or empty folder for the export")
    manifest = out / MANIFEST
    try:
        earlier = set(manifest.read_text().split()) if manifest.is_file() else set()
    except (OSError, UnicodeDecodeError):
        earlier = set()
    foreign = sorted(p.name for p in out.iterdir() if p.name not in earlier | {MANIFEST})
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ExportConflict(f"{out}: holds files this export did not write ({shown}); nothing was written: give a "
                             f"new or empty folder")
    return earlier


def export_shader(method: str, physics, params=None) -> ShaderExport:
    """The shader of ``method`` (any of ``analysis.model.ALL_METHODS``) for one scene.

    ``physics``: :class:`analysis.corrected.physics.ScenePhysics` (layer, sky; the tables of the
    corrected methods), or :class:`analysis.corrected.patchy.PatchyPhysics` for the patchy-haze
    methods (``effective``, ``column``); ``params``: :class:`analysis.model.HazeParams` for the paper's
    methods (calibrated or physical), ignored by the corrected ones. ``ValueError`` for
    an unknown method or missing parameters."""
    exporters = {**EXPORTERS, **PATCHY_EXPORTERS}
    if method not in exporters:
        raise ValueError(f"no shader for method {method!r}; choose from {sorted(exporters)}")
    part = exporters[method](method, physics, params)
    lines = [GLSL_VERSION, f"// Haze model {method!r}, exported by analysis.glsl (hazestudy).",
             f"// Entry point: {SIGNATURE}", "// Parameters (values as exported; units in brackets):"]
    lines += [c.declaration() for c in part["constants"]] + [u.declaration() for u in part["uniforms"]]
    lines += [f"// {n}" for n in part["notes"]]
    body = "\n".join(glsl_source(s) for s in part["sources"])
    return ShaderExport(method, "\n".join(lines) + "\n\n" + body, part["textures"], tuple(part["notes"]),
                        part.get("samplers", {}))


def readme(export: ShaderExport) -> str:
    """How to call the exported shader (README.md beside it)."""
    tex = "".join(f"* `{n}.npy`: float32 array of shape {tuple(a.shape)} = (depth, height, width, channels); upload "
                  f"as a {'RGBA32F' if a.shape[-1] == 4 else 'R32F'} 3-D texture (`texture3d((w, h, d), {a.shape[-1]}, "
                  f"arr.tobytes(), dtype='f4')` in moderngl) with {export.sampler(n).describe()}, and bind it to the "
                  f"sampler uniform `{n}`. The shader interpolates by the sampler: where the hardware filters "
                  f"with low-precision weights (8-bit fractions on many GPUs) the result differs from the "
                  f"float32 interpolation by up to 1/512 of a neighbour difference.\n"
                  for n, a in export.textures.items()) or "* none: this method has no tables.\n"
    return f"""# Haze shader `{export.method}`

`haze_{export.method}.glsl` is GLSL `{GLSL_VERSION}` without `main`. Concatenate it in
front of your fragment shader and call

```glsl
{SIGNATURE};
```

per pixel: `eye_z` the eye's height above the ground [m], `view_dir` the unit view
direction (z up), `dist` the distance to the first surface along it [m] (`+inf` or
>= 1e30 for sky), `albedo` that surface's Lambertian albedo, `normal` its unit normal
(either side), `sun_dir` the unit vector toward the sun. It returns the pixel's linear
colour in the scene's radiance units (before any tone mapping). Parameters are uniforms
with their exported values as initialisers (units in the comments), so the shader runs
as is; set them again to change them.

Tables:
{tex}
`harness.glsl` is a complete example `main` (what the tests and `hazestudy bench shader`
run): it reads the per-pixel geometry from RGBA32F textures and writes `haze_pixel` into
a float framebuffer.

{chr(10).join(export.notes)}
"""
