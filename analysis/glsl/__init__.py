"""GLSL export of the haze methods (library code: raises ValueError, imports no ``hazestudy``).

``export_shader(method, physics, params)`` returns a :class:`ShaderExport` whose
``library`` defines ``haze_pixel(...)`` (:data:`SIGNATURE`) for one scene; ``write(dir)``
saves it with its tables and a README. The GLSL sources are the ``.glsl`` files here:
``common.glsl`` (helpers), ``paper.glsl`` (exact, paper, simulator), ``profile.glsl``
(the extinction profile and ray segments of the corrected methods), ``table.glsl`` and
``twostream.glsl`` (the corrected methods), ``harness.glsl`` (an example full-screen
``main``).
"""

from .export import SIGNATURE, ShaderExport, export_shader, glsl_source
from .methods import EXPORTERS

__all__ = ["EXPORTERS", "SIGNATURE", "ShaderExport", "export_shader", "glsl_source"]
