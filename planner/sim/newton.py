"""Gauss-Newton steps of the prism model that reuse a numeric factor (issue 13 item 2).

:class:`ModifiedNewton` keeps the elimination order and the fixed sparsity pattern of the
model (:class:`~stringfold.planner.sim.sparse_pattern.BlockPattern`) for a whole motion and
a numeric factor across iterations: while the factor is fresh enough, a step needs only the
gradient (no Hessian assembly, no factorisation) and the stale factor's direction goes
through the same backtracking line search. The factor is renewed when the step it gives
stalls, i.e. when the line search has to halve it or when the energy falls by less than
``stall`` of what the factor's quadratic model predicts (``-g.u (s - s^2/2)`` for the
direction ``u = -A^-1 g`` and step ``s``), when it is ``max_age`` iterations old, and
whenever a term brings sparse Hessian entries (the contact barrier, whose curvature changes
too fast to be reused). A stale step the line search refuses is retried at once with a
fresh factor, so refusals mean what they meant for plain Gauss-Newton.

With ``reuse=False`` every step factors anew: plain Gauss-Newton
(:meth:`PrismModel.gauss_newton_step
<stringfold.planner.sim.primo.PrismModel.gauss_newton_step>`).
"""
from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from . import background
from .primo import PrismModel, RigidState, StepResult, helical_update
from .solver import PatternSolver

log = logging.getLogger(__name__)

__all__ = ["ModifiedNewton"]

#: Relative Tikhonov term on the diagonal (keeps free hinges definite) of the largest
#: diagonal entry, used when ``translation_ridge`` is 0 (the ridge before issue 13); by
#: default the ridge is relative to the largest translation entry (see
#: :meth:`BlockPattern.assemble <stringfold.planner.sim.sparse_pattern.BlockPattern.assemble>`).
RIDGE = 1e-12


class ModifiedNewton:
    """Gauss-Newton iterations of one model and pinned face, with factor reuse.

    Parameters
    ----------
    model : PrismModel
    pinned : int
        The face held fixed.
    reuse : bool
        Reuse numeric factors across steps (else plain Gauss-Newton).
    max_age : int
        Most steps one factor serves.
    stall : float
        A stale step whose energy decrease is below this fraction of the predicted one
        renews the factor for the next step.
    extrapolate : float
        Longest step along a direction (1 = none): a full step that the energy's
        parabola says falls short is extended up to this (:meth:`_extrapolate`).
    translation_ridge : float
        Tikhonov term relative to the largest translation entry of the diagonal (default
        1e-10: Gauss-Newton converges quadratically, and the target motion and the
        string-driven simulation, which steps with the default, follow the same
        dynamics); 0: ``RIDGE`` of the largest entry, which damps the sheet's soft modes
        so much that the iterations converge only linearly.

    Attributes
    ----------
    factorisations, steps : int
        Counters over the object's life.
    """

    def __init__(self, model: PrismModel, pinned: int, reuse: bool = True, max_age: int = 40,
                 stall: float = 0.5, extrapolate: float = 0.0, translation_ridge: float = 1e-10):
        self.model, self.pinned = model, int(pinned)
        self.pattern = model.block_pattern(pinned)
        self.reuse, self.max_age, self.stall = reuse, int(max_age), float(stall)
        self.extrapolate = float(extrapolate)
        self.translation_ridge = float(translation_ridge)
        # A factor that outlives the step needs a solver of its own; plain Gauss-Newton
        # shares the pattern's (one symbolic analysis per model and pinned face).
        self._solver = PatternSolver(self.pattern.indptr, self.pattern.indices) if reuse else None
        self.solver: PatternSolver | None = None
        self.age = 0
        self.renew = True
        self.factorisations = 0
        self.steps = 0
        self.last_fresh = True  # the last step's factor was the step's own
        #: ``lookahead(trial)``, called while a trial that lowers the energy waits for
        #: ``accept``'s verdict (computed in the background): may return
        #: :meth:`system_ahead` of the trial at the next step's drive (leaving the model's
        #: drive as it found it), which the next step then uses.
        self.lookahead = None
        self._ahead = None
        self._prefactored = None  # (system (A, g), the solver's count) factored ahead

    def invalidate(self) -> None:
        """Renew the factor at the next step (e.g. after the drive jumped)."""
        self.renew = True

    def _system(self, state: RigidState):
        """The sheet's matrix (pattern order, CSC) and gradient (6f,) at ``state`` and the
        model's drive: the one :attr:`lookahead` prepared when it is for them."""
        ahead, self._ahead = self._ahead, None
        if (ahead is not None and ahead[0] is state.R and ahead[1] is state.t
                and ahead[3] == self.translation_ridge and np.array_equal(ahead[2], self.model.alpha)):
            return ahead[4]
        return self._assemble(state)

    def system_ahead(self, state: RigidState):
        """What :attr:`lookahead` returns: the system at ``state`` and the model's current
        drive, with the key :meth:`_system` checks."""
        return (state.R, state.t, self.model.alpha.copy(), self.translation_ridge,
                self._assemble(state))

    def _assemble(self, state: RigidState):
        vals, g = self.model.system_values(state)
        if self.translation_ridge:
            return self.pattern.assemble(vals, translation_ridge=self.translation_ridge), g
        return self.pattern.assemble(vals, RIDGE), g

    def _factor(self, state: RigidState, sparse_terms, system=None) -> np.ndarray:
        system = self._system(state) if system is None else system
        A, g = system
        for r, c, v in sparse_terms:
            A = A + self.pattern.extra(r, c, v)
        solver = self._solver if self._solver is not None else self.pattern.solver()
        pre = self._prefactored
        if sparse_terms or pre is None or pre[0] is not system or pre[1] != solver.factorisations:
            solver.factor(A)
        self._prefactored = None
        self.solver = solver
        self.factorisations += 1
        self.age = 0
        self.renew = False
        return g

    def step(self, state: RigidState, terms=(), accept=None, max_backtrack: int = 8,
             pending=None) -> StepResult:
        """One step with a backtracking line search (see :meth:`PrismModel.gauss_newton_step`
        for ``terms`` and ``accept``). ``pending``: a callable returning more terms, called
        once the sheet's own system is assembled (work in the background, e.g. the
        contact barrier's pair search, overlaps the assembly)."""
        early = None
        if pending is not None:
            if not self.reuse or self.solver is None or self.renew or self.age >= self.max_age:
                early = self._system(state)
            terms = [*terms, *pending()]
        lins = [term.linearise(state) for term in terms]
        sparse_terms = [lin.sparse for lin in lins if lin.sparse is not None and len(lin.sparse[2])]
        fresh = (not self.reuse or self.solver is None or self.renew or bool(sparse_terms)
                 or self.age >= self.max_age)
        g = self._factor(state, sparse_terms, early) if fresh else self.model.gradient(state)
        res, rho = self._search(state, g, lins, terms, accept, max_backtrack)
        if not fresh and (not res.accepted or res.halvings > 0 or rho < self.stall):
            self.renew = True
            if not res.accepted:  # the stale direction failed: a fresh one decides
                g = self._factor(state, sparse_terms)
                res, rho = self._search(state, g, lins, terms, accept, max_backtrack)
                fresh = True
        self.last_fresh = fresh
        self.age += 1
        self.steps += 1
        return res

    def _direction(self, g: np.ndarray, lins) -> np.ndarray:
        P = self.pattern
        low_J = [lin.low_rank[0] for lin in lins if lin.low_rank is not None and len(lin.low_rank[1])]
        gp = P.gather(g)
        if low_J:
            # (A + W^T D W)^-1 g by Woodbury: one factor, r + 1 right-hand sides.
            d = np.concatenate([lin.low_rank[1] for lin in lins
                                if lin.low_rank is not None and len(lin.low_rank[1])])
            W = sp.vstack(low_J).tocsc()[:, P.full_of]
            Y = self.solver.solve(np.column_stack([gp, W.T.toarray()]))
            y, Z = Y[:, 0], Y[:, 1:]
            S = np.diag(1.0 / d) + W @ Z
            x = y - Z @ np.linalg.solve(S, W @ y)
        else:
            x = self.solver.solve(gp)
        return -P.scatter(x)

    def _extrapolate(self, state, U, slope, e0, e1, total):
        """A longer step along ``U`` where the energy's parabola through ``e(0)``, its
        slope and ``e(1)`` has its minimum beyond 1 (the Gauss-Newton matrix overrates
        the curvature along the sheet's soft modes, so full steps converge only linearly
        there): ``(state, energy, step)`` when it lowers the energy further (the caller
        still tests it), else None."""
        curv = e1 - e0 - slope
        if not curv > 0:
            return None
        s_opt = min(-slope / (2 * curv), self.extrapolate)
        if s_opt < 1.5:
            return None
        far = helical_update(state, U, s_opt)
        e2 = total(far)
        return (far, e2, s_opt) if e2 < e1 else None

    def _factor_ahead(self) -> None:
        """Factor the system :attr:`lookahead` prepared, while the trial's test runs: the
        next step (of plain Gauss-Newton, its direction already found) then only solves.
        Only while no barrier term adds entries (they would change the matrix)."""
        system = self._ahead[4]
        solver = self.pattern.solver()
        solver.factor(system[0])
        self._prefactored = (system, solver.factorisations)  # (unless another factors it)

    def _search(self, state, g, lins, terms, accept, max_backtrack):
        lins_sparse = any(lin.sparse is not None and len(lin.sparse[2]) for lin in lins)
        for lin in lins:
            g = g + lin.grad
        u = self._direction(g, lins)
        U = u.reshape(-1, 6)
        slope = float(g @ u)  # < 0 for a descent direction

        def total(st):
            return self.model.energy(st) + sum(term.energy(st) for term in terms)

        e0 = total(state)
        step = 1.0
        for halvings in range(max_backtrack + 1):
            new = helical_update(state, U, step)
            e1 = total(new)
            if not e1 <= e0 * (1 + 1e-12) + 1e-300:
                step *= 0.5
                continue
            # ``accept`` (a penetration test) only for a trial that lowers the energy (the
            # full step of a drive step rarely does), in the background while the next
            # step's work goes on: the longer step's energy and, for the trial likely to
            # be kept, the next step's system (:attr:`lookahead`)
            test = None if accept is None else background.submit(accept, new)
            far = (self._extrapolate(state, U, slope, e0, e1, total)
                   if halvings == 0 and self.extrapolate else None)
            test_far = None if far is None or accept is None else background.submit(accept, far[0])
            likely, pending = (new, test) if far is None else (far[0], test_far)
            if pending is not None and self.lookahead is not None and not pending.done():
                self._ahead = self.lookahead(likely)
                if self._ahead is not None and not lins_sparse and self._solver is None:
                    self._factor_ahead()
            if test is None or test.result():
                predicted = -slope * (step - 0.5 * step * step)
                rho = (e0 - e1) / predicted if predicted > 0 else 1.0
                if far is not None and (test_far is None or test_far.result()):
                    new, e1, step = far
                return StepResult(new, e1, e0, float(np.abs(step * U[:, :3]).max()),
                                  halvings, True), rho
            step *= 0.5
        return StepResult(state, e0, e0, 0.0, max_backtrack, False), 0.0
