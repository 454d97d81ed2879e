"""GLSL declarations of the exported parameters: uniforms with initialisers (the shader
runs as exported; a host may set them again) and compile-time constants, each with its
value's meaning and units in a comment; and how a table texture is sampled."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def glsl_float(v) -> str:
    """A float32 value as a GLSL literal that reads back to the same float32."""
    s = format(float(np.float32(v)), ".9g")
    return s if any(c in s for c in ".en") else s + ".0"


@dataclass(frozen=True)
class Uniform:
    """One exported parameter: ``float`` (scalar value) or ``vec3`` (3 values)."""

    kind: str  #: "float" or "vec3"
    name: str
    value: object
    comment: str  #: meaning and units

    def literal(self) -> str:
        if self.kind == "float":
            return glsl_float(self.value)
        v = np.broadcast_to(np.asarray(self.value, dtype=np.float64), (3,))
        return f"vec3({', '.join(glsl_float(x) for x in v)})"

    def declaration(self) -> str:
        return f"uniform {self.kind} {self.name} = {self.literal()};  // {self.comment}"


@dataclass(frozen=True)
class Constant:
    """A compile-time ``const float`` or ``#define`` (integers select code paths)."""

    name: str
    value: object
    comment: str
    define: bool = False

    def declaration(self) -> str:
        if self.define:
            return f"#define {self.name} {int(self.value)}  // {self.comment}"
        return f"const float {self.name} = {glsl_float(self.value)};  // {self.comment}"


@dataclass(frozen=True)
class Sampler:
    """A texture's filter (``linear`` or ``nearest``, on all axes) and wrap per axis (x, y, z:
    True REPEAT, False CLAMP_TO_EDGE)."""

    filter: str = "linear"
    repeat: tuple = (False, False, False)

    def describe(self) -> str:
        wrap = ", ".join(f"{a} {'REPEAT' if r else 'CLAMP_TO_EDGE'}" for a, r in zip("xyz", self.repeat))
        return f"{self.filter.upper()} filtering, wrapping {wrap}"
