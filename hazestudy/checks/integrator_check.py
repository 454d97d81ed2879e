"""Per-pixel agreement of two path-traced renders of one scene (e.g. ``haze`` against
``volpath``), from their independent passes.

Each render is ``K`` passes (seeds ``seed + k``, as :mod:`hazestudy.engines.pathtracer`); pixels are
the channel mean (the channels of a grey medium are one sample, not three). :func:`compare`
is the study's one agreement test, :func:`analysis.agreement.compare` (per-pixel chi^2 of
the z-scores against its Student-t expectation, and the mean relative difference, each
with an acceptance rule derived from the number of pixels and passes).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis import agreement

#: Noise amplitude A of the "patchy" case [1].
PATCHY_AMPLITUDE = 0.5
#: The density cases compared: name -> scene parameter overrides.
CASES = {"uniform": {}, "exponential": {"profile": "exponential"}, "soft_top": {"profile": "soft_top"},
         "patchy": {"noise_amplitude": PATCHY_AMPLITUDE}}
#: Russian roulette from the first bounce (``rr_depth``), which ``haze``'s uncapped
#: roulette allows: benchmarked for speed, checked for agreement with ``volpath`` [bounces].
EARLY_RR_DEPTH = 1


#: The scene files' one ``hazeslab`` block (``<medium type="hazeslab" id="haze">``).
HAZESLAB_BLOCK = re.compile(r'<medium type="hazeslab" id="haze">.*?</medium>', re.DOTALL)


def swap_medium(spec, block: str, folder: Path) -> Path:
    """``spec``'s scene file with its ``hazeslab`` block replaced by ``block`` (another
    medium with id ``haze``), written to ``folder``: the same scene on another medium."""
    text, n = HAZESLAB_BLOCK.subn(lambda _: block, spec.file.read_text())
    if n != 1:
        raise ValueError(f"{spec.file}: expected one hazeslab medium block, found {n}")
    path = Path(folder) / spec.file.name
    path.write_text(text)
    return path


@dataclass
class Passes:
    """``passes`` (K, H, W) float64 channel means, and the render time of all of them:
    process CPU seconds (every Dr.Jit thread), robust to other jobs on shared cores."""
    passes: np.ndarray
    seconds: float

    @property
    def mean(self) -> np.ndarray:
        return self.passes.mean(0)

    @property
    def var(self) -> np.ndarray:
        """Variance of the mean over passes, ``s^2 / K``."""
        return agreement.mean_and_variance(self.passes)[1]


def render_passes(mi, scene, passes: int, spp: int, seed: int, channel=None) -> Passes:
    """``passes`` independent renders of ``scene`` (seeds ``seed + k``), timed in process
    CPU seconds; pixels are the channel mean, or ``channel`` (0-2) if given."""
    out = []
    t0 = time.process_time()
    for k in range(passes):
        image = np.array(mi.render(scene, seed=seed + k, spp=spp), dtype=np.float64)[..., :3]
        out.append(image.mean(-1) if channel is None else image[..., channel])
    return Passes(np.stack(out), time.process_time() - t0)


def render_spec(spec, integrator: str, passes: int, spp: int, seed: int, file=None, rr_depth=None,
                channel=None) -> Passes:
    """``passes`` of the scene ``spec`` (a ``SceneSpec``; from scene ``file`` if given)
    with ``integrator`` at ``analysis.constants.MAX_DEPTH`` and ``rr_depth`` (default
    ``RR_DEPTH``, the references'); one warm-up sample first so that the timing excludes
    Dr.Jit's kernel compilation. ``channel`` as :func:`render_passes`."""
    from analysis import constants as C

    from hazestudy.infra.mitsuba_env import mitsuba

    mi = mitsuba()
    depth = {"spp": spp, "max_depth": C.MAX_DEPTH, "rr_depth": C.RR_DEPTH if rr_depth is None else rr_depth}
    scene = spec.load_file(file or spec.file, integrator, **depth)
    mi.render(scene, seed=max(seed - 1, 0), spp=spp)
    return render_passes(mi, scene, passes, spp, seed, channel)


def compare(a: Passes, b: Passes) -> agreement.Agreement:
    """Agreement of ``b`` with ``a`` (:func:`analysis.agreement.compare`; ``a`` with zero
    variance, e.g. a noise-free image repeated, is a noise-free reference)."""
    va = a.var
    noise_free = not np.any(va > 0)
    return agreement.compare(a.mean, va, None if noise_free else len(a.passes), b.mean, b.var, len(b.passes))


def efficiency(p: Passes) -> np.ndarray:
    """Per-pixel efficiency ``1 / (variance of one pass x CPU time of one pass)`` [1/s]."""
    k = len(p.passes)
    return 1.0 / (p.passes.var(0, ddof=1) * (p.seconds / k))
