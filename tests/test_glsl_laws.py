"""The laws' GLSL (analysis/glsl/laws.py), executed on Mesa's llvmpipe through headless EGL,
against NumPy's :func:`analysis.laws.evaluate.evaluate` over many random haze states.

The shader computes in float32, NumPy in float64 from the same float32-rounded inputs: the
parameters must agree to ``FLOAT32`` relative (the suite's float32 tolerance; the laws'
targets are short sums of terms of order one and their exponentials, whose float32
rounding and llvmpipe's log/exp are near 1e-6 relative), and the in-domain flag must agree
wherever no variable lies within float32 rounding of a domain edge. The random states
cover both regimes, clamped tables and states outside the domain. No EGL: the tests fail and
say what to install (as tests/test_shader.py).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from analysis.glsl.export import MANIFEST
from analysis.glsl.laws import MFP_SIGNATURE, SIGNATURE, channel_mfp_glsl, export_laws, laws_glsl, run_laws
from analysis.glsl.runner import QUAD, VERTEX
from analysis.laws.evaluate import LawsError, evaluate, outside_domain
from hazestudy.scenes import PARAMS, resolve
from laws_fixture import laws_document
from tolerances import FLOAT32

#: Random states compared [1].
STATES = 600
#: Relative distance from a domain edge below which float32 may round the flag either way [1].
EDGE = 1e-5



def random_states(rng, n):
    """Haze states over wider ranges than the fixture's domains, half with the eye inside."""
    h = rng.uniform(20, 500, n)
    inside = rng.random(n) < 0.5
    eye = np.where(inside, h * rng.uniform(0.01, 0.99, n), h * (1 + np.exp(rng.uniform(np.log(0.005), np.log(2), n))))
    cols = {"h": h, "mfp": np.exp(rng.uniform(np.log(2), np.log(400), (n, 3))), "albedo": rng.uniform(0.7, 0.999, (n, 3)),
            "g": rng.uniform(0, 0.95, n), "sun_elevation": rng.uniform(5, 90, n), "eye_z": eye,
            "angstrom": rng.uniform(0, 1.5, n)}
    return {k: np.asarray(v, np.float32).astype(np.float64) for k, v in cols.items()}


def _near_edge(domain, v) -> bool:
    grown = {k: [lo - EDGE * max(abs(lo), 1), hi + EDGE * max(abs(hi), 1)] for k, (lo, hi) in domain.items()}
    shrunk = {k: [lo + EDGE * max(abs(lo), 1), hi - EDGE * max(abs(hi), 1)] for k, (lo, hi) in domain.items()}
    return bool(outside_domain(grown, v)) != bool(outside_domain(shrunk, v))


def _compare(ctx, doc):
    s = random_states(np.random.default_rng(20), STATES)
    got = run_laws(laws_glsl(doc), ctx, s["h"], s["eye_z"], s["g"], s["sun_elevation"], s["mfp"], s["albedo"],
                   s["angstrom"])
    worst, flags, regimes = 0.0, [], set()
    for i in range(STATES):
        lp = evaluate(doc, {k: v[i] for k, v in s.items()})
        regimes.add(lp.regime)
        for key, ref in (("mfp_m", lp.mfp_m), ("delta_per_m", lp.delta_per_m), ("n0_over_white", lp.n0_over_white)):
            err = float(np.max(np.abs(got[key][i] - ref) / np.abs(ref)))
            assert err <= FLOAT32, f"state {i} ({lp.regime}): {key} shader {got[key][i]} numpy {ref} (rel {err:.2e})"
            worst = max(worst, err)
        if not _near_edge(doc["regimes"][lp.regime]["domain"], lp.variables):
            assert bool(got["in_domain"][i]) == lp.in_domain, f"state {i}: in-domain flag differs"
            flags.append(lp.in_domain)
    assert regimes == {"inside", "above"}
    assert any(flags) and not all(flags), "the random states should fall both inside and outside the domain"
    return worst


def test_glsl_laws_match_numpy_on_random_states(ctx):
    worst = _compare(ctx, laws_document())
    print(f"max relative difference GLSL (llvmpipe, float32) vs NumPy (float64): {worst:.2e}")


def test_glsl_laws_of_a_target_without_a_law_match_numpy(ctx):
    doc = laws_document()
    doc["regimes"]["above"]["targets"]["log_delta_lambda"] = {"form": "none", "note": "too few states"}
    _compare(ctx, doc)


def test_glsl_laws_with_one_regime_return_false_for_the_other(ctx):
    doc = laws_document()
    del doc["regimes"]["above"]
    s = random_states(np.random.default_rng(3), 64)
    got = run_laws(laws_glsl(doc), ctx, s["h"], s["eye_z"], s["g"], s["sun_elevation"], s["mfp"], s["albedo"],
                   s["angstrom"])
    above = s["eye_z"] >= s["h"]
    assert above.any() and not got["in_domain"][above].any()
    with pytest.raises(LawsError, match="no 'above' regime"):
        evaluate(doc, {k: v[int(np.argmax(above))] for k, v in s.items()})


def test_glsl_laws_refuse_a_bad_document():
    doc = copy.deepcopy(laws_document())
    doc["regimes"]["inside"]["targets"]["log_mfp_ratio"]["features"][1] = "log_nonsense"
    with pytest.raises(LawsError, match="unknown feature 'log_nonsense'"):
        laws_glsl(doc)


def test_export_writes_the_library_and_a_readme(tmp_path):
    files = export_laws(laws_document(), "fixture.json").write(tmp_path / "out")
    assert [f.name for f in files] == ["haze_laws.glsl", "README.md"]
    assert SIGNATURE in files[0].read_text() and SIGNATURE in files[1].read_text()
    assert (tmp_path / "out" / MANIFEST).read_text().split() == ["haze_laws.glsl", "README.md"]


MFP_HARNESS = """
uniform float mfp_reference;
uniform float angstrom;
out vec4 colour;
void main() { colour = vec4(haze_laws_channel_mfp(mfp_reference, angstrom), 1.0); }
"""


@pytest.mark.skipif("angstrom" not in PARAMS or not channel_mfp_glsl(),
                    reason="no chromatic haze here (the scene has no 'angstrom' parameter)")
@pytest.mark.parametrize("angstrom", [0.0, 0.7, 1.3, 2.5])
def test_glsl_channel_mfp_is_what_the_scenes_resolve(ctx, angstrom):
    prog = ctx.program(vertex_shader=VERTEX, fragment_shader=laws_glsl(laws_document()) + MFP_HARNESS)
    prog["mfp_reference"].value, prog["angstrom"].value = 20.0, angstrom
    fbo = ctx.framebuffer(color_attachments=[ctx.texture((1, 1), 4, dtype="f4")])
    fbo.use()
    ctx.vertex_array(prog, [(ctx.buffer(QUAD.tobytes()), "2f", "pos")]).render(mode=ctx.TRIANGLE_STRIP)
    got = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype="f4")[:3]
    want = resolve("inside", {"mfp": 20.0, "angstrom": angstrom}).params["mfp"]
    np.testing.assert_allclose(got, want, rtol=FLOAT32)
    assert MFP_SIGNATURE in laws_glsl(laws_document())
