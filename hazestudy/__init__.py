"""hazestudy: a physically based ground-truth study of Renk's (2011) ground-haze model.

The application layer: it may import the libraries ``analysis/`` and ``plugins/``, never
the other way round. Its rooms (``infra``, ``scenes``, ``engines``, ``checks``, ``study``,
``stages``, ``benchmarks``, ``commands``) and what each may import are enforced by
``tests/test_layers.py``; docs/DESIGN.md lists the modules.
"""

__version__ = "0.1.0"
