"""The laws of the paper's parameters (:mod:`analysis.laws`) as GLSL: a function of the
physical haze state giving lambda per channel, delta and N0/W per channel, so a shader
recomputes them when the weather changes.

The source is generated from a laws document (:func:`analysis.laws.evaluate.check_document`)
and the features' GLSL expressions (:data:`analysis.laws.features.FEATURES`): each law of
each regime becomes one function of the per-channel variables
(:data:`analysis.laws.features.VARIABLES`, as floats of those names), and
:data:`SIGNATURE` computes the variables and combines the laws exactly as
:func:`analysis.laws.evaluate.evaluate` does (the same clamped tables, the same
channel-mean delta; a target without a law, form ``none``, gives 0, its physical value). :func:`run_laws` executes it headless (llvmpipe) for the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis import constants as C
from analysis.atomic import atomic_folder
from analysis.laws.evaluate import DELTA_RULE, DOMAIN_SLACK, OPTIONAL_TARGETS, TARGETS, check_document
from analysis.laws.features import FEATURES, REGIMES, VARIABLES

from .export import GLSL_VERSION, MANIFEST, check_export_folder
from .runner import QUAD, VERTEX
from .uniforms import glsl_float

#: The entry point of the exported laws. It returns whether the state lies inside the
#: calibrated domain of its regime (every variable of every channel).
SIGNATURE = ("bool haze_laws(float h, vec3 mfp, vec3 albedo, float g, float sun_elevation, float eye_z, "
             "float angstrom, out vec3 lambda_fit, out float delta, out vec3 n0_over_white)")
#: The per-channel mean free path of a chromatic haze from its value at the reference
#: wavelength (or visibility / KOSCHMIEDER) and its Angstrom exponent, as the scenes resolve
#: it; exported where the constants of chromatic haze exist (:func:`channel_mfp_glsl`).
MFP_SIGNATURE = "vec3 haze_laws_channel_mfp(float mfp_reference, float angstrom)"
#: The exported file's name.
FILE_NAME = "haze_laws.glsl"
#: The per-channel variables as the laws' functions take them (GLSL floats).
_ARGS = ", ".join(f"float {v}" for v in VARIABLES)
_CALL = ", ".join(VARIABLES)


def _name(regime: str, target: str) -> str:
    return f"haze_law_{regime}_{target}"


def _floats(values) -> str:
    v = np.asarray(values, dtype=np.float64).ravel()
    return f"float[{v.size}]({', '.join(glsl_float(x) for x in v)})"


def _loglinear(fn: str, law: dict) -> str:
    terms = [f"{glsl_float(c)} * ({FEATURES[f].glsl})" for f, c in zip(law["features"], law["coef"])]
    body = "\n        + ".join(terms)
    return f"float {fn}({_ARGS}) {{\n    return {body};\n}}\n"


def _table(fn: str, law: dict) -> str:
    """Multilinear interpolation, clamped at the axes' ends, over a flattened row-major table."""
    axes = law["axes"]
    values = np.asarray(law["values"], dtype=np.float64)
    sizes = [len(a["values"]) for a in axes]
    strides = [int(np.prod(sizes[k + 1:])) for k in range(len(sizes))]
    lines = [f"const float {fn.upper()}_V[{values.size}] = {_floats(values)};"]
    for k, ax in enumerate(axes):
        lines.append(f"const float {fn.upper()}_X{k}[{sizes[k]}] = {_floats(ax['values'])};")
    lines.append(f"float {fn}({_ARGS}) {{")
    for k, ax in enumerate(axes):
        xs, n = f"{fn.upper()}_X{k}", sizes[k]
        lines.append(f"    float x{k} = clamp({FEATURES[ax['feature']].glsl}, {xs}[0], {xs}[{n - 1}]);")
        lines.append(f"    int i{k} = 0;")
        if n > 1:
            lines.append(f"    for (int k = 1; k < {n - 1}; ++k) if (x{k} >= {xs}[k]) i{k} = k;")
            lines.append(f"    float t{k} = (x{k} - {xs}[i{k}]) / ({xs}[i{k} + 1] - {xs}[i{k}]);")
    lines.append("    float r = 0.0;")
    moving = [k for k in range(len(axes)) if sizes[k] > 1]
    for corner in range(2 ** len(moving)):
        weight, index = [], []
        for k in range(len(axes)):
            if k in moving:
                up = (corner >> moving.index(k)) & 1
                weight.append(f"t{k}" if up else f"(1.0 - t{k})")
                index.append(f"(i{k} + {up}) * {strides[k]}")
            else:
                index.append(f"i{k} * {strides[k]}")
        w = " * ".join(weight) or "1.0"
        lines.append(f"    r += {w} * {fn.upper()}_V[{' + '.join(index)}];")
    lines += ["    return r;", "}", ""]
    return "\n".join(lines)


def _none(fn: str, law: dict) -> str:
    note = " ".join(str(law.get("note", "")).split())
    return f"// no law ({note or 'none fitted'}): the physical value\nfloat {fn}({_ARGS}) {{\n    return 0.0;\n}}\n"


def _derived(fn: str, law: dict) -> str:
    """``log_n0_over_white`` from the regime's laws of the light at the eye and of delta
    (:data:`analysis.laws.evaluate.DERIVED_EXPRESSION`; both are written before it)."""
    prefix = fn[: -len("log_n0_over_white")]
    return (f"// {law['expression']}\nfloat {fn}({_ARGS}) {{\n    return {prefix}{OPTIONAL_TARGETS[0]}({_CALL})"
            f"\n        + eye_depth_mfp * exp({prefix}log_delta_lambda({_CALL}));\n}}\n")


#: The GLSL writer of each form of :data:`analysis.laws.evaluate.FORMS`.
LAW_WRITERS = {"loglinear": _loglinear, "table": _table, "none": _none, "derived": _derived}


def _domain(regime: str, domain: dict) -> str:
    checks = []
    for var, (lo, hi) in domain.items():
        slack = DOMAIN_SLACK * max(abs(lo), abs(hi), 1.0)
        checks.append(f"({var} >= {glsl_float(lo - slack)} && {var} <= {glsl_float(hi + slack)})")
    return (f"bool haze_laws_in_domain_{regime}({_ARGS}) {{\n    return {' && '.join(checks) or 'true'};\n}}\n")


def _regime_branch(regime: str, present: bool) -> str:
    if not present:
        return (f"        // the laws have no {regime!r} regime: zeros, and false\n"
                "        t_mfp[c] = 0.0; t_delta[c] = 0.0; t_n0[c] = 0.0; ok = false;\n")
    return "".join(f"        {var}[c] = {_name(regime, t)}({_CALL});\n"
                   for var, t in zip(("t_mfp", "t_delta", "t_n0"), TARGETS)) + \
        f"        ok = ok && haze_laws_in_domain_{regime}({_CALL});\n"


def channel_mfp_glsl() -> str:
    """GLSL of :data:`MFP_SIGNATURE`: ``mfp_c = mfp_ref (wl_c / wl_ref)^angstrom`` at the channels'
    effective wavelengths (``analysis.constants.CHANNEL_WAVELENGTHS_NM``,
    ``REFERENCE_WAVELENGTH_NM``); "" where those constants do not exist (grey scenes only)."""
    wl = getattr(C, "CHANNEL_WAVELENGTHS_NM", None)
    ref = getattr(C, "REFERENCE_WAVELENGTH_NM", None)
    if wl is None or ref is None:
        return ""
    ratios = ", ".join(glsl_float(w / ref) for w in wl)
    return (f"// mfp per channel at {'/'.join(f'{w:g}' for w in wl)} nm from mfp at {ref:g} nm (visibility = "
            f"{C.KOSCHMIEDER:g} mfp there) and the Angstrom exponent\n"
            f"{MFP_SIGNATURE} {{\n    return mfp_reference * pow(vec3({ratios}), vec3(angstrom));\n}}\n")


def laws_glsl(doc: dict, source: str = "") -> str:
    """The GLSL 330 library (no ``main``) of the laws document ``doc`` defining :data:`SIGNATURE`;
    ``source`` (the document's path) is named in its header. ``LawsError`` for a bad document."""
    check_document(doc)
    parts = [GLSL_VERSION,
             f"// Laws of the paper's parameters across haze states (hazestudy), from {source or 'a laws document'}.",
             f"// Entry point: {SIGNATURE};",
             "// h layer top [m]; mfp true mean free path per channel [m]; albedo per channel; g HG asymmetry;",
             "// sun_elevation [deg]; eye_z eye height above the ground [m]; angstrom exponent (0: grey).",
             "// Out: lambda_fit [m] per channel, delta [1/m] (" + DELTA_RULE + "),",
             "// n0_over_white = N0 / W per channel [1] (W the scene white). Returns: inside the calibrated domain.",
             ""]
    for r in REGIMES:
        body = doc["regimes"].get(r)
        if body is None:
            continue
        for t in tuple(o for o in OPTIONAL_TARGETS if o in body["targets"]) + TARGETS:
            law = body["targets"][t]
            parts.append(f"// {r} {t}: {law['form']}")
            parts.append(LAW_WRITERS[law["form"]](_name(r, t), law))
        parts.append(_domain(r, body["domain"]))
    parts.append(channel_mfp_glsl())
    branches = {r: _regime_branch(r, r in doc["regimes"]) for r in REGIMES}
    parts.append(f"""{SIGNATURE} {{
    bool eye_inside = eye_z < h;
    float mu_sun = sin(radians(sun_elevation));
    vec3 t_mfp, t_delta, t_n0;
    bool ok = true;
    for (int c = 0; c < 3; ++c) {{
        float tau_h = h / mfp[c];
        float eye_depth_mfp = eye_inside ? (h - eye_z) / mfp[c] : 0.0;
        float eye_height_h = eye_inside ? 0.0 : (eye_z - h) / h;
        float albedo_c = albedo[c];
        {{
        float albedo = albedo_c;
        if (eye_inside) {{
{branches['inside']}        }} else {{
{branches['above']}        }}
        }}
    }}
    lambda_fit = exp(t_mfp) * mfp;
    vec3 delta_c = exp(t_delta) / mfp;
    delta = (delta_c.r + delta_c.g + delta_c.b) / 3.0;
    n0_over_white = exp(t_n0);
    return ok;
}}
""")
    return "\n".join(parts)


def readme(source: str) -> str:
    return f"""# Haze laws

`{FILE_NAME}` is GLSL `{GLSL_VERSION}` without `main`, generated from the laws document
`{source}`. Concatenate it in front of your shader and call

```glsl
{SIGNATURE};
```

whenever the haze changes: `h` the layer top [m], `mfp` the true mean free path per channel
[m] (for a chromatic haze the scene's per-channel value), `albedo` the single-scattering
albedo per channel, `g` the Henyey-Greenstein asymmetry, `sun_elevation` [deg], `eye_z`
the eye's height above the ground [m], `angstrom` the Angstrom exponent (0 for a grey haze).
It writes the paper's parameters: `lambda_fit` per channel [m], `delta` [1/m] ({DELTA_RULE})
and `n0_over_white` = N0 / W per channel (multiply by your scene white W, the radiance of a
white Lambertian surface under the sun and sky). For a chromatic haze given as `mfp` (or `visibility` / 3.912) at the reference wavelength and
an Angstrom exponent, `{MFP_SIGNATURE}` (where exported) gives the per-channel `mfp`.
`haze_laws` returns false where the state lies
outside the range the laws were calibrated on (the values are then extrapolated, or
clamped for tables: treat them with care). The Weber-Fechner `a` is a display preference
(the simulator's value), not a law.
"""


@dataclass(frozen=True)
class LawsExport:
    """The laws' GLSL and README, written as one unit (:meth:`write`)."""

    library: str
    source: str

    def file_names(self) -> list:
        return [FILE_NAME, "README.md"]

    def write(self, out_dir) -> list:
        """Write the files into ``out_dir`` atomically, listed in the export manifest; a folder
        with files no export wrote is refused (:class:`analysis.glsl.export.ExportConflict`)."""
        out = Path(out_dir)
        earlier = check_export_folder(out)
        texts = {FILE_NAME: self.library, "README.md": readme(self.source)}
        names = self.file_names()
        with atomic_folder(out, sum(len(t.encode()) for t in texts.values()) + 256) as tmp:
            for name, text in texts.items():
                (tmp / name).write_text(text)
            (tmp / MANIFEST).write_text("".join(f"{n}\n" for n in names))
        for stale in earlier - set(names):
            (out / stale).unlink(missing_ok=True)
        return [out / n for n in names]


def export_laws(doc: dict, source: str = "") -> LawsExport:
    """The export of the laws document ``doc`` (checked)."""
    return LawsExport(laws_glsl(doc, source), source)


HARNESS = """
uniform sampler2D in_h_eye_g_sun;     // (h, eye_z, g, sun_elevation)
uniform sampler2D in_mfp_angstrom;    // (mfp.rgb, angstrom)
uniform sampler2D in_albedo;          // (albedo.rgb, -)
layout(location = 0) out vec4 out_lambda_delta;
layout(location = 1) out vec4 out_n0w_ok;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 a = texelFetch(in_h_eye_g_sun, p, 0);
    vec4 b = texelFetch(in_mfp_angstrom, p, 0);
    vec4 c = texelFetch(in_albedo, p, 0);
    vec3 lam; float delta; vec3 n0w;
    bool ok = haze_laws(a.x, b.rgb, c.rgb, a.z, a.w, a.y, b.w, lam, delta, n0w);
    out_lambda_delta = vec4(lam, delta);
    out_n0w_ok = vec4(n0w, ok ? 1.0 : 0.0);
}
"""
#: Width of the framebuffer of :func:`run_laws` [px].
RUN_WIDTH = 64


def run_laws(library: str, ctx, h, eye_z, g, sun_elevation, mfp, albedo, angstrom) -> dict:
    """Execute the laws' GLSL ``library`` on ``ctx`` (:func:`analysis.glsl.runner.context`) for
    N states (``h``, ``eye_z``, ``g``, ``sun_elevation``, ``angstrom``: (N,); ``mfp``,
    ``albedo``: (N, 3)); float32 ``{"mfp_m": (N, 3), "delta_per_m": (N,), "n0_over_white":
    (N, 3), "in_domain": (N,) bool}``."""
    n = int(np.size(h))
    w, rows = RUN_WIDTH, -(-n // RUN_WIDTH)

    def grid(*cols):
        a = np.zeros((w * rows, 4), dtype="f4")
        a[:n] = np.column_stack([np.asarray(c, dtype=np.float64).reshape(n, -1) for c in cols])
        a[n:] = a[0]  # padding: a valid state
        return np.ascontiguousarray(a.reshape(rows, w, 4))

    inputs = {"in_h_eye_g_sun": grid(h, eye_z, g, sun_elevation), "in_mfp_angstrom": grid(mfp, angstrom),
              "in_albedo": grid(albedo, np.zeros(n))}
    prog = ctx.program(vertex_shader=VERTEX, fragment_shader=library + HARNESS)
    vao = ctx.vertex_array(prog, [(ctx.buffer(QUAD.tobytes()), "2f", "pos")])
    outs = [ctx.texture((w, rows), 4, dtype="f4") for _ in range(2)]
    fbo = ctx.framebuffer(color_attachments=outs)
    textures = []
    for unit, (name, arr) in enumerate(inputs.items()):
        tex = ctx.texture((w, rows), 4, arr.tobytes(), dtype="f4")
        tex.filter = (ctx.NEAREST, ctx.NEAREST)
        tex.use(unit)
        prog[name].value = unit
        textures.append(tex)
    fbo.use()
    vao.render(mode=ctx.TRIANGLE_STRIP)
    got = [np.frombuffer(fbo.read(components=4, dtype="f4", attachment=k), dtype="f4").reshape(-1, 4)[:n]
           for k in range(2)]
    for obj in (*textures, *outs, fbo, vao, prog):
        obj.release()
    return {"mfp_m": got[0][:, :3].copy(), "delta_per_m": got[0][:, 3].copy(), "n0_over_white": got[1][:, :3].copy(),
            "in_domain": got[1][:, 3] > 0.5}
