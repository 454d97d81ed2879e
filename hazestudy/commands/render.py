"""``hazestudy render``: a reference render of a scene (EXR with mean, variance, metadata).

The command parses its arguments and calls an engine: the path tracer
(:func:`hazestudy.engines.pathtracer.render`), the discrete-ordinates solution
(:func:`hazestudy.engines.disort.render`) or the perturbation estimator
(:func:`hazestudy.engines.perturbation.render`: uniform grey haze with its noise, panels inside the layer).
The engines raise their own errors
(:class:`hazestudy.engines.errors.EngineError`, :class:`hazestudy.scenes.SceneError`);
this module turns them into one-line usage errors.
"""

from __future__ import annotations

from analysis import constants as C

from hazestudy.engines import disort as disort_render
from hazestudy.engines.errors import EngineError
from hazestudy.engines import pathtracer as R
from hazestudy.engines import perturbation as perturbation_render
from hazestudy.engines.pathtracer import MAX_PASSES, MAX_SPP, render
from hazestudy.infra import paths
from hazestudy.infra.argtypes import int_in, nonnegative_int, parse_sets, positive_int
from hazestudy.infra.errors import UsageError
from hazestudy.infra.mitsuba_env import RenderingUnavailableError
from hazestudy.infra.outpaths import check_output_file, check_replaceable
from hazestudy.scenes import INTEGRATORS, KINDS, STUDY_INTEGRATOR, SceneError, describe, resolve

#: Reference engines of ``--engine``: the path tracer, and the discrete-ordinates
#: solution of plane-parallel scenes (:mod:`hazestudy.engines.disort`), and the
#: perturbation estimator L0 + dL (:mod:`hazestudy.engines.perturbation`).
ENGINES = ("mitsuba", "disort", "perturbation")


def add_arguments(parser) -> None:
    parser.add_argument("scene", nargs="?", help=f"scene kind: {', '.join(KINDS)}")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                        help="scene parameter (repeatable); see --list")
    parser.add_argument("--spp", type=positive_int(MAX_SPP), default=C.SPP,
                        help=f"samples per pixel per pass, 1..{MAX_SPP} (default {C.SPP})")
    parser.add_argument("--passes", type=int_in(2, MAX_PASSES), default=C.PASSES,
                        help=f"independent passes, >= 2 for the variance (default {C.PASSES})")
    parser.add_argument("--seed", type=nonnegative_int(2**32 - 1), default=C.BASE_SEED,
                        help="base seed; pass k uses seed + k")
    parser.add_argument("--integrator", choices=INTEGRATORS, default=STUDY_INTEGRATOR,
                        help="path tracer (--engine mitsuba): haze (closed-form free paths, the default) or volpath "
                             "(Mitsuba's own); part of the digest, named in the EXR header")
    parser.add_argument("--threads", type=positive_int(C.MAX_RENDER_THREADS), default=C.RENDER_THREADS,
                        help=f"Dr.Jit threads of the render (part of its digest: the image depends on it; "
                             f"default {C.RENDER_THREADS})")
    parser.add_argument("--out", default=None, help="output .exr file or folder (default results/renders/)")
    parser.add_argument("--force", action="store_true", help="render even if a cached result exists")
    parser.add_argument("--list", action="store_true", help="list scene kinds and parameters, then exit")
    parser.add_argument("--engine", choices=ENGINES, default=ENGINES[0],
                        help="mitsuba: volumetric path tracing (default, any scene); disort: the noise-free "
                             "discrete-ordinates solution of plane-parallel scenes (no noise); perturbation: "
                             "L0 + dL, patchy haze without panels (docs/PHYSICS.md 15)")


def main(args) -> int:
    if args.list:
        print(describe())
        return 0
    if not args.scene:
        raise UsageError(f"a scene kind is required ({', '.join(KINDS)})")
    overrides = parse_sets(args.sets)
    try:
        spec = resolve(args.scene, overrides)
    except SceneError as exc:
        raise UsageError(str(exc)) from exc
    check_output_file(args.out, paths.renders_dir())
    if args.engine != "mitsuba" and args.integrator != STUDY_INTEGRATOR:
        raise UsageError(f"--integrator applies to the path tracer (--engine mitsuba), not to --engine {args.engine}")
    if args.out is not None and str(args.out).lower().endswith(".exr"):
        settings = (disort_render.render_settings() if args.engine == "disort" else
                    perturbation_render.render_settings(args.spp, args.passes, args.seed, args.threads)
                    if args.engine == "perturbation" else
                    R.render_settings(args.spp, args.passes, args.seed, args.threads, args.integrator))
        check_replaceable(args.out, spec.digest(settings), args.force)
    if args.engine == "disort":
        try:
            path = disort_render.render(spec, out=args.out, force=args.force)
        except (SceneError, EngineError) as exc:
            raise UsageError(str(exc)) from exc
        print(path)
        return 0

    engine = perturbation_render.render if args.engine == "perturbation" else render
    extra = {} if args.engine == "perturbation" else {"integrator": args.integrator}
    try:
        path = engine(spec, spp=args.spp, passes=args.passes, seed=args.seed, out=args.out, force=args.force,
                      threads=args.threads, **extra)
    except (EngineError, SceneError) as exc:
        raise UsageError(str(exc)) from None
    except RenderingUnavailableError as exc:
        raise UsageError(f"cannot render here: {exc}") from None
    print(path)
    return 0
