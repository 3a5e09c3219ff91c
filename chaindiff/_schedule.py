"""The input: the extension rate v(t) = dL/dt as a piecewise-constant schedule.

Units: time in s, rate in mm/s (positive extends, negative contracts). Between and
after segments the rate is 0 (the driven end holds still).

A motor with finite acceleration: with `ramp` > 0 (s), every switch (and t = 0, from
rest) starts a linear ramp of that duration from the rate the motor has to the
segment's rate (acceleration = jump / ramp), so v(t) is continuous. A switch that
comes before the last ramp is done starts a new one from where that ramp got to.
`ramp` = 0 is the ideal motor that jumps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._errors import InputError

# The range of |v| (mm/s) a motor is assumed to drive when a scene does not say.
DEFAULT_MOTOR = (1.0, 100.0)

# How a plan hands one stage to the next: while the chain still moves, or at rest at
# zero force (`_rest`).
HANDOFFS = ("moving", "rest", "auto")  # auto: a plan's moving handoffs where they are proved, else rest ones


@dataclass(frozen=True)
class Segment:
    t_start: float
    t_end: float
    rate: float


@dataclass(frozen=True)
class Schedule:
    """Sorted, non-overlapping segments (t_start, t_end, rate) of constant rate."""

    segments: tuple[Segment, ...]
    ramp: float = 0.0

    def __post_init__(self):
        if not self.segments:
            raise InputError("a schedule needs at least one segment")
        if not (np.isfinite(self.ramp) and self.ramp >= 0):
            raise InputError("ramp must be a finite time >= 0 (s)")
        last = -np.inf
        for k, s in enumerate(self.segments):
            if not all(np.isfinite([s.t_start, s.t_end, s.rate])):
                raise InputError(f"segment {k}: t_start, t_end and rate must be finite numbers")
            if s.t_start < 0:
                raise InputError(f"segment {k}: t_start must be >= 0")
            if s.t_end <= s.t_start:
                raise InputError(f"segment {k}: t_end must be greater than t_start")
            if s.t_start < last:
                raise InputError(f"segment {k}: segments must be sorted and must not overlap")
            last = s.t_end

    def with_ramp(self, ramp: float) -> Schedule:
        return Schedule(self.segments, float(ramp))

    @classmethod
    def from_list(cls, rows: Sequence, ramp: float = 0.0) -> Schedule:
        """From `[(t_start, t_end, rate), ...]` or `[{"t_start":..., "t_end":..., "rate":...}]`."""
        segs = []
        for row in rows:
            if isinstance(row, dict):
                segs.append(Segment(float(row["t_start"]), float(row["t_end"]), float(row["rate"])))
            else:
                t0, t1, v = row
                segs.append(Segment(float(t0), float(t1), float(v)))
        return cls(tuple(segs), float(ramp))

    @classmethod
    def constant(cls, rate: float, duration: float) -> Schedule:
        """`rate` (mm/s, non-zero: 0 does not drive the chain; a hold is a segment of a
        longer schedule, `from_list`) from t = 0 for `duration` (s)."""
        if not float(rate) != 0:
            raise InputError(f"a constant rate must be non-zero (mm/s), got {rate}: v > 0 extends, v < 0 contracts")
        return cls((Segment(0.0, float(duration), float(rate)),))

    @property
    def end(self) -> float:
        return self.segments[-1].t_end

    def pieces(self, duration: float | None = None) -> list[Segment]:
        """Contiguous pieces from t = 0 to `duration` (default: the last t_end),
        with explicit zero-rate holds filling the gaps."""
        t_final = self.end if duration is None else float(duration)
        out, t = [], 0.0
        for s in self.segments:
            if s.t_start >= t_final:
                break
            if s.t_start > t:
                out.append(Segment(t, s.t_start, 0.0))
            out.append(Segment(s.t_start, min(s.t_end, t_final), s.rate))
            t = min(s.t_end, t_final)
        if t < t_final:
            out.append(Segment(t, t_final, 0.0))
        return out

    def ramps(self, duration: float | None = None) -> list[tuple[Segment, float]]:
        """`pieces` with the rate each starts its ramp from (the rate at the end of
        the piece before; 0 at t = 0). Without a ramp every piece starts at its own rate."""
        out, v = [], 0.0
        for piece in self.pieces(duration):
            v_from = v if self.ramp > 0 else piece.rate
            out.append((piece, v_from))
            x = min((piece.t_end - piece.t_start) / self.ramp, 1.0) if self.ramp > 0 else 1.0
            v = v_from + (piece.rate - v_from) * x
        return out

    def rate_at(self, t: np.ndarray) -> np.ndarray:
        """v(t) in mm/s at times `t` (right-continuous at switches without a ramp)."""
        t = np.asarray(t, dtype=float)
        if self.ramp == 0:
            v = np.zeros_like(t)
            for s in self.segments:
                v = np.where((t >= s.t_start) & (t < s.t_end), s.rate, v)
            return v
        v = np.zeros_like(t)
        for piece, v_from in self.ramps(max(self.end, float(np.max(t, initial=0.0)))):
            x = np.clip((t - piece.t_start) / self.ramp, 0.0, 1.0)
            v = np.where((t >= piece.t_start) & (t <= piece.t_end), v_from + (piece.rate - v_from) * x, v)
        return v

    def travel(self, duration: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Where the motor is: times `(K,)` (s) from 0 to `duration` (default the
        schedule's end) at which the rate changes or, while ramping, passes through
        zero, and the travel since t = 0 there, the integral of v(t) (mm). Between
        them the travel is monotone, so its extremes are among these points."""
        times, travel, x = [0.0], [0.0], 0.0
        for piece, v_from in self.ramps(duration):
            t0, t1, v1 = piece.t_start, piece.t_end, piece.rate
            if self.ramp > 0:  # linear from v_from over the ramp, then constant
                tr = min(t0 + self.ramp, t1)
                v_r = v_from + (v1 - v_from) * (tr - t0) / self.ramp
                if v_from * v_r < 0:  # the rate passes through zero: the travel turns
                    tz = t0 + (tr - t0) * v_from / (v_from - v_r)
                    x += 0.5 * v_from * (tz - t0)
                    times.append(tz), travel.append(x)
                    x += 0.5 * v_r * (tr - tz)
                else:
                    x += 0.5 * (v_from + v_r) * (tr - t0)
                times.append(tr), travel.append(x)
                t0 = tr
            x += v1 * (t1 - t0)
            times.append(t1), travel.append(x)
        return np.asarray(times), np.asarray(travel)

    def stroke(self, start: float = 0.0, duration: float | None = None) -> tuple[float, float]:
        """The motor travel the schedule needs, `(L_min, L_max)` (mm): the extremes of
        the chain's length from `start` (mm, its length at t = 0) to `duration`."""
        _, x = self.travel(duration)
        return float(start + x.min()), float(start + x.max())

    def to_list(self) -> list[dict]:
        return [{"t_start": s.t_start, "t_end": s.t_end, "rate": s.rate} for s in self.segments]
