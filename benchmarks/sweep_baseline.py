"""Sweep throughput against a hand-written kernel: a numba Dormand-Prince 5(4) loop with
a terminal event, on the baseline problem of issue 13, in the same run as chaindiff.

The problem: 16 elements with cubic laws F_i(e) = k_i (e - 1.5 e^2 + 0.5 e^3) (N, e in
mm), k_i = 1 + 0.2 (i - 1) / 15 N/mm, so every eps_max = 1 - 1/sqrt(3) mm; node
damping c = 0.015 N s/mm; extension from e = 0 at 1000 rates evenly spaced in 20-32
mm/s; the stage ends at the first eps_max crossing. The kernel runs at rtol 1e-6,
atol 1e-9 (mm), with the DP5 step control and dense output of Hairer's DOPRI5 (scipy's
RK45 has the same), and locates the crossing on the dense output by bisection.

chaindiff runs at the tolerance that gives no larger crossing-time error than the
kernel (against a tight chaindiff solve, checked against the kernel at rtol 1e-12):
in this process (one XLA device) and in `Workers` (one process per core). The kernel
runs serial (one numba thread) and threaded (one thread per core, a prange over rates).
Every time is the best of 15 calls, after a warm-up call that compiles; the four are
timed in interleaved rounds, and the table gives each against the threaded kernel as
the ratio of the bests and as the median of the ratios within a round.

    pip install -e '.[bench]'
    python benchmarks/sweep_baseline.py

Writes benchmarks/out/sweep_baseline.csv and sweep_baseline.md.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numba  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit, prange  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _tables import write_tables  # noqa: E402

import chaindiff as cd  # noqa: E402

N, C, RATES = 16, 0.015, np.linspace(20.0, 32.0, 1000)
K = 1.0 + 0.2 * np.arange(N) / 15
EPS_MAX = 1.0 - 1.0 / np.sqrt(3.0)
RTOL, ATOL = 1e-6, 1e-9

# Dormand-Prince 5(4) (the field is autonomous: no nodes needed): the stages (the last
# row holds the 5th-order weights, FSAL), the error weights (5th minus 4th order) and
# the 4th-order dense output (Shampine's; scipy's RK45 P matrix).
_A = np.zeros((7, 6))
_A[1, :1] = [1 / 5]
_A[2, :2] = [3 / 40, 9 / 40]
_A[3, :3] = [44 / 45, -56 / 15, 32 / 9]
_A[4, :4] = [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729]
_A[5, :5] = [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]
_A[6, :6] = [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]
_E = np.array([71 / 57600, 0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
_P = np.array(
    [
        [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0, 0, 0, 0],
        [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
        [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
        [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
        [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ]
)


@njit(cache=True, fastmath=False)
def _rhs(e, v, k, c, out):
    """de/dt of the bare chain: node velocities (F_{i+1} - F_i) / c inside, v at the end."""
    n = e.size
    below = 0.0  # velocity of the node below element i
    f_prev = k[0] * e[0] * (1.0 + e[0] * (-1.5 + 0.5 * e[0]))
    for i in range(n):
        if i < n - 1:
            f_next = k[i + 1] * e[i + 1] * (1.0 + e[i + 1] * (-1.5 + 0.5 * e[i + 1]))
            above = (f_next - f_prev) / c
        else:
            f_next = 0.0
            above = v
        out[i] = above - below
        below = above
        f_prev = f_next


@njit(cache=True)
def _stage(v, k, c, eps_max, rtol, atol, A, E, P):
    """(winner, crossing time, steps) of one extension stage from rest at rate v."""
    n = k.size
    y = np.zeros(n)
    ks = np.zeros((7, n))
    tmp = np.zeros(n)
    y_new = np.zeros(n)
    _rhs(y, v, k, c, ks[0])
    # Hairer's initial step guess
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol + rtol * abs(y[i])
        d0 += (y[i] / sc) ** 2
        d1 += (ks[0, i] / sc) ** 2
    d0, d1 = np.sqrt(d0 / n), np.sqrt(d1 / n)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    for i in range(n):
        tmp[i] = y[i] + h0 * ks[0, i]
    _rhs(tmp, v, k, c, ks[1])
    d2 = 0.0
    for i in range(n):
        d2 += ((ks[1, i] - ks[0, i]) / (atol + rtol * abs(y[i]))) ** 2
    d2 = np.sqrt(d2 / n) / h0
    h1 = max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** 0.2
    h = min(100 * h0, h1)
    t = 0.0
    steps = 0
    while steps < 1_000_000:
        for s in range(1, 7):
            for i in range(n):
                acc = y[i]
                for j in range(s):
                    acc += h * A[s, j] * ks[j, i]
                tmp[i] = acc
            _rhs(tmp, v, k, c, ks[s])
        # ks[6] is f(y_new) (FSAL): tmp holds y_new = y + h sum B_j k_j
        err = 0.0
        for i in range(n):
            y_new[i] = tmp[i]
            d = 0.0
            for j in range(7):
                d += E[j] * ks[j, i]
            sc = atol + rtol * max(abs(y[i]), abs(y_new[i]))
            err += (h * d / sc) ** 2
        err = np.sqrt(err / n)
        steps += 1
        if err <= 1.0:
            crossed = False
            for i in range(n):
                if y_new[i] >= eps_max[i]:
                    crossed = True
            if crossed:
                # the earliest crossing on the dense output, by bisection in theta
                best_theta, winner = 2.0, -1
                for i in range(n):
                    if y_new[i] < eps_max[i]:
                        continue
                    q = np.zeros(4)
                    for m in range(4):
                        for j in range(7):
                            q[m] += ks[j, i] * P[j, m]
                    lo, hi = 0.0, 1.0
                    for _ in range(60):
                        mid = 0.5 * (lo + hi)
                        val = y[i] + h * mid * (q[0] + mid * (q[1] + mid * (q[2] + mid * q[3])))
                        if val >= eps_max[i]:
                            hi = mid
                        else:
                            lo = mid
                    if hi < best_theta:
                        best_theta, winner = hi, i
                return winner, t + best_theta * h, steps
            t += h
            for i in range(n):
                y[i] = y_new[i]
                ks[0, i] = ks[6, i]
            factor = 10.0 if err == 0.0 else min(10.0, 0.9 * err**-0.2)
        else:
            factor = max(0.2, 0.9 * err**-0.2)
        h *= factor
    return -1, np.nan, steps


@njit(cache=True, parallel=True)
def sweep_kernel(rates, k, c, eps_max, rtol, atol, A, E, P):
    """Winner (0-based), crossing time (s) and steps of every rate (mm/s, `(m,)`)."""
    m = rates.size
    winner = np.empty(m, np.int64)
    time_ = np.empty(m)
    steps = np.empty(m, np.int64)
    for r in prange(m):
        w, t, s = _stage(rates[r], k, c, eps_max, rtol, atol, A, E, P)
        winner[r], time_[r], steps[r] = w, t, s
    return winner, time_, steps


def kernel(rates, rtol=RTOL, atol=ATOL):
    return sweep_kernel(rates, K, C, np.full(N, EPS_MAX), rtol, atol, _A, _E, _P)


# Rounds of the four timings, interleaved: on a shared (virtual) machine whose cores
# are taken away in bursts (steal time), timings run one method after another would
# each catch a different burst.
ROUNDS = 15


def cpu_ticks() -> tuple[int, int]:
    """(steal, all) ticks of every core since boot, from /proc/stat ((0, 0) elsewhere):
    steal is the time the hypervisor ran something else while this machine wanted to run."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields)


def interleaved(fns: dict, rounds: int) -> dict:
    """Seconds of every call of each of `fns`, called in turn, `rounds` times."""
    times = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return times


def main():
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    chain = cd.Chain([cd.Polynomial([0.0, k, -1.5 * k, 0.5 * k]) for k in K], C)
    assert np.allclose(chain.extrema().eps_max, EPS_MAX, rtol=1e-12)

    # The reference: a tight chaindiff solve, checked against the kernel at rtol 1e-12.
    tight = cd.sweep(chain, RATES, solver=cd.Solver(name="tsit5", rtol=1e-13, atol=1e-15), progress=False)
    w_tight, t_tight, _ = kernel(RATES, 1e-12, 1e-15)
    agree = float(np.max(np.abs(t_tight / tight.time - 1)))
    assert agree < 1e-9 and np.array_equal(w_tight + 1, tight.element), agree

    winner, t_kernel, steps = kernel(RATES)
    err_kernel = float(np.max(np.abs(t_kernel / tight.time - 1)))

    # chaindiff at the loosest tolerance no less accurate than the kernel (from 1e-4 down:
    # chaindiff's Tsit5 at the kernel's rtol is about 7 times more accurate than it)
    for rtol in (1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7, 3e-8, 1e-8, 3e-9, 1e-9, 3e-10, 1e-10):
        solver = cd.Solver(rtol=rtol, atol=rtol * 1e-3)
        result = cd.sweep(chain, RATES, solver=solver, progress=False)
        err_cd = float(np.max(np.abs(result.time / tight.time - 1)))
        if err_cd <= err_kernel:
            break
    assert result.ok.all() and np.array_equal(result.element, winner + 1)

    def on_threads(threads):
        def call():
            numba.set_num_threads(threads)
            kernel(RATES)

        return call

    with cd.Workers() as workers:
        cd.sweep(chain, RATES, solver=solver, progress=False, workers=workers)  # compiles in each worker
        count = workers.count
        steal0, all0 = cpu_ticks()
        times = interleaved(
            {
                "serial": on_threads(1),
                "threaded": on_threads(cores),
                "in_process": lambda: cd.sweep(chain, RATES, solver=solver, progress=False),
                "pooled": lambda: cd.sweep(chain, RATES, solver=solver, progress=False, workers=workers),
            },
            ROUNDS,
        )
        steal1, all1 = cpu_ticks()
    steal = (steal1 - steal0) / max(all1 - all0, 1)
    numba.set_num_threads(cores)
    serial, threaded, in_process, pooled = (min(times[k]) for k in ("serial", "threaded", "in_process", "pooled"))
    # the ratio within each round (the same seconds of a noisy machine), its median
    per_round = {k: float(np.median(np.asarray(times[k]) / np.asarray(times["threaded"]))) for k in times}

    rows = [
        dict(method="numba DP5, 1 thread", rtol=RTOL, max_rel_err=err_kernel, ms=1e3 * serial),
        dict(method=f"numba DP5, {cores} threads", rtol=RTOL, max_rel_err=err_kernel, ms=1e3 * threaded),
        dict(method="chaindiff, in process", rtol=float(solver.rtol), max_rel_err=err_cd, ms=1e3 * in_process),
        dict(method=f"chaindiff, {count} workers", rtol=float(solver.rtol), max_rel_err=err_cd, ms=1e3 * pooled),
    ]
    for row, key in zip(rows, ("serial", "threaded", "in_process", "pooled")):
        row["x_threaded_numba"] = row["ms"] / (1e3 * threaded)
        row["x_median"] = per_round[key]
    caption = (
        f"1000 rates, N = {N} cubic chain, {cores} CPU cores; kernel {int(np.median(steps))} DP5 steps a stage "
        f"(median); tight solves agree to {agree:.1e}; {ROUNDS} interleaved rounds, {100 * steal:.0f} % of the "
        "CPU time stolen by the hypervisor meanwhile"
    )
    columns = [
        ("method", "{method}"),
        ("rtol", "{rtol:.0e}"),
        ("max rel. error of t", "{max_rel_err:.1e}"),
        ("time (ms)", "{ms:.2f}"),
        ("x threaded numba (best / best)", "{x_threaded_numba:.2f}"),
        ("x threaded numba (median of rounds)", "{x_median:.2f}"),
    ]
    write_tables("sweep_baseline", rows, caption, columns)


if __name__ == "__main__":
    main()
