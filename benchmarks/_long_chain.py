"""Long quintic chains for the benchmarks: N elements whose f_max grows about as i^2,
tuned by the quasi-steady rule of docs/model.md ("Stages").

Moving at a constant rate v, element i carries about c v i(i-1)/(2N) more force than
element 1, so the winner changes from i to i+1 near the quasi-steady critical rate
v_i = 2 N g_i / c, with the gap g_i = (f_{i+1} - f_i) / (2 i). Every element wins
somewhere from the all-0 start if the gaps increase along the chain. Here

    f_max,i = F1 + B (i - 1)^2,   so   g_i = B (1 - 1 / (2 i)),

increasing (B/2, 3B/4, 5B/6, ... towards B), with B set so that the last quasi-steady
critical rate is `top` mm/s. f_min = -f_max mirrors contraction. Laws are
`chaindiff.polynomial_with_extrema(EPS_MAX, f_max, EPS_MIN, -f_max)`, uniform damping
`DAMPING`. Units: mm, N, s.

    python benchmarks/_long_chain.py 32 > configs/thirty_two_element.yaml

prints the scene of an N-element chain (the header says how it was made).
"""

from __future__ import annotations

import sys

import numpy as np

EPS_MAX, EPS_MIN = 2.0, 6.0  # mm
DAMPING = 0.015  # N s/mm
F1 = 0.30  # N, the weakest element's f_max
TOP = 12.0  # mm/s, the default last quasi-steady critical rate
POWER = 2.0  # f_max grows as (i - 1)^POWER


def f_max(n: int, top: float = TOP, power: float = POWER) -> np.ndarray:
    """The f_max (N) of elements 1..n: F1 + B (i-1)^power, B such that the
    quasi-steady critical rate between elements n-1 and n, 2 n g_{n-1} / c, is `top`
    (mm/s). The gaps increase along the chain for any power >= 2."""
    i = np.arange(1, n + 1)
    if n < 2:
        return np.full(n, F1)
    g_last = top * DAMPING / (2 * n)  # N, the largest gap
    b = g_last * 2 * (n - 1) / ((n - 1) ** power - (n - 2) ** power)
    return F1 + b * (i - 1) ** power


def quasi_steady_rates(n: int, top: float = TOP, power: float = POWER) -> np.ndarray:
    """The quasi-steady critical rates 2 n g_i / c (mm/s), i = 1..n-1."""
    f = f_max(n, top, power)
    i = np.arange(1, n)
    return 2 * n * (np.diff(f) / (2 * i)) / DAMPING


def long_chain(n: int, top: float = TOP, power: float = POWER):
    """The n-element quintic chain (`chaindiff.Chain`)."""
    import chaindiff as cd

    laws = [cd.polynomial_with_extrema(EPS_MAX, f, EPS_MIN, -f) for f in f_max(n, top, power)]
    return cd.Chain(laws, DAMPING)


def scene_text(n: int, top: float = TOP, found: tuple[str, ...] = ()) -> str:
    """The YAML scene of the n-element chain (f_max as i^2), with a header saying how it
    was made; `found`: lines to add to it (what `chaindiff critical` found)."""
    import chaindiff as cd

    f = f_max(n, top, 2.0)
    v = quasi_steady_rates(n, top, 2.0)
    b = f[1] - f[0] if n > 1 else 0.0
    lines = [
        f"# A {n}-element quintic chain, made by `python benchmarks/_long_chain.py {n}`, tuned with the",
        '# quasi-steady rule of docs/model.md ("Stages"): f_max grows about as i^2,',
        f"#   f_max,i = {F1:g} + {b:.6g} (i - 1)^2 N   (i = 1..{n}),",
        "# so the gaps g_i = (f_{i+1} - f_i) / (2 i) = B (1 - 1/(2i)) increase along the chain and",
        "# every element wins somewhere from the all-0 start, with quasi-steady critical rates",
        f"# 2 N g_i / c from {v[0]:.3g} to {v[-1]:.3g} mm/s. Each law is chaindiff.polynomial_with_extrema(",
        f"# eps_max = {EPS_MAX:g}, f_max, eps_min = {EPS_MIN:g}, f_min = -f_max): F(0) = 0, slope 2 f_max / eps_max",
        "# at the origin and exactly these extrema; f_min = -f_max mirrors contraction.",
        *[f"# {line}" for line in found],
        "# benchmarks/alone_cost.py times the alone check on chains of this rule. Units: mm, N, s.",
        f"name: {_word(n)}_element",
        "chain:",
        f"  damping: {DAMPING:g}",
        "  elements:",
    ]
    for fi in f:
        coeffs = np.asarray(cd.polynomial_with_extrema(EPS_MAX, fi, EPS_MIN, -fi).coeffs, float)
        lines.append("    - {law: polynomial, coeffs: [" + ", ".join(f"{c:.12g}" for c in coeffs) + "]}")
    lines += ["motor:", "  rates: [0.04, 400.0]"]
    return "\n".join(lines) + "\n"


def _word(n: int) -> str:
    words = {4: "four", 8: "eight", 16: "sixteen", 32: "thirty_two", 64: "sixty_four"}
    return words.get(n, f"n{n}")


# What `chaindiff critical SCENE --rates 0.04:400 --no-alone` found on a generated
# scene, for its header.
FOUND = {
    32: (
        "Integrated critical rates (chaindiff critical --rates 0.04:400), all 31 in each direction:",
        "extending 1.1488, 3.2652, 4.4565, 5.1621, ..., 11.7845, 11.8917, 11.9744 mm/s, contracting",
        "-1.0687, -3.1570, -4.4087, ..., -11.9006, -11.9771 mm/s: element i wins between the (i-1)-th",
        "and the i-th, element 32 from the last up to 400 mm/s. Where each winner snaps alone:",
        "`chaindiff critical` without --no-alone (most of them nowhere: overtaken or joined).",
    ),
}

if __name__ == "__main__":
    import jax

    jax.config.update("jax_enable_x64", True)
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 32
    sys.stdout.write(scene_text(n, found=FOUND.get(n, ())))
