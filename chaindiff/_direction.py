"""The direction a stage drives the chain: extension or contraction."""

from __future__ import annotations

import enum

from ._errors import InputError


class Direction(enum.IntEnum):
    """+1 extends the chain (the motor's rate v > 0), -1 contracts it (v < 0).

    An `int`, so it multiplies a speed and goes into traced programs as it is; `str()`
    gives the word scenes, commands and reports use ("extend", "contract")."""

    EXTEND = 1
    CONTRACT = -1

    @classmethod
    def of(cls, value: str | int) -> Direction:
        """The direction named by `value`: "extend" / "contract", or +1 / -1."""
        if isinstance(value, str):
            try:
                return cls[value.upper()]
            except KeyError:
                pass
        elif value in (1, -1):
            return cls(int(value))
        raise InputError(f"direction must be 'extend' or 'contract' (or +1 / -1), got {value!r}")

    @property
    def word(self) -> str:
        """ "extend" or "contract"."""
        return self.name.lower()

    def __str__(self) -> str:
        return self.word

    def __repr__(self) -> str:  # as it is written: `Direction.EXTEND` (a Target's repr evaluates)
        return f"Direction.{self.name}"

    @property
    def short(self) -> str:
        """ "ext" or "con" (labels of a design's losses)."""
        return self.word[:3]
