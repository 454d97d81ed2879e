"""The engines' error type: a request an engine cannot honour (settings out of range).

Engines are libraries: they raise :class:`EngineError` (a ``ValueError``) or the scene
layer's :class:`hazestudy.scenes.SceneError`, never the command line's ``UsageError``; a
command turns either into one line and exit status 2.
"""


class EngineError(ValueError):
    """Settings an engine refuses (spp, passes, seed out of range, an unsupported scene)."""
