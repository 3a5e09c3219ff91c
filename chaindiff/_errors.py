"""Errors raised by chaindiff.

Three tiers, as in diffrax: structural problems raise at construction (`ValueError`
subclasses below), value checks under `jit` use `eqx.error_if`, and solver outcomes
are result codes that the Python entry points turn into `SolverError` with a
readable message.
"""


class ChainDiffError(Exception):
    """Base class of every error chaindiff raises on purpose."""


class LawError(ChainDiffError, ValueError):
    """A force law is malformed or not bistable."""


class SceneError(ChainDiffError, ValueError):
    """A scene file or scene value is invalid.

    `path` is the key path of the offending value, e.g. `chain.elements[1].f_max`.
    """

    def __init__(self, path: str, message: str):
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


class SolverError(ChainDiffError, RuntimeError):
    """An ODE solve or a root find did not succeed."""
