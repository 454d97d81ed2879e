"""``hazestudy params``: the paper's parameters for one haze state, from the laws.

Takes the haze state with the ``--set NAME=VALUE`` names of ``hazestudy render`` (the
haze's and the eye's: :func:`state_names`), evaluates the laws document (``--laws``,
default ``results/laws.json``, written by the study's laws stage) with
:func:`analysis.laws.evaluate.evaluate`, and prints per channel the paper's lambda,
delta and N0 / W, the expected CIEDE2000 error of the paper's method and of the
corrected ones at that state, and a warning when the state lies outside what was
calibrated. ``--json`` prints one JSON object instead (keys: :data:`JSON_KEYS`);
``--glsl OUT_DIR`` exports the laws as GLSL (:mod:`analysis.glsl.laws`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from analysis.damaged import DamagedFileError
from analysis.glsl.export import ExportConflict
from analysis.glsl.laws import SIGNATURE, export_laws
from analysis.jsonio import json_default, read_json
from analysis.laws.evaluate import DELTA_RULE, ERROR_RULE, LawsError, check_document, evaluate, expected_error

from hazestudy.infra import paths
from hazestudy.infra.argtypes import parse_sets
from hazestudy.infra.errors import UsageError
from hazestudy.infra.exportpaths import check_export_out
from hazestudy.scenes import KINDS, PARAMS, SceneError, resolve

#: The laws document's file name in the results folder.
LAWS_FILE = "laws.json"
#: What writes the laws document (named when it is missing).
MAKES_LAWS = "hazestudy run (its laws stage writes results/laws.json)"
#: Parameters of ``hazestudy render`` that describe the camera, the film or the targets,
#: not the haze state (refused: the laws do not depend on them).
NOT_STATE = ("view_elevation", "fov", "width", "height", "target_albedo", "target_distances", "target_rows",
             "target_columns", "probe_depths")
#: Keys of ``--json`` (stable; see :func:`report`).
JSON_KEYS = ("laws", "state", "regime", "variables", "targets", "params", "in_domain", "outside", "no_law",
             "warnings", "expected_error_de00")
#: Scene parameters that enter the laws' variables (:func:`analysis.laws.features.variables`),
#: only place the scene, or matter only with another setting that is compared (the profile's
#: shape with ``profile``, the noise's with ``noise_amplitude``): not compared with the
#: settings the laws were calibrated at.
_NOT_SETTINGS = ("h", "mfp", "albedo", "g", "sun_elevation", "eye_z", "angstrom", "visibility", "sun_azimuth",
                 "extent", "noise_seed", "noise_scale", "scale_height", "edge_width", "density_file", "density_period",
                 "density_filter")
#: How the text names the methods of the designed states' ``error_de00`` (others by their key).
METHOD_NAMES = {"paper_law_heldout": "paper, laws (held out)", "paper_law": "paper, laws (in sample)",
                "paper_fit": "paper, own fit", "table": "table", "twostream": "twostream"}


def state_names() -> list:
    """The ``--set`` names this command takes: the scene parameters of ``hazestudy render``
    (kind ``inside``) less the camera's, the film's and the targets' (:data:`NOT_STATE`)."""
    return [n for n in KINDS["inside"].params if n not in NOT_STATE]


def add_arguments(parser) -> None:
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                        help=f"haze state parameter, as for hazestudy render (repeatable): {', '.join(state_names())}")
    parser.add_argument("--laws", default=None, metavar="JSON",
                        help=f"laws document (default results/{LAWS_FILE}, written by {MAKES_LAWS.split(' (')[0]})")
    out = parser.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help=f"print one JSON object (keys: {', '.join(JSON_KEYS)})")
    out.add_argument("--glsl", default=None, metavar="OUT_DIR",
                     help="export the laws as GLSL (haze_laws.glsl, README.md) into a new or empty folder")


def main(args) -> int:
    path, doc = _laws(args.laws)
    if args.glsl is not None:
        if args.sets:
            raise UsageError("--glsl exports the laws for every haze state; --set is not used with it (drop one)")
        return _export(doc, path, args.glsl)
    spec = _state(parse_sets(args.sets))
    state = {k: v for k, v in spec.params.items() if k in state_names()}
    try:
        out = report(doc, state, str(path))
    except LawsError as exc:
        raise UsageError(f"--laws {path}: {exc}") from None
    if args.json:
        print(json.dumps(out, indent=1, sort_keys=True, default=json_default))
    else:
        print(text(out))
    return 0


def _laws(name) -> tuple:
    if name is not None and not str(name).strip():
        raise UsageError("--laws '': empty path; give a laws JSON file")
    path = Path(name) if name is not None else paths.results_dir() / LAWS_FILE
    if not path.is_file():
        problem = "is a folder, not a file" if path.is_dir() else "no such file"
        raise UsageError(f"--laws {path}: {problem}; the laws come from {MAKES_LAWS}")
    try:
        doc = read_json(path, "laws document")
        check_document(doc)
    except (DamagedFileError, LawsError) as exc:
        raise UsageError(f"--laws {path}: {exc}") from None
    return path, doc


def _state(sets: dict):
    """The resolved haze state: the scene kind ``inside`` (eye at or below the top) or
    ``above`` (eye above it), without targets; ``UsageError`` names a bad parameter."""
    allowed = state_names()
    for name in sets:
        if name not in allowed:
            why = "is not part of the haze state" if name in PARAMS else "unknown parameter"
            raise UsageError(f"--set {name}: {why}; hazestudy params takes: {', '.join(allowed)}")
    try:
        h = PARAMS["h"].parse(sets.get("h", PARAMS["h"].default))
        eye_z = PARAMS["eye_z"].parse(sets.get("eye_z", KINDS["inside"].defaults["eye_z"]))
        kind = "inside" if eye_z <= h else "above"
        return resolve(kind, {**sets, "eye_z": eye_z, "target_rows": 0})
    except SceneError as exc:
        raise UsageError(str(exc)) from None


def _settings_warnings(doc: dict, regime: str, state: dict) -> list:
    """Scene settings of ``state`` (not the laws' variables) other than those the laws were
    calibrated at: the one value every designed state of ``regime`` records, or, where no
    state records the setting, the scene's default (the design varies only what it records)."""
    states = [s["state"] for s in doc["regimes"][regime].get("states", []) if isinstance(s.get("state"), dict)]
    key_of = lambda v: json.dumps(v, sort_keys=True, default=json_default)  # noqa: E731
    lines = []
    if state.get("density_file"):  # a 3-D field: no designed state has one
        lines.append(f"density_file={state['density_file']}: the laws were calibrated on horizontally uniform "
                     "haze (no density field); the field's mean is not an input of the laws")
    for key in sorted(set(state) - set(_NOT_SETTINGS)):
        recorded = [s[key] for s in states if key in s]
        if states and len(recorded) == len(states):
            if len({key_of(v) for v in recorded}) > 1:
                continue  # the design varied it
            ref = recorded[0]
        elif not recorded and key in PARAMS and PARAMS[key].default is not None:
            ref = PARAMS[key].parse(PARAMS[key].default)
        else:
            continue
        if key_of(state[key]) != key_of(ref):
            lines.append(f"{key}={_show(state[key])}: the laws were calibrated at {key}={_show(ref)}")
    return lines


def _show(v) -> str:
    if isinstance(v, (list, tuple)):
        return ",".join(f"{x:g}" for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def report(doc: dict, state: dict, source: str) -> dict:
    """The ``--json`` object (:data:`JSON_KEYS`) of the laws ``doc`` at the resolved ``state``:

    * ``laws``: the document's path; ``state``: the resolved scene parameters; ``regime``;
    * ``variables``, ``targets``: name -> [r, g, b] (the laws' dimensionless inputs and outputs);
    * ``params``: ``mfp_m`` [r, g, b] [m], ``delta_per_m`` [1/m], ``delta_channels_per_m``
      [r, g, b], ``n0_over_white`` [r, g, b], ``white`` W and ``n0`` [r, g, b] [radiance],
      ``a``, ``mfp_true_m`` [r, g, b] [m], ``delta_rule``, and ``haze_params``: the model's
      parameters as :meth:`analysis.model.HazeParams.as_dict` writes them (``mfp``, ``delta``,
      ``n0``, ``a``);
    * ``no_law``: the targets the laws give no law for (their physical value is used);
    * ``in_domain``: every variable inside the regime's calibrated domain; ``outside``: variable ->
      {values, domain} of those that are not; ``warnings``: one line each for those and for scene
      settings that differ from what every calibrated state shared (e.g. the profile);
    * ``expected_error_de00``: :func:`analysis.laws.evaluate.expected_error`'s object.
    """
    lp = evaluate(doc, state)
    warnings = [f"{var} = {_show(o['values'])} lies outside the calibrated range "
                f"[{o['domain'][0]:g}, {o['domain'][1]:g}] of the {lp.regime!r} laws" for var, o in lp.outside.items()]
    warnings += [f"{t}: the laws have no law for it here ({note}); its physical value is used"
                 for t, note in lp.no_law.items()]
    warnings += _settings_warnings(doc, lp.regime, state)
    return {
        "laws": source,
        "state": state,
        "regime": lp.regime,
        "variables": {k: v.tolist() for k, v in lp.variables.items()},
        "targets": {k: v.tolist() for k, v in lp.targets.items()},
        "params": {"mfp_m": lp.mfp_m.tolist(), "delta_per_m": lp.delta_per_m,
                   "delta_channels_per_m": lp.delta_channels_per_m.tolist(), "n0_over_white": lp.n0_over_white.tolist(),
                   "white": lp.white.tolist(), "n0": lp.n0.tolist(), "a": lp.a, "mfp_true_m": lp.mfp_true_m.tolist(),
                   "delta_rule": DELTA_RULE, "haze_params": lp.haze_params()},
        "in_domain": lp.in_domain,
        "outside": lp.outside,
        "no_law": sorted(lp.no_law),
        "warnings": warnings,
        "expected_error_de00": expected_error(doc, lp.regime, lp.variables),
    }


def text(out: dict) -> str:
    """The human-readable report of :func:`report`'s object."""
    p = out["params"]
    rgb = lambda v, f="{:.4g}": "  ".join(f.format(x) for x in v)  # noqa: E731
    lines = [f"laws: {out['laws']}  regime: {out['regime']}",
             "paper's parameters (channels r g b):",
             f"  lambda [m]     {rgb(p['mfp_m'])}   (true mean free path {rgb(p['mfp_true_m'])})",
             f"  delta [1/m]    {p['delta_per_m']:.4g}   (per channel {rgb(p['delta_channels_per_m'])}; "
             f"{p['delta_rule']})",
             f"  N0 / W         {rgb(p['n0_over_white'])}   (N0 {rgb(p['n0'])}, W {rgb(p['white'])})",
             f"  a              {p['a']:g}   (display preference, not a law)"]
    e = out["expected_error_de00"]
    if e["methods"]:
        lines.append(f"expected CIEDE2000 error at this state (from {e['states']} calibrated states; nearest at "
                     f"distance {e['nearest_distance']:.3g}):")
        order = [m for m in METHOD_NAMES if m in e["methods"]] + sorted(set(e["methods"]) - set(METHOD_NAMES))
        lines += [f"  {METHOD_NAMES.get(m, m):<24} median {e['methods'][m].get('median', float('nan')):.3g}  "
                  f"p90 {e['methods'][m].get('p90', float('nan')):.3g}" for m in order]
    else:
        lines.append("expected error: the laws document has no calibrated states with errors for this regime")
    for w in out["warnings"]:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _export(doc: dict, path: Path, out_dir: str) -> int:
    out = check_export_out(out_dir, "--glsl")
    try:
        files = export_laws(doc, str(path)).write(out)
    except ExportConflict as exc:
        raise UsageError(f"--glsl {exc}") from None
    for f in files:
        print(f)
    print(f"entry point: {SIGNATURE}", file=sys.stderr)
    return 0


__all__ = ["ERROR_RULE", "JSON_KEYS", "add_arguments", "main", "report", "state_names", "text"]
