"""The paper's solver of the sparse selection (eq. 6 after Feng et al. 2013), for comparison.

The relaxed complementarity problem is solved with SLSQP for epsilon = 0.1, 0.01, 0.001
(warm started); the support is ``xi < 0.5``, polished by NNLS. Our default solver is
:func:`stringfold.planner.strings.selection.solve_ours`.
"""
from __future__ import annotations

import math
import time

import numpy as np

from .selection import SelectionProblem, Solution, solution_of

__all__ = ["solve_paper"]


def solve_paper(problem: SelectionProblem, eps_start: float = 0.1, rounds: int = 3,
                maxiter: int = 300, time_limit: float | None = None) -> Solution:
    """The relaxation of eq. 6 with decreasing epsilon (SLSQP), then an NNLS polish.

    ``time_limit`` (s) stops the relaxation where it is (for benchmarks at sizes where
    SLSQP takes hours); the solution then says ``solver == "paper (capped)"``.
    """
    from scipy.optimize import minimize

    t0 = time.perf_counter()
    n, m = problem.b.shape
    q = problem.n_groups
    member = np.zeros((q, m))
    for g, ids in enumerate(problem.groups):
        member[g, ids] = 1
    group_of = member.argmax(axis=0)
    G, b, c, om = problem.G, problem.b, problem.c, problem.omega

    def split(x):
        return x[:q], x[q:].reshape(n, m)

    def fun(x):
        xi, lam = split(x)
        val = om * (1 - xi).sum() + sum(lam[j] @ G[j] @ lam[j] - 2 * b[j] @ lam[j] + c[j] for j in range(n))
        grad_lam = np.stack([2 * (G[j] @ lam[j] - b[j]) for j in range(n)])
        return val, np.r_[-om * np.ones(q), grad_lam.ravel()]

    def cons(x, eps):
        xi, lam = split(x)
        return (eps - xi[group_of][None, :] * lam).ravel()

    def cons_jac(x, eps):
        xi, lam = split(x)
        J = np.zeros((n * m, q + n * m))
        rows = np.arange(n * m)
        J[rows, np.tile(group_of, n)] = -lam.ravel()
        J[rows, q + rows] = -np.tile(xi[group_of], n)
        return J

    x = np.r_[np.zeros(q), np.zeros(n * m)]
    bounds = [(0, 1)] * q + [(0, None)] * (n * m)
    eps = eps_start
    capped = False
    last = [x]

    def stop_when_late(xk):
        last[0] = xk
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            raise StopIteration

    for _ in range(rounds):
        res = minimize(fun, x, jac=True, method="SLSQP", bounds=bounds, callback=stop_when_late,
                       constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac, "args": (eps,)}],
                       options={"maxiter": maxiter, "ftol": 1e-10})
        x = res.x if res.x is not None else last[0]
        eps /= 10
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            capped = True
            break
    xi, _ = split(x)
    support = {g for g in range(q) if xi[g] < 0.5}
    return solution_of(problem, support, -math.inf, time.perf_counter() - t0,
                     "paper (capped)" if capped else "paper")
