"""The stability audit's pass criteria: a fit passes only if its optimiser moved and
converged (``find_map``'s record, ``stages.stability.fit_verdict``)."""

from __future__ import annotations

import types

import numpy as np

from analysis.calibration.sampling import find_map
from hazestudy.stages import stability as S


class _Post:
    """A stand-in posterior: log p = -|x - centre|^2 / 2 on the box [-5, 5]^2."""

    def __init__(self, centre):
        self.centre = np.asarray(centre, float)
        self.space = types.SimpleNamespace(lo=np.full(2, -5.0), hi=np.full(2, 5.0))
        self.free = np.arange(2)

    def __call__(self, x):
        return (-0.5 * float(np.sum((np.asarray(x) - self.centre) ** 2)),)


def _fit(search, at_bound=False, mfp=10.0):
    return {"map": {"mfp": [mfp], "a": 0.2}, "params": {"a": {"at_prior_bound": at_bound}, "mfp": {"fixed": False}},
            "map_search": search}


def test_find_map_records_whether_it_moved():
    post = _Post([1.0, -2.0])
    info = {}
    x = find_map(post, np.zeros(2), info)
    assert np.allclose(x, [1.0, -2.0], atol=1e-5)
    assert info["map_logp"] > info["start_logp"] and info["chosen"] != "start" and info["converged"]
    ok, text = S.fit_verdict(_fit(info))
    assert ok, text
    # started at the optimum: the MAP is its start, which is no evidence of a search
    info = {}
    find_map(post, np.array([1.0, -2.0]), info)
    assert info["map_logp"] == info["start_logp"]
    ok, text = S.fit_verdict(_fit(info))
    assert not ok and "the MAP is its start" in text


def test_fit_verdict_needs_convergence_and_no_bound():
    moved = {"start_logp": -10.0, "map_logp": -1.0, "chosen": "powell", "converged": True}
    assert S.fit_verdict(_fit(moved))[0]
    assert not S.fit_verdict(_fit({**moved, "converged": False}))[0]
    assert not S.fit_verdict(_fit(moved, at_bound=True))[0]
    assert not S.fit_verdict(_fit({}))[0]  # no record of the search: not a pass
    # a MAP on the mean free path's lower prior bound (0.1 m) with the median off it
    ok, text = S.fit_verdict(_fit(moved, mfp=0.1))
    assert not ok and "MAP on a prior bound: mfp" in text
    assert not S.fit_verdict({**_fit(moved), "map": {"a": float("nan")}})[0]
