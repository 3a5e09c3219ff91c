"""Errors raised by chaindiff.

Three tiers, as in diffrax: structural problems raise at construction (`ValueError`
subclasses below), value checks under `jit` use `eqx.error_if`, and solver outcomes
are result codes that the Python entry points turn into `SolverError` with a
readable message.
"""

import re


class ChainDiffError(Exception):
    """Base class of every error chaindiff raises on purpose."""


class InputError(ChainDiffError, ValueError):
    """An argument of a Python call is invalid: an element number, a rate, a bracket,
    a direction or a schedule (the Python API's counterpart of a bad command-line
    argument)."""


class LawError(ChainDiffError, ValueError):
    """A force law is malformed or not bistable."""


class SceneError(ChainDiffError, ValueError):
    """A scene file or scene value is invalid.

    `path` is the key path of the offending value, e.g. `chain.elements[1].f_max`:
    list positions count from 0, as in YAML and JSON paths, so the message also names
    the element by its number, counted from 1 (`chain.elements[1].f_max (element 2):
    must be a number`).
    """

    def __init__(self, path: str, message: str):
        self.path = path
        self.message = message
        where = path
        element = re.match(r"chain\.elements\[(\d+)\]", path)
        if element:
            where = f"{path} (element {int(element.group(1)) + 1})"
        super().__init__(f"{where}: {message}" if path else message)


class SolverError(ChainDiffError, RuntimeError):
    """An ODE solve or a root find did not succeed."""
