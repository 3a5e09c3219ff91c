"""The three-link mechanism of the paper's Fig. 5: kinematic output over a solution.

Each element drives one joint through a '<'-shaped coupling link: closed (phase 0, at
rest e = 0) puts the joint's side link elbow down, open (phase 1, at its zero-force
rest e_1 = `rest_phase1`) elbow up. The coupling is modelled as a monotone map of the
element's elongation between those two rests, clipped beyond them:

    theta_i = down + (up - down) * clip(e_i / e_1,i, 0, 1)       (degrees)

It is kinematics over the simulated e_i(t), not dynamics: it adds nothing to the
solve. With two elements the joints are the two of the paper's three-link swimmer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._chain import Chain
from ._errors import ChainDiffError
from ._schedule import Schedule
from ._simulate import Simulation, default_duration, hold_time, simulate
from ._solver import Solver


@dataclass(frozen=True)
class ThreeLink:
    """Joint angles (degrees) of a closed (`down`) and an open (`up`) element."""

    down: float = -30.0
    up: float = 30.0

    def angles(self, chain: Chain, elongations: np.ndarray) -> np.ndarray:
        """Joint angles (degrees), shape `(T, N)`, from elongations `(T, N)` in mm."""
        open_rest = np.asarray(chain.elongations(chain.rest_state(phase1=[True] * chain.n)))
        if not np.all(np.isfinite(open_rest) & (open_rest > 0)):
            bad = [i + 1 for i in range(chain.n) if not (np.isfinite(open_rest[i]) and open_rest[i] > 0)]
            raise ChainDiffError(
                f"three-link mechanism: element(s) {bad} have no open rest at zero force, which the joint angle "
                "is measured against"
            )
        x = np.clip(np.asarray(elongations) / open_rest, 0.0, 1.0)
        return self.down + (self.up - self.down) * x


def cycle(chain: Chain, speed: float, solver: Solver = Solver(), samples: int = 2001) -> Simulation:
    """A complete cycle at constant |v| = `speed` (mm/s) from rest at e = 0: extend
    until every element is open (`default_duration`), contract back to zero length
    at the same speed, and hold there while the chain settles (`hold_time`)."""
    if not speed > 0:
        raise ChainDiffError(f"a cycle needs a positive speed |v| (mm/s), got {speed}")
    t_ext = default_duration(chain, speed)
    t_con = t_ext  # the extension ends at length speed * t_ext; the same time back to 0
    schedule = Schedule.from_list([(0.0, t_ext, speed), (t_ext, t_ext + t_con, -speed)])
    # then hold at zero length (`hold_time`), so that a snap under way when the motor
    # stops completes
    return simulate(chain, schedule, duration=2 * t_ext + hold_time(chain, t_ext), solver=solver, samples=samples)


__all__ = ["ThreeLink", "cycle"]
