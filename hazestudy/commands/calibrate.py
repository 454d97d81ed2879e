"""``hazestudy calibrate``: fit lambda, delta, N0, a to renders on disk (:mod:`analysis.calibration`)."""

from __future__ import annotations

import sys
from pathlib import Path

from analysis import constants as C
from analysis.calibration import (
    CalibrationInputError,
    MissingRenderError,
    calibrate,
    load_dataset,
    settings as S,
    write_calibration,
)
from analysis.exr import read_meta
from hazestudy.engines.geometry import compute_geometry, with_box_cut
from analysis.model import METHODS

from hazestudy.infra import paths
from hazestudy.infra.argtypes import nonnegative_int, positive_int
from hazestudy.infra.errors import UsageError
from hazestudy.infra.outpaths import check_output_folder
from hazestudy.scenes import resolve

#: Largest accepted seed (numpy's generators take 32-bit seeds here) [1].
MAX_SEED = 2**32 - 1
#: Largest accepted number of production steps [steps].
MAX_STEPS = 10**7


def add_arguments(parser):
    parser.add_argument("--scenes", nargs="+", metavar="KEY=FILE[,FILE...]",
                        help="renders to calibrate, one key per scene (default: every render in "
                             "results/renders, keyed by file stem)")
    parser.add_argument("--method", default="paper", help="model method (analysis.model.METHODS)")
    parser.add_argument("--seed", type=nonnegative_int(MAX_SEED), default=C.BASE_SEED,
                        help="seed of subsampling and emcee")
    parser.add_argument("--max-pixels", type=nonnegative_int(), default=S.CAL_MAX_PIXELS,
                        help="pixels per scene (0: all)")
    parser.add_argument("--max-steps", type=positive_int(MAX_STEPS), default=S.CAL_MAX_STEPS,
                        help="most production steps")
    parser.add_argument("--no-joint", action="store_true", help="skip the joint fit")
    parser.add_argument("--no-plots", action="store_true", help="skip corner plots")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--out", default=None, help="results folder (default: results/)")


def _geometry_for(meta: dict, out, path):
    """The geometry of the scene a render's header names (a damaged cache entry recomputed)."""
    if meta.get("kind") == "model":
        raise CalibrationInputError(f"{path}: a model image (hazestudy model), not a render; give a render",
                                    path=str(path))
    if "scene" not in meta:
        raise CalibrationInputError(f"{path}: not a hazestudy render (its header names no scene)", path=str(path))
    spec = resolve(meta["scene"], meta.get("params", {}))
    geom, _ = with_box_cut(spec, compute_geometry(spec, cache_dir=paths.cache_dir(out)),
                           path_traced=meta.get("engine") != "disort")
    return geom


def main(args) -> int:
    if args.method not in METHODS:
        raise UsageError(f"--method must be one of {sorted(METHODS)}, not {args.method!r}")
    check_output_folder(args.out if args.out is not None else paths.results_dir(), "--out")
    groups: dict[str, list[str]] = {}
    if args.scenes:
        for item in args.scenes:
            key, sep, files = item.partition("=")
            names = files.split(",")
            if not sep or not key.strip() or not files or not all(n.strip() for n in names):
                raise UsageError(f"--scenes wants KEY=FILE[,FILE...] (a key and no empty file name), not {item!r}")
            if key in groups:
                raise UsageError(f"--scenes: the key {key!r} is given twice; give it once with all its files "
                                 f"({key}=A.exr,B.exr)")
            if key == "joint":
                raise UsageError("--scenes: 'joint' is the name of the fit of all scenes at once; choose another key")
            groups[key] = names
    else:
        for f in sorted(paths.renders_dir(args.out).glob("*.exr")):
            groups.setdefault(f.stem, []).append(str(f))
        if not groups:
            raise UsageError(f"no renders in {paths.renders_dir(args.out)}; render first or pass --scenes")

    def say(msg):
        print(msg, file=sys.stderr, flush=True)

    try:
        datasets = []
        for key, files in groups.items():
            missing = [f for f in files if not Path(f).is_file()]
            if missing:
                raise MissingRenderError(f"{key}: missing renders {missing}", key=key, missing=missing)
            meta = read_meta(files[0])
            geo = None if meta.get("scene") == "probe" else _geometry_for(meta, args.out, files[0])
            datasets.append(load_dataset(key, files, geometry=geo))
        result = calibrate(datasets, method=args.method, seed=args.seed, joint=not args.no_joint,
                           progress=None if args.quiet else say, max_pixels=args.max_pixels,
                           max_steps=args.max_steps,
                           figures_dir=None if args.no_plots else paths.results_dir(args.out) / "calibration")
    except CalibrationInputError as exc:
        raise UsageError(str(exc)) from exc
    path = write_calibration(result, paths.calibration_file(args.out))
    for key, res in list(result["scenes"].items()) + [("joint", result["joint"])]:
        if not res or "params" not in res:
            continue
        p = res["params"]
        say(f"{key}: delta {p['delta']['median']:.4g} [{p['delta']['p16']:.3g}, {p['delta']['p84']:.3g}] 1/m, "
            f"a {p['a']['median']:.3g}, converged {res['convergence']['converged']}, "
            f"{res['wall_time_s']:.1f} s")
    print(path)
    return 0
