"""Equilibria of the discretised half beam (docs/beams.md, "The rod model"): a planar,
extensible, shear-rigid rod (the Kirchhoff elastica, discretised).

Unknowns `z = (theta_1..theta_n, H, V)`: the segments' angles (rad) and the midpoint's
reactions (N, axial and transverse). Segment i is stretched by
eps_i = (H cos theta_i + V sin theta_i) / EA_i (its axial force over its stiffness:
the stretch is eliminated exactly), and bent at node j by the change of angle from
segment j to j + 1 against its stress-free change, with moment
M_j = EI_j (dtheta_j - dtheta0_j) / share_j; the clamp (node 0) and the midpoint
(node n) hold the angle 0 of their ghost segments. `residual` is the gradient of the
Lagrangian U - H (X - reach) - V (Y - (apex - e)) in z (X, Y: where the segments put
the midpoint): n moment balances and the two end conditions. Its Jacobian is
symmetric, tridiagonal in the angles, with two dense borders (H, V): read from five
Jacobian-vector products (`bands`) and solved by elimination on the tridiagonal part
(`factor`, `apply`: LAPACK's gtsv and a 2 x 2 Schur complement), O(n) a Newton step.

`equilibrium` is Newton's method from a guess, differentiable in the rod and e by the
implicit function theorem (`implicit`, a `jax.custom_jvp`: forward and reverse mode);
`newton` the same search without derivatives, for the path's trial solves, whose one
kept equilibrium `implicit` then carries the derivatives of (one derivative rule
compiled, not one a call site).

Stability under displacement control: the equilibrium is stable where the stiffness
in the angles with the ends held, A - B D^-1 B^T (A the angle block, B the borders, D
the 2 x 2 corner: the axial compliance, negative definite), is positive definite;
`unstable_modes` counts its negative eigenvalues by the inertia of the whole matrix
(Sturm's count on A's pivots and the Schur complement's, less the corner's two).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._geometry import Rod

NEWTON_STEPS = 40  # Newton steps at most (a continuation step converges in 3-5)
TOLERANCE = 1e-13  # rad: the largest angle increment of a converged iteration


def residual(z, rod: Rod, e):
    """The equilibrium equations at `z` `(n + 2,)` for the midpoint pushed through by
    `e` (mm): moments (N mm) and end gaps (mm), zero at an equilibrium."""
    n = rod.n
    theta, H, V = z[:n], z[n], z[n + 1]
    eps = (H * jnp.cos(theta) + V * jnp.sin(theta)) / rod.EA
    zero = jnp.zeros(1, z.dtype)
    bend = jnp.diff(jnp.concatenate([zero, theta, zero])) - jnp.diff(jnp.concatenate([zero, rod.angle0, zero]))
    moment = rod.EI * bend / rod.share
    stretched = rod.length * (1 + eps)
    balance = moment[:-1] - moment[1:] + stretched * (H * jnp.sin(theta) - V * jnp.cos(theta))
    gap_x = rod.reach - jnp.sum(stretched * jnp.cos(theta))
    gap_y = (rod.apex - e) - jnp.sum(stretched * jnp.sin(theta))
    return jnp.concatenate([balance, jnp.stack([gap_x, gap_y])])


def bands(z, rod: Rod, e):
    """The residual at `z` and its Jacobian's parts: the angle block's three diagonals
    (`diag` `(n,)`, `lower` and `upper` `(n - 1,)`), the borders `B` `(n, 2)` and the
    corner `D` `(2, 2)`, from five Jacobian-vector products (the angles j = 0, 1, 2
    mod 3 summed: no two columns of one sum share a row's band; H; V)."""
    n = rod.n
    f, linear = jax.linearize(lambda z: residual(z, rod, e), z)
    j = jnp.arange(n)
    tangents = jnp.concatenate(
        [
            jnp.stack([jnp.concatenate([(j % 3 == c).astype(z.dtype), jnp.zeros(2, z.dtype)]) for c in range(3)]),
            jnp.eye(n + 2, dtype=z.dtype)[n:],
        ]
    )
    w = jax.vmap(linear)(tangents)  # (5, n + 2)
    diag = w[j % 3, j]
    lower = w[j[:-1] % 3, j[:-1] + 1]
    upper = w[(j[:-1] + 1) % 3, j[:-1]]
    return f, (diag, lower, upper, w[3:, :n].T, w[3:, n:].T)


def _tridiagonal(parts, rhs):
    diag, lower, upper = parts[:3]
    return jax.lax.linalg.tridiagonal_solve(jnp.append(0.0, lower), diag, jnp.append(upper, 0.0), rhs)


def factor(parts):
    """What `apply` needs of the Jacobian `parts` (`bands`): the angle block's
    diagonals, the borders, A^-1 B and the Schur complement D - B^T A^-1 B."""
    diag, lower, upper, B, D = parts
    a_inv_b = _tridiagonal(parts, B)
    return diag, lower, upper, B, a_inv_b, D - B.T @ a_inv_b


def apply(fac, r):
    """J^-1 r for the factored Jacobian `fac` (`factor`): linear in `r` (transposable,
    so reverse mode through `equilibrium` works)."""
    diag, lower, upper, B, a_inv_b, schur = fac
    n = diag.shape[0]
    y = _tridiagonal(fac, r[:n, None])[:, 0]
    corner = jnp.linalg.solve(schur, r[n:] - B.T @ y)
    return jnp.concatenate([y - a_inv_b @ corner, corner])


def newton(rod: Rod, e, guess, active=True):
    """Newton's method from `guess` at the push `e` (mm), without derivatives: where a
    search tries many equilibria, `implicit` gives the one it keeps its derivatives.
    Where not `active` (traced bool), no step: under `vmap` a member whose result is
    not used (a `cond`'s other side, which `vmap` runs) then keeps no loop going."""
    rod, e, guess = jax.lax.stop_gradient((rod, e, guess))
    n = rod.n

    def more(c):
        return (c[1] < NEWTON_STEPS) & (c[2] > TOLERANCE)

    def step(c):
        z, k, _ = c
        f, parts = bands(z, rod, e)
        dz = -apply(factor(parts), f)
        return z + dz, k + 1, jnp.max(jnp.abs(dz[:n]))

    start = jnp.where(active, 0, NEWTON_STEPS)
    z, _, _ = jax.lax.while_loop(more, step, (guess, start, jnp.asarray(jnp.inf, guess.dtype)))
    return z


def equilibrium(rod: Rod, e, guess, active=True):
    """The equilibrium `z` `(n + 2,)` nearest `guess` (Newton's method) at the push
    `e` (mm); its derivatives in `rod` and `e` by the implicit function theorem (the
    guess has none). `converged` says whether it is one; `active` as `newton`'s."""
    return implicit(rod, e, newton(rod, e, guess, active))


@jax.custom_jvp
def implicit(rod: Rod, e, z):
    """The equilibrium `z` (found without derivatives: `newton`) with its derivatives
    in `rod` and `e` by the implicit function theorem: dz = -J^-1 (dr/drod drod +
    dr/de de), J the residual's Jacobian at `z`."""
    return jax.lax.stop_gradient(z)


@implicit.defjvp
def _implicit_jvp(primals, tangents):
    rod, e, z = primals
    d_rod, d_e, _ = tangents
    z = jax.lax.stop_gradient(z)
    _, parts = bands(z, rod, e)
    _, dr = jax.jvp(lambda r, x: residual(z, r, x), (rod, e), (d_rod, d_e))
    return z, -apply(factor(parts), dr)


def converged(z, rod: Rod, e):
    """Whether `z` is an equilibrium: finite, moments within 1e-9 of the largest
    EI / share (N mm) and end gaps within 1e-11 of the reach (mm)."""
    n = rod.n
    f = residual(z, rod, e)
    moment_scale = jnp.max(rod.EI / rod.share)
    return (
        jnp.all(jnp.isfinite(z))
        & (jnp.max(jnp.abs(f[:n])) < 1e-9 * moment_scale)
        & (jnp.max(jnp.abs(f[n:])) < 1e-11 * rod.reach)
    )


def unstable_modes(parts):
    """The number of negative eigenvalues of A - B D^-1 B^T (`bands`' parts): the
    modes in which the equilibrium is unstable with both ends held (0: stable)."""
    diag, lower, upper, B, D = parts

    def pivot(d, k):
        a, l_, u = k
        d = a - l_ * u / d
        return d, d

    _, pivots = jax.lax.scan(pivot, diag[0], (diag[1:], lower, upper))
    negative_a = jnp.sum(pivots < 0) + (diag[0] < 0)
    schur = factor(parts)[5]
    negative_s = jnp.sum(jnp.linalg.eigvalsh(0.5 * (schur + schur.T)) < 0)
    return negative_a + negative_s - 2


def softest(parts, x, iterations: int = 4):
    """The eigenvalue of A - B D^-1 B^T nearest zero and its unit eigenvector, by
    inverse iteration from `x` `(n,)` (`apply` on [x, 0, 0] is (A - B D^-1 B^T)^-1 x)."""
    fac = factor(parts)
    n = x.shape[0]
    for _ in range(iterations):
        x = apply(fac, jnp.concatenate([x, jnp.zeros(2, x.dtype)]))[:n]
        x = x / jnp.linalg.norm(x)
    diag, lower, upper, B, D = parts
    ax = diag * x
    ax = ax.at[1:].add(lower * x[:-1]).at[:-1].add(upper * x[1:])
    return jnp.dot(x, ax - B @ jnp.linalg.solve(D, B.T @ x)), x


def deflated(rod: Rod, e, guess, away, steps: int = 40):
    """An equilibrium at `e` from `guess` other than `away` (`z`): Newton's method on
    the residual deflated by 1 / |theta - theta_away|^2 + 1 (Farrell, Birkisson & Funke
    2015, SIAM J. Sci. Comput. 37(4): each step the Newton step times
    1 / (1 - grad m . step / m)), which cannot converge to `away`."""
    n = rod.n

    def step(_, z):
        f, parts = bands(z, rod, e)
        d = -apply(factor(parts), f)
        r = z[:n] - away[:n]
        r2 = jnp.dot(r, r)
        m = 1.0 / r2 + 1.0
        grad_m = -2 * r / r2**2
        return z + d / (1.0 - jnp.dot(grad_m, d[:n]) / m)

    return jax.lax.fori_loop(0, steps, step, guess)


def strain(z, rod: Rod):
    """The largest strains in the half beam at the equilibrium `z`: at each node the
    bending strain t/2 |kappa - kappa0| and the larger axial strain |eps| of its two
    segments. `(total, bending, axial, x)`: the largest bending plus axial strain (a
    fibre at the surface), the largest bending and axial strains alone, and x (mm from
    the clamp, in the stress-free shape) where the first is."""
    n = rod.n
    theta, H, V = z[:n], z[n], z[n + 1]
    eps = jnp.abs((H * jnp.cos(theta) + V * jnp.sin(theta)) / rod.EA)
    zero = jnp.zeros(1, z.dtype)
    bend = jnp.diff(jnp.concatenate([zero, theta, zero])) - jnp.diff(jnp.concatenate([zero, rod.angle0, zero]))
    bending = 0.5 * rod.thickness_nodes * jnp.abs(bend) / rod.share
    axial = jnp.maximum(jnp.concatenate([eps[:1], eps]), jnp.concatenate([eps, eps[-1:]]))
    total = bending + axial
    j = jnp.argmax(total)
    return total[j], jnp.max(bending), jnp.max(eps), rod.x_nodes[j]
