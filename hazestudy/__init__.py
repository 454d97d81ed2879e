"""hazestudy: a physically based ground-truth study of Renk's (2011) ground-haze model.

Layout (only :mod:`hazestudy.paths` knows where files live):

- :mod:`hazestudy.llvm`      finds a libLLVM >= 16 for Dr.Jit's LLVM backend.
- :mod:`hazestudy.mitsuba_env` imports Mitsuba with the right variant and LLVM.
- :mod:`analysis.constants` every default, a named constant with its unit.
- :mod:`hazestudy.cli`       the ``hazestudy`` command (thin: parses, calls functions).
- ``plugins/``   Mitsuba plugins written in Python (the haze medium).
- ``analysis/``  the paper's model, calibration, metrics and the report.
"""

__version__ = "0.1.0"
