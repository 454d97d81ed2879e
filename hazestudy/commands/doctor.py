"""``hazestudy doctor``: report what rendering needs and whether it works here."""

from __future__ import annotations

import os
import platform
import sys

from hazestudy.infra import llvm
from hazestudy.infra.mitsuba_env import VARIANT, RenderingUnavailableError, mitsuba


def add_arguments(parser) -> None:
    parser.add_argument("--no-render", action="store_true", help="skip the tiny test render")


def report(test_render: bool = True) -> tuple[list[tuple[str, str]], bool]:
    """Return ``[(label, value)]`` and whether rendering can work."""
    rows = [
        ("python", f"{sys.version.split()[0]} ({sys.executable})"),
        ("platform", platform.platform()),
        ("cores", str(os.cpu_count())),
    ]
    ok = True
    try:
        choice = llvm.find_libllvm()
        rows.append(("libLLVM", f"{choice.path} (version {choice.major} read from the library, from {choice.source})"))
    except llvm.LLVMNotFoundError as exc:
        rows.append(("libLLVM", f"MISSING: {exc}"))
        return rows, False
    try:
        mi = mitsuba()
        import drjit as dr

        rows += [
            ("mitsuba", mi.__version__),
            ("drjit", dr.__version__),
            ("variant", VARIANT),
        ]
    except RenderingUnavailableError as exc:
        rows.append(("mitsuba", f"UNAVAILABLE: {exc}"))
        return rows, False
    if test_render:
        try:
            scene = mi.load_dict(
                {
                    "type": "scene",
                    "integrator": {"type": "volpath", "max_depth": 8},
                    "sensor": {
                        "type": "perspective",
                        "film": {"type": "hdrfilm", "width": 4, "height": 4},
                        "sampler": {"type": "independent", "sample_count": 4},
                    },
                    "medium_box": {
                        "type": "cube",
                        "bsdf": {"type": "null"},
                        "interior": {"type": "homogeneous", "sigma_t": 1.0, "albedo": 0.9},
                        "to_world": mi.ScalarTransform4f().translate([0, 0, 5]),
                    },
                    "sky": {"type": "constant", "radiance": 1.0},
                }
            )
            value = float(mi.render(scene, seed=0).numpy().mean())
            rows.append(("test render", f"ok (mean {value:.3f})"))
        except Exception as exc:  # noqa: BLE001 - anything here means "cannot render"
            rows.append(("test render", f"FAILED: {exc}"))
            ok = False
    return rows, ok


def main(args) -> int:
    rows, ok = report(test_render=not args.no_render)
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    print("rendering: " + ("OK" if ok else "NOT POSSIBLE (see above)"))
    return 0 if ok else 1
