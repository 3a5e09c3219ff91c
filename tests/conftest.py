"""Test set-up: float64 on, matplotlib on Agg, and the chains most tests share, built
once so their compiled solves are reused.

The compilation cache (`chaindiff._cache`) is on only where `CHAINDIFF_CACHE_DIR` is
set (a developer's warm reruns); otherwise it is set to "off" here, for this process
and the command-line entry points the tests call in it. One pytest process gains
nothing from it on a clean machine (CI), where exporting every program would only add
time. `test_programs` checks the cache itself, in processes of its own."""

import os

import jax
import matplotlib

jax.config.update("jax_enable_x64", True)
matplotlib.use("Agg")

import chaindiff  # noqa: E402

os.environ.setdefault("CHAINDIFF_CACHE_DIR", "off")
chaindiff.enable_compilation_cache()

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import chaindiff as cd  # noqa: E402

# The tri-linear pair derived from the paper's Table 1 (configs/paper_two_element.yaml).
PAPER_F_MAX = (0.3293631516, 0.5796859561)
PAPER_F_MIN = (-0.3474604887, -0.6106007391)
PAPER_C = 0.015


def paper_pair(f_max=PAPER_F_MAX, f_min=PAPER_F_MIN, eps_max=(2.0, 2.0), eps_min=(6.0, 6.0), damping=PAPER_C):
    laws = [cd.Trilinear(eps_max[i], f_max[i], eps_min[i], f_min[i]) for i in range(2)]
    return cd.Chain(laws, damping)


@pytest.fixture(scope="session")
def trilinear_pair():
    return paper_pair()


@pytest.fixture(scope="session")
def quintic_pair():
    laws = [cd.polynomial_with_extrema(2.0, PAPER_F_MAX[i], 6.0, PAPER_F_MIN[i]) for i in range(2)]
    return cd.Chain(laws, PAPER_C)


def three_quintic_cycles(**design):
    """A whole-cycle design scene (`cycles: all`, motor 5-60 mm/s) of three quintics with
    the extrema of three_element.yaml; `design` adds to or overrides its design section."""
    laws = [cd.polynomial_with_extrema(2.0, f, 6.0, -f) for f in (0.30, 0.33, 0.42)]
    chain = {
        "damping": 0.015,
        "elements": [{"law": "polynomial", "coeffs": np.asarray(law.coeffs).tolist()} for law in laws],
    }
    section = {"cycles": "all", "motor": {"rates": [5.0, 60.0]}, "min_interval": 2.0, "steps": 2, **design}
    return cd.parse_scene({"chain": chain, "design": section})


def central_difference(f, x: np.ndarray, rel: float = 1e-6) -> np.ndarray:
    """Central finite differences of scalar f at x, step rel * max(|x_k|, 1e-3)."""
    x = np.asarray(x, dtype=float)
    out = np.zeros_like(x)
    for k in np.ndindex(x.shape):
        h = rel * max(abs(x[k]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        out[k] = (f(xp) - f(xm)) / (2 * h)
    return out


# -- linear references, independent of chaindiff ---------------------------------------
# From rest, every candidate stays on its linear phase-0 (or phase-1) branch until the
# stage's first threshold crossing, so up to that instant the dynamics are exactly
# linear. These solve them without chaindiff: the paper's closed form for a pair, the
# matrix exponential of the node balance for any N.


def linear_pair_threshold_times(v, k, a, c):
    """(t_1, t_2): when each element of a linear pair (stiffness k_i, threshold
    displacement a_i from a zero-force rest, node damping c) reaches its threshold at
    constant speed v: u_1(t) = (k_2 v / K)(t - (c/K)(1 - e^{-Kt/c})), u_2 = v t - u_1,
    K = k_1 + k_2 (the paper's Eq. (EOM2))."""
    from scipy.optimize import brentq

    big_k = k[0] + k[1]

    def u1(t):
        return k[1] * v / big_k * (t + c / big_k * np.expm1(-big_k * t / c))

    horizon = 10 * (a[0] + a[1]) / v + 10 * c / big_k
    t1 = brentq(lambda t: u1(t) - a[0], 0.0, horizon, xtol=1e-300, rtol=1e-15)
    t2 = brentq(lambda t: v * t - u1(t) - a[1], 0.0, horizon, xtol=1e-300, rtol=1e-15)
    return t1, t2


def linear_pair_crossing(v, k, a, c):
    """(winner 1-based, time) of the first threshold crossing of a linear pair
    (`linear_pair_threshold_times`)."""
    t1, t2 = linear_pair_threshold_times(v, k, a, c)
    return (1, t1) if t1 < t2 else (2, t2)


def linear_chain_system(k, c):
    """(A, b) of e' = A e + b v for N linear elements (stiffness k_i) in series from
    the node balance c_j x_j' = k_{j+1} e_{j+1} - k_j e_j (j = 1..N-1), x_0' = 0,
    x_N' = v, e_i = x_i - x_{i-1}; c is one damping or one per inner node."""
    k = np.asarray(k, float)
    n = len(k)
    c = np.broadcast_to(np.asarray(c, float), (n - 1,))
    node = np.zeros((n + 1, n))  # node velocities u_0..u_N as rows of e
    for j in range(1, n):
        node[j, j] = k[j] / c[j - 1]
        node[j, j - 1] = -k[j - 1] / c[j - 1]
    big_a = node[1:] - node[:-1]  # e_i' = u_i - u_{i-1}
    b = np.zeros(n)
    b[-1] = 1.0  # u_N = v enters e_N' only
    return big_a, b


def _augmented(k, c, v):
    big_a, b = linear_chain_system(k, c)
    n = len(b)
    m = np.zeros((n + 1, n + 1))
    m[:n, :n], m[:n, n] = big_a, b * v
    return m


def _start(n, e0):
    return np.append(np.zeros(n) if e0 is None else np.asarray(e0, float), 1.0)


def linear_chain_elongations(k, c, v, t, e0=None):
    """e(t) = exp(A t) e0 + int_0^t exp(A s) ds b v, by the exponential of the affine
    system's augmented matrix (A is singular: the total length is imposed)."""
    from scipy.linalg import expm

    return (expm(_augmented(k, c, v) * t) @ _start(len(k), e0))[: len(k)]


def linear_chain_threshold_times(k, a, c, v, e0=None, elements=None):
    """When each element (or those listed, 0-based) first reaches elongation a_i at
    constant speed v > 0 from e0 (default rest): a brentq root of e_i(t) - a_i
    (`linear_chain_elongations`), bracketed by the first sign change on a grid of 200
    steps of one exponential."""
    from scipy.linalg import expm
    from scipy.optimize import brentq

    k, a = np.asarray(k, float), np.asarray(a, float)
    n = len(k)
    horizon = 2 * a.sum() / v + 10 * float(np.max(c)) / k.min()
    dt = horizon / 200
    step, y = expm(_augmented(k, c, v) * dt), _start(n, e0)
    grid = [y]
    for _ in range(200):
        grid.append(step @ grid[-1])
    e = np.array(grid)[:, :n] - a
    times = []
    for i in range(n) if elements is None else elements:
        j = int(np.argmax(e[:, i] >= 0))
        assert e[j, i] >= 0 > e[j - 1, i], "no crossing within the horizon"
        f = lambda t, i=i: linear_chain_elongations(k, c, v, t, e0)[i] - a[i]  # noqa: E731
        times.append(brentq(f, (j - 1) * dt, j * dt, xtol=1e-300, rtol=1e-15))
    return np.array(times)


def linear_chain_critical_rate(k, a, c, i, bracket, e0=None):
    """The rate at which elements i and i + 1 (0-based) reach their thresholds at the
    same instant: a brentq root in v of t_i(v) - t_{i+1}(v) within `bracket`."""
    from scipy.optimize import brentq

    def gap(v):
        t = linear_chain_threshold_times(k, a, c, v, e0, elements=(i, i + 1))
        return t[0] - t[1]

    return brentq(gap, *bracket, xtol=1e-300, rtol=1e-15)


def run_processes(script: str, args, count: int = 2, timeout: float = 600) -> list[str]:
    """Run `python -c script COORDINATOR RANK *args` as `count` processes of one
    `jax.distributed` run on this machine (a free port for the coordinator, the
    repository on the path, no forced host devices); each must exit 0. Their stdouts."""
    import socket
    import subprocess
    import sys
    from pathlib import Path

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    env.pop("XLA_FLAGS", None)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, f"127.0.0.1:{port}", str(k), *map(str, args)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in range(count)
    ]
    outs = [p.communicate(timeout=timeout) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    return [out for out, _ in outs]
