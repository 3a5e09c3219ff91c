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
