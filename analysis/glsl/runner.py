"""Run an exported shader headless (moderngl, EGL; Mesa's llvmpipe on a CPU) over per-pixel
geometry: RGBA32F input textures, a full-screen quad, an RGBA32F framebuffer read back."""

from __future__ import annotations

import numpy as np

VERTEX = """#version 330 core
in vec2 pos;
void main() { gl_Position = vec4(pos, 0.0, 1.0); }
"""
#: Full-screen quad as a triangle strip (clip coordinates).
QUAD = np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4")


def context():
    """A standalone EGL context; ``RuntimeError`` with what to install when there is none."""
    try:
        import moderngl

        return moderngl.create_standalone_context(backend="egl")
    except Exception as exc:  # ImportError, or moderngl's own Error without EGL libraries
        raise RuntimeError(f"no headless OpenGL (moderngl + EGL): {exc}. Install the Python package "
                           "moderngl and the system packages libegl1 libegl-mesa0 libgl1-mesa-dri "
                           "(scripts/setup.sh does)") from exc


class ShaderRunner:
    """One compiled shader on one context, reusable for many frames of one size."""

    def __init__(self, ctx, export, width: int, height: int):
        self.ctx, self.width, self.height = ctx, width, height
        self.prog = ctx.program(vertex_shader=VERTEX, fragment_shader=export.fragment())
        self.vao = ctx.vertex_array(self.prog, [(ctx.buffer(QUAD.tobytes()), "2f", "pos")])
        self.fbo = ctx.framebuffer(color_attachments=[ctx.texture((width, height), 4, dtype="f4")])
        self.textures = []
        unit = 3
        for name, arr in export.textures.items():
            d, h, w, c = arr.shape
            tex = ctx.texture3d((w, h, d), c, np.ascontiguousarray(arr, "f4").tobytes(), dtype="f4")
            mode = export.sampler(name)  # the shaders interpolate by the sampler
            filt = ctx.LINEAR if mode.filter == "linear" else ctx.NEAREST
            tex.filter = (filt, filt)
            tex.repeat_x, tex.repeat_y, tex.repeat_z = mode.repeat  # False: CLAMP_TO_EDGE
            self._set(name, unit)
            self.textures.append((tex, unit))
            unit += 1

    def set_geometry(self, view_dir, dist, albedo, eye_z, normal, sun_dir) -> None:
        """Per-pixel inputs (H, W[, 3]) as in ``harness.glsl``; row 0 is the framebuffer's bottom row."""
        shape = (self.height, self.width)
        dd = np.concatenate([view_dir, np.asarray(dist)[..., None]], -1)
        ae = np.concatenate([albedo, np.broadcast_to(np.float32(eye_z), shape)[..., None]], -1)
        nn = np.concatenate([normal, np.zeros(shape + (1,))], -1)
        self.inputs = []
        for unit, (name, arr) in enumerate((("geo_dir_dist", dd), ("geo_albedo_eye", ae), ("geo_normal", nn))):
            tex = self.ctx.texture((self.width, self.height), 4, np.ascontiguousarray(arr, "f4").tobytes(), dtype="f4")
            tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            self._set(name, unit)
            self.inputs.append(tex)
        self._set("geo_sun_dir", tuple(float(x) for x in np.asarray(sun_dir, "f4")))

    def _set(self, name, value) -> None:
        """Set a uniform unless the compiler removed it (a method that ignores the input)."""
        member = self.prog.get(name, None)
        if member is not None:
            member.value = value

    def draw(self) -> None:
        """Render one frame (not waited for)."""
        for tex, unit in self.textures:
            tex.use(unit)
        for unit, tex in enumerate(self.inputs):
            tex.use(unit)
        self.fbo.use()
        self.vao.render(mode=self.ctx.TRIANGLE_STRIP)

    def read(self) -> np.ndarray:
        """(H, W, 3) float32 of the last frame (a read-back: waits for it)."""
        raw = np.frombuffer(self.fbo.read(components=4, dtype="f4"), dtype="f4")
        return raw.reshape(self.height, self.width, 4)[..., :3].copy()


def run_shader(export, view_dir, dist, albedo, eye_z, normal, sun_dir, ctx=None) -> np.ndarray:
    """Evaluate ``export`` (a :class:`~analysis.glsl.export.ShaderExport`) per pixel; (H, W, 3) float32."""
    h, w = np.shape(dist)
    runner = ShaderRunner(ctx or context(), export, w, h)
    runner.set_geometry(view_dir, dist, albedo, eye_z, normal, sun_dir)
    runner.draw()
    return runner.read()
