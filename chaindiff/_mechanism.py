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
from ._drive import cycle
from ._errors import ChainDiffError
from ._simulate import Simulation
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

    def to_dict(self) -> dict:
        """JSON-ready: the `kind` and the closed and open `angles` (degrees)."""
        return {"kind": "three_link", "angles": [self.down, self.up]}


@dataclass(frozen=True)
class MechanismCycle:
    """A complete cycle (`cycle`) at |v| = `rate` (mm/s) and the mechanism's joint
    angles over it, `angles` `(T, N)` in degrees at the simulation's times."""

    rate: float
    simulation: Simulation
    angles: np.ndarray

    def transition_angles(self) -> np.ndarray:
        """The joint angles `(K, N)` (degrees) at the K completed snaps: the first
        saved time at or after each transition into a closed or open phase."""
        sim = self.simulation
        rows = [int(np.searchsorted(sim.times, tr.time)) for tr in sim.transitions if tr.after != "s"]
        return self.angles[rows]

    def to_dict(self) -> dict:
        """JSON-ready: `rate` (mm/s), `binary_states`, `duration` (s) and the
        `joint_angles_at_transitions` (K lists of N angles, degrees)."""
        return {
            "rate": self.rate,
            "binary_states": self.simulation.binary_states,
            "duration": float(self.simulation.times[-1]),
            "joint_angles_at_transitions": [[float(x) for x in row] for row in self.transition_angles()],
        }


def mechanism_cycle(
    chain: Chain, speed: float, mechanism: ThreeLink = ThreeLink(), solver: Solver = Solver()
) -> MechanismCycle:
    """A complete `cycle` at |v| = `speed` (mm/s) with `mechanism`'s joint angles."""
    sim = cycle(chain, speed, solver)
    return MechanismCycle(speed, sim, mechanism.angles(chain, sim.elongations))


@dataclass(frozen=True)
class CycleSummary:
    """What `chaindiff compare` reports of one chain: a complete cycle at one speed,
    the critical rates (|v|, mm/s) of its two default stages within the motor's
    range, and its stable states at rest over all lengths."""

    simulation: Simulation
    critical_rates: dict[str, list[float]]
    stable_states: list[str]

    def to_dict(self) -> dict:
        """JSON-ready: `states`, `binary_states`, `critical_rates` ("extend",
        "contract": lists in mm/s) and `stable_states`."""
        return {
            "states": self.simulation.states,
            "binary_states": self.simulation.binary_states,
            "critical_rates": self.critical_rates,
            "stable_states": self.stable_states,
        }


def cycle_summary(chain: Chain, speed: float, motor: tuple[float, float], solver: Solver = Solver()) -> CycleSummary:
    """A `CycleSummary` of `chain`: a complete `cycle` at |v| = `speed` (mm/s), the
    critical rates of extension from rest and contraction from 1...1 within `motor`
    (|v| range, mm/s), and `stable_states`."""
    from ._critical import critical_rates
    from ._equilibria import stable_states

    sim = cycle(chain, speed, solver)
    crit = {d: critical_rates(chain, d, rates=motor, solver=solver).critical_rates for d in ("extend", "contract")}
    return CycleSummary(sim, crit, stable_states(chain))


__all__ = ["CycleSummary", "MechanismCycle", "ThreeLink", "cycle", "cycle_summary", "mechanism_cycle"]
