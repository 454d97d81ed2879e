"""hazestudy: a physically based ground-truth study of Renk's (2011) ground-haze model.

The application layer (docs/DESIGN.md): it may import the libraries ``analysis/`` (the
model, solvers, calibration, metrics, figures) and ``plugins/`` (Mitsuba plugins), never
the other way round (``tests/test_layers.py``).

- :mod:`hazestudy.cli`         the ``hazestudy`` command (thin: parses, calls functions);
  :mod:`hazestudy.errors` its error type.
- :mod:`hazestudy.llvm`, :mod:`hazestudy.mitsuba_env`  libLLVM >= 16 and Mitsuba's variant.
- :mod:`hazestudy.scenes`      scene kinds, parameters, cameras, targets, the probe.
- :mod:`hazestudy.render`, :mod:`hazestudy.disort_render`  the two reference engines.
- :mod:`hazestudy.study`       a preset as a plan of jobs; :mod:`hazestudy.pipeline` runs
  :data:`hazestudy.stages.STAGES` over it, ending in the report.
- :mod:`hazestudy.paths`       the only module that knows where files live.
"""

__version__ = "0.1.0"
