"""A motor with finite acceleration: the ramped rate profile, the chain's response
to it against the exact solution of a linear chain, the ideal motor as its
zero-ramp limit, and plans that account for it and still replay."""

import numpy as np
import pytest
from scipy.linalg import expm

import chaindiff as cd

K = np.array([0.16, 0.2, 0.25])  # phase-0 slopes (N/mm), eps_max = 2 mm
C = np.array([0.015, 0.02])  # N s/mm
V, RAMP, T = 4.0, 0.1, 0.25


def test_ramped_rate_profile():
    s = cd.Schedule.from_list([(0.0, 1.0, 10.0), (1.0, 1.05, -20.0), (1.05, 2.0, 5.0)], ramp=0.2)
    t = np.array([0.0, 0.1, 0.2, 0.5, 1.0, 1.05, 1.1, 1.25, 2.0])
    # 0 -> 10 over 0.2 s; 10 -> -20 interrupted after 0.05 s at 10 - 30/4 = 2.5;
    # 2.5 -> 5 over 0.2 s from t = 1.05
    want = [0.0, 5.0, 10.0, 10.0, 10.0, 2.5, 2.5 + 2.5 * 0.25, 5.0, 5.0]
    np.testing.assert_allclose(s.rate_at(t), want, atol=1e-12)
    assert cd.Schedule.from_list([(0.0, 1.0, 10.0)]).rate_at(np.array([0.0]))[0] == 10.0  # the ideal motor jumps
    with pytest.raises(ValueError, match="ramp"):
        cd.Schedule.from_list([(0.0, 1.0, 10.0)], ramp=-1.0)


def exact_elongations(times):
    """Nodes x_0 = 0, x_1, x_2, x_3 = L(t) with L'' = V / RAMP during the ramp, L' = V
    after; inner nodes c_j x_j' = f_j - f_j-1 with linear f = k e. Exact by the matrix
    exponential of the augmented system [x_1, x_2, L, L', 1]."""
    d = np.zeros((3, 4))
    for i in range(3):
        d[i, i], d[i, i + 1] = -1.0, 1.0
    stiff = -d.T @ np.diag(K) @ d

    def system(accel):
        a = np.zeros((5, 5))
        a[0:2, 0:3] = stiff[1:3, 1:4] / C[:, None]
        a[2, 3] = 1.0
        a[3, 4] = accel
        return a

    s0 = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    s_ramp_end = expm(system(V / RAMP) * RAMP) @ s0
    out = []
    for t in times:
        s = expm(system(V / RAMP) * t) @ s0 if t <= RAMP else expm(system(0.0) * (t - RAMP)) @ s_ramp_end
        out.append(np.concatenate([[0.0], s[:3]]) @ d.T)
    return np.asarray(out)


def linear_chain():
    return cd.Chain([cd.Trilinear(2.0, 2.0 * k, 6.0, -0.3) for k in K], C)


def test_the_response_to_a_ramp_matches_the_exact_linear_solution():
    schedule = cd.Schedule.constant(V, T).with_ramp(RAMP)
    sim = cd.simulate(linear_chain(), schedule, solver=cd.Solver(rtol=1e-12, atol=1e-14), samples=11)
    assert not sim.transitions and sim.elongations.max() < 2.0
    want = exact_elongations(sim.times)
    np.testing.assert_allclose(sim.elongations, want, atol=1e-9 * np.abs(want).max())


def test_a_vanishing_ramp_is_the_ideal_motor():
    chain, jump = linear_chain(), cd.Schedule.constant(V, T)
    ideal = cd.simulate(chain, jump, samples=11).elongations
    ramps = (1e-2, 1e-3)
    gaps = [np.abs(cd.simulate(chain, jump.with_ramp(r), samples=11).elongations - ideal).max() for r in ramps]
    # After the ramp the total length lags the ideal one by exactly V r / 2; no element
    # lags by more, and the difference shrinks linearly with r.
    assert all(g <= 0.5 * V * r * (1 + 1e-6) for g, r in zip(gaps, ramps))
    assert gaps[1] < 0.15 * gaps[0]


def test_plans_with_a_ramping_motor_replay(trilinear_pair):
    plan = cd.plan_cycle(trilinear_pair, (2, 1), (2, 1), motor=(1.0, 100.0), ramp=0.05)
    assert plan.verified and plan.schedule.ramp == 0.05
    assert plan.states == ["00", "01", "11", "10", "00"]
    rates = plan.replay.rates
    # the replay's rate is continuous: between output samples it changes by at most
    # (largest jump) / ramp * dt
    dt = np.diff(plan.replay.times)
    jump = np.max(np.abs(np.diff([0.0] + [s.rate for s in plan.stages])))
    assert np.all(np.abs(np.diff(rates)) <= jump / 0.05 * dt + 1e-9)
