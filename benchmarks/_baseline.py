"""The baseline a user would otherwise write: scipy's solve_ivp with a terminal event,
in a Python loop over rates, on the same chain (numpy vector field).

Shared by work_precision.py and sweep_throughput.py.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import chaindiff as cd


class NumpyChain:
    """The bare chain de/dt = W F(e) + v e_N in numpy, for polynomial or tri-linear laws."""

    def __init__(self, chain: cd.Chain):
        self.n = chain.n
        self.c = np.asarray(chain.damping)
        laws = [chain.law(i) for i in range(chain.n)]
        ext = chain.extrema()
        self.eps_max, self.eps_min = np.asarray(ext.eps_max), np.asarray(ext.eps_min)
        self.width = self.eps_min - self.eps_max
        if isinstance(laws[0], cd.Polynomial):
            deg = max(law.coeffs.shape[0] for law in laws)
            self.coeffs = np.zeros((self.n, deg))
            for i, law in enumerate(laws):
                self.coeffs[i, : law.coeffs.shape[0]] = np.asarray(law.coeffs)
            self.kind = "polynomial"
        else:
            self.k0 = np.array([float(law.k0) for law in laws])
            self.k1 = np.array([float(law.k1) for law in laws])
            self.f_max = np.array([float(law.f_max) for law in laws])
            self.f_min = np.array([float(law.f_min) for law in laws])
            self.kind = "trilinear"

    def force(self, e):
        if self.kind == "polynomial":
            out = np.zeros(self.n)
            for k in range(self.coeffs.shape[1] - 1, -1, -1):  # Horner, all elements at once
                out = out * e + self.coeffs[:, k]
            return out
        s = self.f_max + (self.f_min - self.f_max) * (e - self.eps_max) / self.width
        return np.where(
            e < self.eps_max, self.k0 * e, np.where(e <= self.eps_min, s, self.f_min + self.k1 * (e - self.eps_min))
        )

    def rhs(self, t, e, v):
        f = self.force(e)
        node = np.empty(self.n + 1)
        node[0] = 0.0
        node[1:-1] = (f[1:] - f[:-1]) / self.c
        node[-1] = v
        return np.diff(node)

    def first_crossing(self, v, method, rtol, atol, mask=None):
        """(winner, time, distances) of an extension stage from rest at e = 0."""
        mask = np.ones(self.n, bool) if mask is None else mask

        def event(t, e, v):
            d = (self.eps_max - e) / self.width
            return np.min(np.where(mask, d, np.inf))

        event.terminal = True
        event.direction = -1
        t1 = 10.0 * (self.eps_max.sum() + self.eps_min.sum()) / v + 10.0
        sol = solve_ivp(
            self.rhs, (0.0, t1), np.zeros(self.n), method=method, args=(v,), events=event, rtol=rtol, atol=atol
        )
        if sol.status != 1:
            return -1, np.nan, np.full(self.n, np.nan)
        e = sol.y_events[0][0]
        d = np.where(mask, (self.eps_max - e) / self.width, np.inf)
        return int(np.argmin(d)), float(sol.t_events[0][0]), d

    def critical_rate(self, a, b, bracket, method, rtol, atol, xtol=1e-13):
        """Brent's method on the same pair margin chaindiff uses."""
        mask = np.zeros(self.n, bool)
        mask[[a, b]] = True

        def margin(v):
            _, _, d = self.first_crossing(v, method, rtol, atol, mask)
            return d[b] - d[a]

        return brentq(margin, *bracket, xtol=xtol, rtol=4 * np.finfo(float).eps)
