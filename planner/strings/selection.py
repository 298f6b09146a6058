"""Sparse selection of strings over time (paper eq. 5).

``min  omega |S| + sum_j min_{lambda_j >= 0} |X_j - sum_{i in S} lambda_ij X_ij|^2``

with one selection per string (or per group of symmetric strings) for all times. For a
fixed support the objective separates over the time samples into non-negative least
squares problems on the Gram matrices (:class:`SelectionProblem`); everything else is a
search over supports:

* ``paper``: the relaxed complementarity of eq. 6 (Feng et al. 2013) solved with SLSQP for
  epsilon = 0.1, 0.01, 0.001 (warm started), support ``xi < 0.5``, polished by NNLS;
* ``ours``: greedy forward selection with exact NNLS refits, then local search by adding,
  dropping and swapping (first improvement), restarted from several supports (the best
  singletons and pairs, seeded perturbations of the incumbent), with a certificate: all
  supports of at most two groups are enumerated exactly (closed-form two-variable NNLS,
  vectorised), and a best-first branch and bound over larger supports gives a lower bound
  ``r(all not excluded) + omega * max(|forced|, 3)``, reported as the optimality gap.
"""
from __future__ import annotations

import itertools
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import lapack

log = logging.getLogger(__name__)

__all__ = ["SelectionProblem", "Solution", "nnls_gram", "solution_of", "solve_many", "solve_ours"]


def nnls_gram(G: np.ndarray, b: np.ndarray, tol: float = 1e-12,
              x0: np.ndarray | None = None) -> np.ndarray:
    """``argmin_{x >= 0} x^T G x - 2 b^T x`` (Lawson-Hanson active set on the Gram form).

    ``x0`` (n,) >= 0 warm-starts the active set (e.g. the solution on a support one group
    smaller): the restricted problem on its positive entries is solved first, then the
    usual iterations run from there, so a support that grows by one group costs one or
    two solves instead of one per active variable. The minimiser is the same (unique: the
    tiny ridge makes the Gram matrix definite).
    """
    n = len(b)
    x = np.zeros(n)
    if n == 0:
        return x
    Gr = G + (1e-12 * max(float(np.trace(G)) / n, 1e-300)) * np.eye(n)
    P = np.zeros(n, bool)

    def restricted(x, P):
        # the inner loop: solve on P, step back to feasibility, drop what hit zero
        for _ in range(3 * n + 10):
            idx = np.flatnonzero(P)
            if len(idx) == 0:
                return x, P
            sub = Gr[idx[:, None], idx]
            zi, info = lapack.dposv(sub, b[idx])[1:]
            if info != 0:
                zi = np.linalg.lstsq(sub, b[idx], rcond=None)[0]
            z = np.zeros(n)
            z[idx] = zi
            if (zi > 0).all():
                return z, P
            neg = idx[zi <= 0]
            alpha = np.min(x[neg] / (x[neg] - z[neg]))
            x = x + alpha * (z - x)
            P = P & (x > tol)
            x[~P] = 0
        return x, P

    if x0 is not None and (x0 > tol).any():
        P = x0 > tol
        x, P = restricted(np.where(P, x0, 0.0), P)
    w = b - G @ x
    for _ in range(3 * n + 10):
        cand = np.where(P, -np.inf, w)
        j = int(np.argmax(cand))
        if cand[j] <= tol:
            break
        P = P.copy()
        P[j] = True
        x, P = restricted(x, P)
        w = b - G @ x
    return x


@dataclass
class SelectionProblem:
    """Gram data of eq. 5.

    Attributes
    ----------
    G : (n, m, m) float
    b : (n, m) float
    c : (n,) float
    omega : float
    groups : list of (k,) int
        Selection variables: each group of candidates is selected as a whole (symmetric
        strings share one); default one group per candidate.
    """

    G: np.ndarray
    b: np.ndarray
    c: np.ndarray
    omega: float
    groups: list = field(default=None)

    def __post_init__(self):
        if self.groups is None:
            self.groups = [np.array([i]) for i in range(self.G.shape[1])]
        self._cache: dict[tuple, tuple[float, np.ndarray]] = {}
        #: exact refits done so far (cache misses of :meth:`fit`): the work the search's
        #: budget counts, so the result never depends on the host's speed
        self.evaluations = 0

    @property
    def n_groups(self) -> int:
        return len(self.groups)

    def members(self, support) -> np.ndarray:
        if not support:
            return np.zeros(0, dtype=int)
        return np.unique(np.concatenate([self.groups[g] for g in support]))

    def fit(self, support) -> tuple[float, np.ndarray]:
        """Residual sum over times and weights (n, |members|) of a support of groups.

        Warm-started from a cached support one group smaller when there is one (the
        greedy, local-search and bound moves grow supports one group at a time)."""
        key = tuple(sorted(support))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        self.evaluations += 1
        idx = self.members(key)
        warm = None
        for k in range(len(key)):
            parent = key[:k] + key[k + 1:]
            found = self._cache.get(parent) if parent else None
            if found is not None:
                warm = np.zeros((len(self.c), len(idx)))
                warm[:, np.searchsorted(idx, self.members(parent))] = found[1]
                break
        res = 0.0
        lam = np.zeros((len(self.c), len(idx)))
        for j in range(len(self.c)):
            x = nnls_gram(self.G[j][np.ix_(idx, idx)], self.b[j, idx],
                          x0=None if warm is None else warm[j])
            lam[j] = x
            res += max(self.c[j] - float(self.b[j, idx] @ x), 0.0)
        self._cache[key] = (res, lam)
        return res, lam

    def objective(self, support) -> float:
        return self.fit(support)[0] + self.omega * len(set(support))

    def residuals(self, support) -> np.ndarray:
        """(n,) residual per time sample of a support."""
        idx = self.members(tuple(sorted(support)))
        _, lam = self.fit(support)
        return np.array([max(self.c[j] - float(self.b[j, idx] @ lam[j]), 0.0)
                         for j in range(len(self.c))])


@dataclass
class Solution:
    """A selected support with its weights and certificate."""

    groups: list[int]
    strings: np.ndarray  # candidate indices
    weights: np.ndarray  # (n, len(strings)) lambda_ij >= 0
    objective: float
    residual_per_time: np.ndarray
    lower_bound: float
    seconds: float
    solver: str

    @property
    def gap(self) -> float:
        """Relative optimality gap (objective - lower bound) / objective."""
        if self.objective <= 0:
            return 0.0
        return max(0.0, (self.objective - self.lower_bound) / self.objective)


def _pair_bounds(problem: SelectionProblem):
    """Exact objectives of every support of one or two single-string groups, vectorised."""
    m = problem.n_groups
    singles = [int(g[0]) for g in problem.groups if len(g) == 1]
    if len(singles) != m:
        return None
    sel = np.array(singles)
    G, b, c = problem.G[:, sel][:, :, sel], problem.b[:, sel], problem.c
    diag = np.einsum("jii->ji", G)  # (n, m)
    one = np.where(b > 0, b * b / np.maximum(diag, 1e-300), 0.0)  # gain of a single string
    single_obj = (c[:, None] - one).clip(min=0).sum(axis=0) + problem.omega
    iu, ju = np.triu_indices(m, 1)
    gain = np.zeros(len(iu))
    for j in range(len(c)):
        a11, a22, a12 = diag[j, iu], diag[j, ju], G[j, iu, ju]
        b1, b2 = b[j, iu], b[j, ju]
        det = a11 * a22 - a12 * a12
        ok = det > 1e-14 * a11 * a22
        x1 = np.where(ok, (a22 * b1 - a12 * b2) / np.where(ok, det, 1), -1)
        x2 = np.where(ok, (a11 * b2 - a12 * b1) / np.where(ok, det, 1), -1)
        both = ok & (x1 >= 0) & (x2 >= 0)
        g_both = np.where(both, x1 * b1 + x2 * b2, -np.inf)
        g = np.maximum(np.maximum(one[j, iu], one[j, ju]), g_both)
        gain += np.minimum(g, c[j])
    pair_obj = c.sum() - gain + 2 * problem.omega
    return single_obj, iu, ju, pair_obj


def _screen(problem: SelectionProblem, support, top: int) -> list[int]:
    """Groups outside ``support`` ranked by the gain of adding each alone to the current fit.

    With ``w_j = b_j - G_j lambda_j`` the residual's correlation with every mode, adding
    string i by itself at weight ``max(w_ji, 0) / G_jii`` lowers the residual by
    ``max(w_ji, 0)^2 / G_jii``: a cheap, vectorised estimate used to pick which moves to
    refit exactly.
    """
    idx = problem.members(tuple(sorted(support)))
    _, lam = problem.fit(support)
    w = problem.b - np.einsum("jab,jb->ja", problem.G[:, :, idx], lam) if len(idx) else problem.b
    diag = np.einsum("jii->ji", problem.G)
    gain_c = (np.maximum(w, 0) ** 2 / np.maximum(diag, 1e-300)).sum(axis=0)
    gains = np.array([gain_c[g].sum() for g in problem.groups])
    gains[list(support)] = -np.inf
    order = np.argsort(-gains)
    return [int(g) for g in order[:top] if np.isfinite(gains[g])]


def _local_search(problem: SelectionProblem, support: set, deadline: int, top: int = 8) -> set:
    """Add / drop / swap moves with exact refits until none improves (first improvement).

    Adds and swap-ins are screened (:func:`_screen`): only the ``top`` most promising are
    refitted exactly.
    """
    best = problem.objective(support)
    improved = True
    while improved and problem.evaluations < deadline:
        improved = False
        trials = [support - {g} for g in sorted(support)]
        trials += [support | {g} for g in _screen(problem, support, top)]
        for out in sorted(support):
            rest = support - {out}
            trials += [rest | {g} for g in _screen(problem, rest, top) if g != out]
        for trial in trials:
            val = problem.objective(trial)
            if val < best - 1e-12:
                support, best, improved = set(trial), val, True
                break
            if problem.evaluations > deadline:
                break
    return support


def _greedy(problem: SelectionProblem, start: set, deadline: int, top: int = 8) -> set:
    """Forward selection: add the screened group that lowers the objective most."""
    support = set(start)
    best = problem.objective(support)
    while problem.evaluations < deadline:
        cands = _screen(problem, support, top)
        if not cands:
            break
        val, g = min((problem.objective(support | {g}), g) for g in cands)
        if val >= best - 1e-12:
            break
        support.add(g)
        best = val
    return support


def _lower_bound(problem: SelectionProblem, incumbent: float, best_small: float,
                 node_limit: int = 120, k_min: int = 3) -> float:
    """Branch-and-bound lower bound on the objective over all supports.

    Supports of fewer than ``k_min`` groups are covered exactly by ``best_small``; a node
    (forced in F, excluded E) covers the rest with ``r(all but E) + omega * max(|F|, k_min)``.
    """
    import heapq

    m = problem.n_groups
    def node_bound(F, E):
        rest = [g for g in range(m) if g not in E]
        res, lam = problem.fit(tuple(rest))
        return res + problem.omega * max(len(F), k_min), rest, lam

    root, rest, lam = node_bound(frozenset(), frozenset())
    heap = [(root, 0, frozenset(), frozenset(), rest, lam)]
    counter = 1
    nodes = 0
    while heap and nodes < node_limit:
        bound, _, F, E, rest, lam = heapq.heappop(heap)
        if bound >= incumbent - 1e-12:
            heapq.heappush(heap, (bound, _, F, E, rest, lam))
            break
        nodes += 1
        # Branch on the free group carrying the most weight in this node's relaxation.
        idx = problem.members(tuple(rest))
        weight = np.zeros(m)
        pos = {int(i): k for k, i in enumerate(idx)}
        for g in rest:
            if g not in F:
                weight[g] = sum(lam[:, pos[int(i)]].sum() for i in problem.groups[g])
        g = int(np.argmax(weight))
        if weight[g] <= 0:
            continue  # the relaxation uses only forced groups: bound is exact for supersets
        for F2, E2 in ((F | {g}, E), (F, E | {g})):
            b2, rest2, lam2 = node_bound(F2, E2)
            if b2 < incumbent - 1e-12:
                heapq.heappush(heap, (b2, counter, F2, E2, rest2, lam2))
                counter += 1
    frontier = min((h[0] for h in heap), default=incumbent)
    return min(best_small, frontier, incumbent)


def solve_ours(problem: SelectionProblem, max_evaluations: int = 20_000, seed: int = 0,
               restarts: int = 8, bound_nodes: int = 120) -> Solution:
    """Our default solver (see the module docstring).

    ``max_evaluations`` caps the search (exact NNLS refits of a support), ``bound_nodes``
    the branch and bound that certifies it. Both are counts of work, not seconds, so the
    same problem gives the same solution and certificate on any host (at 268 candidates a
    search takes about 1,000 refits and a bound node about 3-8 ms).
    """
    t0 = time.perf_counter()
    deadline = problem.evaluations + max_evaluations
    rng = np.random.default_rng(seed)
    m = problem.n_groups
    starts = [set()]
    pairs = _pair_bounds(problem)
    best_small = problem.objective(set())
    small_exact = True
    if pairs is not None:
        single_obj, iu, ju, pair_obj = pairs
        best_small = min(best_small, float(single_obj.min(initial=math.inf)),
                         float(pair_obj.min(initial=math.inf)))
        for k in np.argsort(pair_obj)[:3]:
            starts.append({int(iu[k]), int(ju[k])})
        for k in np.argsort(single_obj)[:2]:
            starts.append({int(k)})
    else:
        for g in range(m):
            best_small = min(best_small, problem.objective({g}))
        for g1, g2 in itertools.combinations(range(m), 2):
            best_small = min(best_small, problem.objective({g1, g2}))
            if problem.evaluations > deadline:
                small_exact = False  # pairs not all seen: certify from one group up
                break
    best, best_val = set(), problem.objective(set())
    for start in starts:
        s = _local_search(problem, _greedy(problem, start, deadline), deadline)
        if problem.objective(s) < best_val - 1e-12:
            best, best_val = s, problem.objective(s)
    # Perturbation restarts: drop a few, re-grow, polish.
    for _ in range(restarts):
        if problem.evaluations > deadline or not best:
            break
        trial = set(best)
        for g in rng.choice(sorted(trial), size=min(len(trial), 2), replace=False):
            trial.discard(int(g))
        trial.add(int(rng.integers(m)))
        s = _local_search(problem, _greedy(problem, trial, deadline), deadline)
        if problem.objective(s) < best_val - 1e-12:
            best, best_val = s, problem.objective(s)
    t_search = time.perf_counter() - t0
    evaluations = problem.evaluations
    lb = _lower_bound(problem, best_val, best_small, bound_nodes, k_min=3 if small_exact else 1)
    log.info("selection: %d groups, search %.2f s (%d refits), bound %.2f s", m, t_search,
             evaluations, time.perf_counter() - t0 - t_search)
    return solution_of(problem, best, lb, time.perf_counter() - t0, "ours")


def solution_of(problem: SelectionProblem, support, lower_bound: float, seconds: float,
                solver: str) -> Solution:
    """The :class:`Solution` of a support (its groups refitted exactly)."""
    groups = sorted(int(g) for g in support)
    idx = problem.members(tuple(groups))
    _, lam = problem.fit(groups)
    return Solution(groups, idx, lam, problem.objective(groups), problem.residuals(groups),
                    min(lower_bound, problem.objective(groups)), seconds, solver)


def solve_many(problem: SelectionProblem, k: int, solver: str = "ours", **kw) -> list[Solution]:
    """``k`` solutions, each found with the groups of the earlier ones removed (Fig. 4)."""
    out = []
    removed: set[int] = set()
    for _ in range(k):
        keep = [g for g in range(problem.n_groups) if g not in removed]
        if not keep:
            break
        sub = SelectionProblem(problem.G, problem.b, problem.c, problem.omega,
                               [problem.groups[g] for g in keep])
        if solver == "ours":
            sol = solve_ours(sub, **kw)
        else:
            from .paper_relaxation import solve_paper

            sol = solve_paper(sub, **kw)
        sol.groups = [keep[g] for g in sol.groups]
        if not sol.groups:
            out.append(sol)
            break
        removed |= set(sol.groups)
        out.append(sol)
    return out
