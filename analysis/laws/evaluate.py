"""Evaluate a laws document (:mod:`analysis.laws`) at one haze state: the paper's
parameters, whether the state lies inside what was calibrated, and the expected error of
each method there.

Per colour channel c the state's variables ``v_c`` (:func:`analysis.laws.features.variables`)
give each target ``T`` of the state's regime:

* ``loglinear``: ``T_c = sum_i coef_i FEATURE_i(v_c)``;
* ``table``: multilinear interpolation of ``values`` at the features ``FEATURE_k(v_c)`` of
  the axes, each clamped to its axis' first and last value (no extrapolation);
* ``none``: the study found no law for the target (too few states identify it; its
  ``note`` says why): the target is 0, the physical value (lambda_fit = lambda_c,
  delta_c = 1 / lambda_c, N0 = W), and the target is listed in ``no_law``.

The model's parameters (:class:`analysis.model.HazeParams`) follow:

* ``mfp_m``          ``lambda_fit,c = exp(log_mfp_ratio_c) lambda_c`` [m], lambda_c the channel's true mfp;
* ``delta_per_m``    one value (the model's delta is one number): the mean over the channels
  of ``delta_c = exp(log_delta_lambda_c) / lambda_c`` [1/m] (:data:`DELTA_RULE`, as the laws'
  stage scores the laws: :func:`analysis.laws.fit.law_params`); for a grey haze the three
  are equal;
* ``n0_over_white``  ``exp(log_n0_over_white_c)`` [1]; ``N0 = n0_over_white W`` with W the scene
  white (:func:`analysis.perception.scene_white`) [radiance];
* ``a``              the simulator's :data:`analysis.constants.SIMULATOR_A` (a display preference, not a law).

The expected error of a method at the state is interpolated from the designed states'
``error_de00`` (:func:`expected_error`, rule :data:`ERROR_RULE`).

A document that is not of this form raises :class:`LawsError` naming the place in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from analysis import constants as C
from analysis.perception import scene_white

from .features import FEATURES, REGIMES, VARIABLES, regime as regime_of, variables as variables_of

#: The laws document's schema version this module reads.
SCHEMA = 1
#: The targets every regime must give (``log`` of the dimensionless parameters).
TARGETS = ("log_mfp_ratio", "log_delta_lambda", "log_n0_over_white")
#: The forms of a law (``none``: the study found none; the target takes its physical value 0;
#: ``derived``: see :data:`DERIVED_EXPRESSION`).
FORMS = ("loglinear", "table", "none", "derived")
#: Targets a regime may carry besides :data:`TARGETS` (analysis/laws/__init__.py): the light at
#: the eye, log(N(z_eye) / W) with N(z_eye) = N0 exp(-delta (h - z_eye)), which an image from
#: inside the haze pins (the laws' stage fits it there in place of N0 / W).
OPTIONAL_TARGETS = ("log_n_eye_over_white",)
#: The one ``derived`` law: ``log_n0_over_white`` from the light at the eye and the delta law.
DERIVED_EXPRESSION = "log_n_eye_over_white + exp(log_delta_lambda) * eye_depth_mfp"
#: How the model's one delta comes from the channels' laws.
DELTA_RULE = "mean over the channels of exp(log_delta_lambda_c) / lambda_c"
#: Designed states whose errors are interpolated (the nearest ones) [1].
ERROR_NEIGHBOURS = 4
#: Inverse-distance power of the interpolation [1].
ERROR_POWER = 2.0
#: Variables compared on a log scale in the interpolation's distance (they span decades).
LOG_COORDINATES = ("tau_h", "eye_depth_mfp", "eye_height_h")
ERROR_RULE = (f"inverse-distance (power {ERROR_POWER:g}) mean of the {ERROR_NEIGHBOURS} nearest designed states "
              f"of the regime; distance: root of the sum over the domain's variables of the channel-mean squared "
              f"difference, each variable mapped onto [0, 1] across its domain (log scale for "
              f"{', '.join(LOG_COORDINATES)}); a state at distance 0 gives its own error")
#: Relative slack of the domain check: a state on the domain's edge is inside [1].
DOMAIN_SLACK = 1e-9


class LawsError(ValueError):
    """A laws document that is not of the schema; the message names where (``.where``)."""

    def __init__(self, where: str, why: str):
        self.where = where
        super().__init__(f"laws document: {where}: {why}")


# --- checking the document ---------------------------------------------------------------


def _finite_list(x, where: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise LawsError(where, f"must be numbers, got {x!r:.60}") from None
    if not np.all(np.isfinite(a)):
        raise LawsError(where, "must be finite numbers")
    return a


def _feature(name, where: str) -> str:
    if not isinstance(name, str) or name not in FEATURES:
        raise LawsError(where, f"unknown feature {name!r} (known: {', '.join(FEATURES)})")
    return name


def check_law(law, where: str) -> dict:
    """``law`` checked (:class:`LawsError` otherwise); returns it."""
    if not isinstance(law, dict):
        raise LawsError(where, f"must be an object with a 'form', got {type(law).__name__}")
    form = law.get("form")
    if form not in FORMS:
        raise LawsError(f"{where}.form", f"unknown form {form!r} (known: {', '.join(FORMS)})")
    if form == "loglinear":
        feats = law.get("features")
        if not isinstance(feats, list) or not feats:
            raise LawsError(f"{where}.features", "must be a non-empty list of feature names")
        for i, f in enumerate(feats):
            _feature(f, f"{where}.features[{i}]")
        coef = _finite_list(law.get("coef"), f"{where}.coef")
        if coef.shape != (len(feats),):
            raise LawsError(f"{where}.coef", f"must be {len(feats)} numbers (one per feature), got shape {coef.shape}")
        return law
    if form == "none":
        return law
    if form == "derived":
        if law.get("expression") != DERIVED_EXPRESSION:
            raise LawsError(f"{where}.expression", f"must be {DERIVED_EXPRESSION!r}, got {law.get('expression')!r:.80}")
        return law
    axes = law.get("axes")
    if not isinstance(axes, list) or not axes:
        raise LawsError(f"{where}.axes", "must be a non-empty list of {'feature', 'values'}")
    shape = []
    for i, ax in enumerate(axes):
        w = f"{where}.axes[{i}]"
        if not isinstance(ax, dict):
            raise LawsError(w, "must be an object {'feature', 'values'}")
        _feature(ax.get("feature"), f"{w}.feature")
        v = _finite_list(ax.get("values"), f"{w}.values")
        if v.ndim != 1 or v.size < 1 or np.any(np.diff(v) <= 0):
            raise LawsError(f"{w}.values", "must be a list of increasing numbers")
        shape.append(v.size)
    try:
        values = np.asarray(law.get("values"), dtype=np.float64)
    except (TypeError, ValueError):
        raise LawsError(f"{where}.values", f"must be a nested list of numbers of shape {tuple(shape)}") from None
    if values.shape != tuple(shape):
        raise LawsError(f"{where}.values", f"must have shape {tuple(shape)} (the axes' lengths), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise LawsError(f"{where}.values", "must be finite numbers")
    return law


def check_document(doc) -> dict:
    """The laws document ``doc`` checked whole (schema, regimes, domains, laws, states);
    :class:`LawsError` naming the first problem. Returns ``doc``."""
    if not isinstance(doc, dict):
        raise LawsError("top level", f"must be an object, got {type(doc).__name__}")
    if doc.get("schema") != SCHEMA:
        raise LawsError("schema", f"is {doc.get('schema')!r}; this code reads schema {SCHEMA}")
    regimes = doc.get("regimes")
    if not isinstance(regimes, dict) or not regimes:
        raise LawsError("regimes", f"must be a non-empty object with keys among {', '.join(REGIMES)}")
    for r, body in regimes.items():
        if r not in REGIMES:
            raise LawsError(f"regimes.{r}", f"unknown regime (known: {', '.join(REGIMES)})")
        if not isinstance(body, dict):
            raise LawsError(f"regimes.{r}", "must be an object")
        domain = body.get("domain")
        if not isinstance(domain, dict):
            raise LawsError(f"regimes.{r}.domain", "must be an object {variable: [lo, hi]}")
        for var, lohi in domain.items():
            if var not in VARIABLES:
                raise LawsError(f"regimes.{r}.domain.{var}", f"unknown variable (known: {', '.join(VARIABLES)})")
            b = _finite_list(lohi, f"regimes.{r}.domain.{var}")
            if b.shape != (2,) or b[0] > b[1]:
                raise LawsError(f"regimes.{r}.domain.{var}", f"must be [lo, hi] with lo <= hi, got {lohi!r}")
        targets = body.get("targets")
        if not isinstance(targets, dict):
            raise LawsError(f"regimes.{r}.targets", f"must be an object with {', '.join(TARGETS)}")
        for t in TARGETS + tuple(o for o in OPTIONAL_TARGETS if o in targets):
            if t not in targets:
                raise LawsError(f"regimes.{r}.targets", f"lacks {t!r}")
            check_law(targets[t], f"regimes.{r}.targets.{t}")
            if targets[t]["form"] == "derived" and (t != "log_n0_over_white" or OPTIONAL_TARGETS[0] not in targets
                                                    or targets[OPTIONAL_TARGETS[0]]["form"] == "derived"):
                raise LawsError(f"regimes.{r}.targets.{t}", "only log_n0_over_white may be derived, and only with a "
                                                            "log_n_eye_over_white law beside it")
        unknown = sorted(set(targets) - set(TARGETS) - set(OPTIONAL_TARGETS))
        if unknown:
            raise LawsError(f"regimes.{r}.targets.{unknown[0]}", f"unknown target (known: {', '.join(TARGETS)})")
        states = body.get("states", [])
        if not isinstance(states, list):
            raise LawsError(f"regimes.{r}.states", "must be a list")
        for i, s in enumerate(states):
            _check_state(s, f"regimes.{r}.states[{i}]")
    return doc


def _check_state(s, where: str) -> None:
    if not isinstance(s, dict):
        raise LawsError(where, "must be an object")
    if not isinstance(s.get("variables"), dict) and not isinstance(s.get("state"), dict):
        raise LawsError(where, "needs 'variables' or 'state'")
    for var, val in (s.get("variables") or {}).items():
        if var not in VARIABLES:
            raise LawsError(f"{where}.variables.{var}", f"unknown variable (known: {', '.join(VARIABLES)})")
        _finite_list(val, f"{where}.variables.{var}")
    errs = s.get("error_de00", {})
    if not isinstance(errs, dict):
        raise LawsError(f"{where}.error_de00", "must be an object {method: {'median', 'p90'}}")
    for m, e in errs.items():
        if e is None:
            continue
        if not isinstance(e, dict):
            raise LawsError(f"{where}.error_de00.{m}", "must be an object {'median', 'p90'} or null")
        for k in ("median", "p90"):  # NaN (no pixels to score) and null are allowed: skipped
            if e.get(k) is not None and not isinstance(e[k], (int, float)):
                raise LawsError(f"{where}.error_de00.{m}.{k}", f"must be a number, got {e[k]!r:.60}")


# --- evaluating ---------------------------------------------------------------------------


def _channel(v: dict, c: int) -> dict:
    return {k: np.asarray(x, dtype=np.float64)[c] for k, x in v.items()}


def _table(law: dict, v: dict) -> np.ndarray:
    """Multilinear interpolation of one ``table`` law at the variables ``v`` (arrays (3,)), clamped."""
    values = np.asarray(law["values"], dtype=np.float64)
    out = np.empty(3)
    for c in range(3):
        vc = _channel(v, c)
        arr = values
        for ax in law["axes"]:
            xs = np.asarray(ax["values"], dtype=np.float64)
            x = float(np.clip(FEATURES[ax["feature"]].numpy(vc), xs[0], xs[-1]))
            if xs.size == 1:
                arr = arr[0]
                continue
            i = int(np.clip(np.searchsorted(xs, x, side="right") - 1, 0, xs.size - 2))
            t = (x - xs[i]) / (xs[i + 1] - xs[i])
            arr = (1.0 - t) * arr[i] + t * arr[i + 1]
        out[c] = float(arr)
    return out


def evaluate_law(law: dict, v: dict) -> np.ndarray:
    """One law (checked) at the variables ``v`` (each (3,), per channel): the target (3,)."""
    if law["form"] == "loglinear":
        x = np.stack([np.broadcast_to(FEATURES[f].numpy(v), (3,)) for f in law["features"]], axis=-1)
        return x @ np.asarray(law["coef"], dtype=np.float64)
    if law["form"] == "none":
        return np.zeros(3)
    return _table(law, v)


def evaluate_targets(laws: dict, v: dict) -> dict:
    """The :data:`TARGETS` (each (3,)) of one regime's checked ``targets`` at the variables
    ``v``; a ``derived`` law from :data:`DERIVED_EXPRESSION`."""
    out = {t: evaluate_law(laws[t], v) for t in TARGETS if laws[t]["form"] != "derived"}
    if laws["log_n0_over_white"]["form"] == "derived":
        eye = evaluate_law(laws[OPTIONAL_TARGETS[0]], v)
        depth = np.broadcast_to(np.asarray(v["eye_depth_mfp"], dtype=np.float64), (3,))
        out["log_n0_over_white"] = eye + depth * np.exp(out["log_delta_lambda"])
    return {t: out[t] for t in TARGETS}


@dataclass(frozen=True)
class LawParams:
    """What the laws give at one haze state (arrays are per channel, (3,))."""

    regime: str
    variables: dict  #: name -> (3,) (:data:`analysis.laws.features.VARIABLES`)
    targets: dict  #: name -> (3,) (:data:`TARGETS`)
    mfp_true_m: np.ndarray  #: lambda_c, the state's mean free path [m]
    mfp_m: np.ndarray  #: the paper's lambda per channel [m]
    delta_per_m: float  #: the paper's delta [1/m] (:data:`DELTA_RULE`)
    delta_channels_per_m: np.ndarray  #: each channel's law's delta [1/m]
    n0_over_white: np.ndarray  #: N0 / W [1]
    white: np.ndarray  #: W, the scene white [radiance]
    n0: np.ndarray  #: N0 = n0_over_white W [radiance]
    a: float  #: Weber-Fechner a [1]
    outside: dict = field(default_factory=dict)  #: variable -> {"values": [...], "domain": [lo, hi]} outside it
    no_law: dict = field(default_factory=dict)  #: target -> the study's note, for targets without a law (value 0)

    @property
    def in_domain(self) -> bool:
        return not self.outside

    def haze_params(self):
        """As :class:`analysis.model.HazeParams` fields (a dict for ``HazeParams.from_dict``)."""
        return {"mfp": self.mfp_m.tolist(), "delta": float(self.delta_per_m), "n0": self.n0.tolist(),
                "a": float(self.a)}


def outside_domain(domain: dict, v: dict) -> dict:
    """The variables of ``v`` (per channel) outside the regime's ``domain``:
    ``{variable: {"values": [r, g, b], "domain": [lo, hi]}}`` (empty: inside)."""
    out = {}
    for var, (lo, hi) in domain.items():
        x = np.broadcast_to(np.asarray(v[var], dtype=np.float64), (3,))
        slack = DOMAIN_SLACK * max(abs(lo), abs(hi), 1.0)
        if np.any(x < lo - slack) or np.any(x > hi + slack):
            out[var] = {"values": x.tolist(), "domain": [float(lo), float(hi)]}
    return out


def evaluate(doc: dict, state: dict) -> LawParams:
    """The laws ``doc`` (checked here) at the resolved haze ``state`` (scene parameters:
    ``h`` [m], ``mfp`` [m] per channel, ``albedo`` per channel, ``g``, ``sun_elevation``
    [deg], ``eye_z`` [m], optional ``angstrom``, ``sun_irradiance``, ``sky_radiance``).
    :class:`LawsError` for a bad document or a regime it lacks."""
    check_document(doc)
    r = regime_of(state)
    if r not in doc["regimes"]:
        raise LawsError("regimes", f"has no {r!r} regime (the state's eye is {'below' if r == 'inside' else 'above'} "
                                   f"the layer top); it has {', '.join(doc['regimes'])}")
    body = doc["regimes"][r]
    v = variables_of(state)
    targets = evaluate_targets(body["targets"], v)
    lam = np.broadcast_to(np.asarray(state["mfp"], dtype=np.float64), (3,)).copy()
    delta_c = np.exp(targets["log_delta_lambda"]) / lam
    white = scene_white(state)
    n0w = np.exp(targets["log_n0_over_white"])
    return LawParams(regime=r, variables={k: np.asarray(x, dtype=np.float64) for k, x in v.items()},
                     targets=targets, mfp_true_m=lam, mfp_m=np.exp(targets["log_mfp_ratio"]) * lam,
                     delta_per_m=float(np.mean(delta_c)), delta_channels_per_m=delta_c,
                     n0_over_white=n0w, white=white, n0=n0w * white, a=float(C.SIMULATOR_A),
                     outside=outside_domain(body["domain"], v),
                     no_law={t: str(body["targets"][t].get("note", "no law")) for t in TARGETS
                             if body["targets"][t]["form"] == "none"})


# --- expected error -----------------------------------------------------------------------


def _coordinates(domain: dict, v: dict) -> np.ndarray:
    """The variables of the domain mapped onto [0, 1] across it, (n_variables, 3)."""
    rows = []
    for var in sorted(domain):
        lo, hi = (float(x) for x in domain[var])
        x = np.broadcast_to(np.asarray(v[var], dtype=np.float64), (3,))
        if var in LOG_COORDINATES and lo > 0:
            x, lo, hi = np.log(np.maximum(x, 1e-300)), math.log(lo), math.log(hi)
        rows.append((x - lo) / (hi - lo) if hi > lo else np.zeros(3))
    return np.array(rows).reshape(len(rows), 3)


def state_variables(s: dict) -> dict:
    """A designed state's variables: its ``variables``, or computed from its ``state``."""
    if isinstance(s.get("variables"), dict) and s["variables"]:
        return {k: np.broadcast_to(np.asarray(x, dtype=np.float64), (3,)) for k, x in s["variables"].items()}
    return variables_of(s["state"])


def expected_error(doc: dict, regime: str, v: dict) -> dict:
    """The expected CIEDE2000 error of each method at the variables ``v`` of a state of
    ``regime``, from the regime's designed states (rule :data:`ERROR_RULE`)::

        {"rule": ..., "states": n, "nearest_distance": d, "nearest_state": {...} | None,
         "methods": {method: {"median": x, "p90": y}}}

    Methods with no error at any state are absent; no states: ``methods`` empty and
    ``nearest_distance`` None."""
    body = doc["regimes"][regime]
    domain = body["domain"]
    states = body.get("states", [])
    here = _coordinates(domain, v)
    dists = []
    for s in states:
        sv = state_variables(s)
        missing = [k for k in domain if k not in sv]
        if missing:
            raise LawsError(f"regimes.{regime}.states", f"a state lacks the domain's variable {missing[0]!r}")
        dists.append(float(np.sqrt(np.sum(np.mean((_coordinates(domain, sv) - here) ** 2, axis=1)))))
    out = {"rule": ERROR_RULE, "states": len(states), "nearest_distance": None, "nearest_state": None, "methods": {}}
    if not states:
        return out
    dists = np.array(dists)
    k = int(np.argmin(dists))
    out["nearest_distance"] = float(dists[k])
    out["nearest_state"] = states[k].get("state")
    methods = sorted({m for s in states for m, e in (s.get("error_de00") or {}).items() if e})
    for m in methods:
        res = {}
        for q in ("median", "p90"):
            have = [(d, float(s["error_de00"][m][q])) for d, s in zip(dists, states)
                    if (s.get("error_de00") or {}).get(m) and s["error_de00"][m].get(q) is not None
                    and math.isfinite(float(s["error_de00"][m][q]))]
            if not have:
                continue
            have.sort(key=lambda dv: dv[0])
            near = have[:ERROR_NEIGHBOURS]
            if near[0][0] == 0.0:
                res[q] = near[0][1]
                continue
            w = np.array([d ** -ERROR_POWER for d, _ in near])
            res[q] = float(np.dot(w, [x for _, x in near]) / w.sum())
        if res:
            out["methods"][m] = res
    return out
