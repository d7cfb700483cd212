"""The QP solvers of the numpy QP controllers: ProxSuite warm-started, polished, with active-set
reuse (the default), DAQP, and any other solver `qpsolvers <https://qpsolvers.github.io>`_ has
installed (its point polished the same way); :func:`make_qp` picks one by name."""

from __future__ import annotations

import warnings
from typing import Any, cast

import numpy as np
import proxsuite
from scipy.linalg import lapack

from ..errors import UnknownChoiceError

#: The solvers driven directly (warm starts, active-set reuse); every other name goes to qpsolvers.
QP_SOLVERS = ("proxsuite", "daqp")

_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED


class ActiveSets:
    """The exact optimum of a strictly convex QP from an active set: the KKT system of the rows
    held at their bounds, solved with LAPACK, and the test that it is the optimum (primal
    feasible, multipliers of the right signs). The solvers share it to polish their points."""

    @staticmethod
    def _kkt_system(H: np.ndarray, g: np.ndarray, Ga: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``[[H, Ga'], [Ga, 0]]`` and ``[-g; bound]``: the KKT system of the active rows."""
        n, m = H.shape[0], Ga.shape[0]
        kkt = np.zeros((n + m, n + m))
        kkt[:n, :n] = H
        kkt[:n, n:] = Ga.T
        kkt[n:, :n] = Ga
        return kkt, np.concatenate([-g, bound])

    def _kkt(
        self, H: np.ndarray, g: np.ndarray, Ga: np.ndarray, bound: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """``(x, multipliers)`` of ``min 1/2 x'Hx + g'x  s.t.  Ga x = bound``, or ``None``."""
        n = H.shape[0]
        if Ga.shape[0] == 0:
            x, info = lapack.dposv(H, -g)[1:]
            return (x, np.zeros(0)) if info == 0 else None
        solution, info = lapack.dgesv(*self._kkt_system(H, g, Ga, bound))[2:]
        if info != 0:
            return None
        return solution[:n], solution[n:]

    def _try_active_set(
        self,
        H: np.ndarray,
        g: np.ndarray,
        G: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        active: np.ndarray,
        at_upper: np.ndarray,
    ) -> np.ndarray | None:
        """The optimum when ``active`` (rows at their upper bound where ``at_upper``) is the
        optimal active set: KKT solution primal feasible, multipliers of the right sign."""
        bound = np.where(at_upper, upper[active], lower[active])
        if not np.all(np.isfinite(bound)):
            return None
        solved = self._kkt(H, g, G[active], bound)
        if solved is None:
            return None
        x, lam = solved
        gx = G @ x
        scale = 1.0 + float(np.abs(gx).max())
        if not max(float((lower - gx).max()), float((gx - upper).max())) <= 1e-9 * scale:
            return None
        # L = f + lam'(Ga x - bound): lam >= 0 at an upper bound, <= 0 at a lower one
        signed = np.where(at_upper, lam, -lam)
        if len(signed) and not float(signed.min()) >= -1e-9 * (1.0 + float(np.abs(lam).max())):
            return None
        return x

    def polish_point(
        self, H: np.ndarray, g: np.ndarray, G: np.ndarray, lower: np.ndarray, upper: np.ndarray, x: np.ndarray
    ) -> np.ndarray | None:
        """The optimum of the active set of a solver's point ``x`` (rows within a relative 1e-7
        of a bound), or ``None`` when that set's KKT point is not the optimum."""
        gx = G @ x
        tol = 1e-7 * (1.0 + float(np.abs(gx).max()))
        near_upper, near_lower = np.abs(gx - upper) <= tol, np.abs(gx - lower) <= tol
        active = near_upper | near_lower
        return self._try_active_set(H, g, G, lower, upper, np.flatnonzero(active), near_upper[active])


class WarmQP(ActiveSets):
    """A ProxSuite dense QP, initialised on the first step and updated + warm-started after,
    skipped when the previous step's active set still solves the QP.

    ``min 1/2 x^T H x + g^T x  s.t.  l <= C x <= u,  l_box <= x <= u_box``.

    Every solution is *polished*: the KKT system of the active set ProxSuite found is solved
    again with LAPACK. ProxSuite's vectorised kernels round differently with where its own
    buffers land in memory, so the same QP could differ in its last bits between two processes
    and a learning run would not repeat across executors; the polished solution depends only on
    the inputs and the (discrete) active set, and is exact to machine precision. A polished
    point is accepted only when it is the optimum (primal feasible, multipliers of the right
    signs); when it is not — a warm start can stop ProxSuite short of the optimum with its
    tolerances met (2.6e-4 away on 32 of 300 stiff kuka-table steps) — or ProxSuite fails, DAQP
    solves the QP from scratch (its dual active set is exact); the step fails only when both do.

    Args:
        n: Variables.
        n_in: Inequality rows of ``C``.
        eps_abs: Absolute accuracy of ProxSuite.
        max_iter: Iteration limit of ProxSuite.
        reuse_active_set: Try the previous step's active set before calling ProxSuite.
    """

    def __init__(
        self, n: int, n_in: int, eps_abs: float = 1e-7, max_iter: int = 1000, reuse_active_set: bool = True
    ) -> None:
        self.reuse_active_set = bool(reuse_active_set)
        self.max_iter = int(max_iter)
        self.qp = proxsuite.proxqp.dense.QP(n, 0, n_in, True)
        settings = self.qp.settings
        settings.eps_abs = eps_abs
        settings.eps_rel = 0.0
        settings.max_iter = max_iter
        settings.verbose = False
        self._initialised = False
        self.iterations = 0
        self.polished = 0
        self.shortcuts = 0  # steps solved from the previous active set, without ProxSuite
        self.exact = 0  # steps where ProxSuite's point could not be polished and DAQP solved
        self._fallback: DaqpQP | None = None
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._none_eq = np.zeros((0, n)), np.zeros(0)

    def solve(
        self,
        H: np.ndarray,
        g: np.ndarray,
        C: np.ndarray,
        l: np.ndarray,  # noqa: E741 - ProxSuite's name
        u: np.ndarray,
        l_box: np.ndarray,
        u_box: np.ndarray,
    ) -> tuple[np.ndarray | None, str | None]:
        """The (polished) solution, or ``None`` with the reason it failed.

        The active set of the previous step is tried first: its KKT system is solved directly,
        and when the point is primal feasible and its multipliers have the right signs it *is*
        the optimum (the QP is strictly convex), so ProxSuite is not called. Consecutive control
        steps rarely change the active set; when they do, ProxSuite solves and its polished
        active set is remembered for the next step.
        """
        n, n_in = len(g), C.shape[0]
        G, lower, upper = self._stacked(n, n_in)
        G[:n_in] = C
        lower[:n_in], lower[n_in:] = l, l_box
        upper[:n_in], upper[n_in:] = u, u_box
        if self.reuse_active_set and self._initialised and self._last is not None:
            x = self._try_active_set(H, g, G, lower, upper, *self._last)
            if x is not None:
                self.iterations = 0
                self.shortcuts += 1
                return x, None
        qp = self.qp
        if not self._initialised:
            A, b = self._none_eq
            qp.init(H, g, A, b, C, l, u, l_box, u_box)
            qp.solve()
            # Warm starts only after a first solve: ProxSuite 0.8 crashes when asked to warm
            # start from a previous result that does not exist yet.
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self._initialised = True
        else:
            qp.update(H=H, g=g, C=C, l=l, u=u, l_box=l_box, u_box=u_box)
            qp.solve()
        info = qp.results.info
        self.iterations = int(info.iter)
        x = qp.results.x
        failure = None
        if info.status != _SOLVED:
            failure = f"ProxSuite ended with {info.status.name} after {info.iter} iterations"
        elif not np.all(np.isfinite(x)):
            failure = "ProxSuite returned a non-finite solution"
        if failure is not None:  # DAQP, before the step is given up
            exact = self._exact(H, g, C, l, u, l_box, u_box, G, lower, upper)
            if exact is None:
                self._last = None
                return None, f"{failure}; DAQP did not solve it either"
            return exact, None
        polished = self._polish(H, g, G, lower, upper, x)
        if polished is None:  # ProxSuite stopped short of the optimum (a warm start can): DAQP's exact one
            polished = self._exact(H, g, C, l, u, l_box, u_box, G, lower, upper)
        return (x if polished is None else polished), None

    def _exact(
        self,
        H: np.ndarray,
        g: np.ndarray,
        C: np.ndarray,
        l: np.ndarray,  # noqa: E741
        u: np.ndarray,
        l_box: np.ndarray,
        u_box: np.ndarray,
        G: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> np.ndarray | None:
        """The optimum from DAQP's dual active set, remembered for the next step; ``None`` when
        DAQP fails too."""
        if self._fallback is None:
            self._fallback = DaqpQP(len(g), C.shape[0], max_iter=self.max_iter)
        x, _ = self._fallback.solve(H, g, C, l, u, l_box, u_box)
        if x is None:
            return None
        gx = G @ x
        near_upper = np.abs(gx - upper) <= 1e-9 * (1.0 + np.abs(upper))
        active = near_upper | (np.abs(gx - lower) <= 1e-9 * (1.0 + np.abs(lower)))
        last = (np.flatnonzero(active), near_upper[active])
        self._last = last if self._try_active_set(H, g, G, lower, upper, *last) is not None else None
        self.exact += 1
        return x

    def _polish(
        self, H: np.ndarray, g: np.ndarray, G: np.ndarray, lower: np.ndarray, upper: np.ndarray, x: np.ndarray
    ) -> np.ndarray | None:
        # All constraints as rows G x in [lower, upper]: C first, then the box (ProxSuite's order
        # of the multipliers z). The active set comes from the multipliers (strict
        # complementarity), robust to ProxSuite's primal tolerance; each active row takes the
        # bound it is nearest to.
        z = self.qp.results.z
        gx = G @ x
        # a row is active when its multiplier counts and the point sits on its bound: ProxSuite
        # leaves multipliers of a few 1e-9 on rows far from their bounds, which are not active
        gap = np.minimum(np.abs(gx - lower), np.abs(gx - upper))
        on_bound = gap <= 1e-6 * (1.0 + float(np.abs(gx).max()))
        active = (np.abs(z) > 1e-9 * (1.0 + float(np.abs(z).max()))) & on_bound
        at_upper = (np.abs(gx - upper) < np.abs(gx - lower))[active]
        bound = np.where(at_upper, upper[active], lower[active])
        self._last = None
        if not np.all(np.isfinite(bound)):
            return None  # a multiplier on an infinite bound: nothing sensible to polish
        solved = self._kkt(H, g, G[active], bound)
        if solved is None and active.any():
            # dependent active rows: the primal part is still unique (H is positive definite),
            # the least-squares solution finds it
            kkt, rhs = self._kkt_system(H, g, G[active], bound)
            polished = np.linalg.lstsq(kkt, rhs, rcond=None)[0][: H.shape[0]]
        elif solved is None:
            return None
        else:
            polished = solved[0]
            # the optimum only when its multipliers have the right signs too
            if self._try_active_set(H, g, G, lower, upper, np.flatnonzero(active), at_upper) is None:
                return None
            self._last = (np.flatnonzero(active), at_upper)
        gp = G @ polished
        scale = 1.0 + float(np.abs(gp).max())
        violation = max(float((lower - gp).max()), float((gp - upper).max()))
        # not finite, infeasible, or far from ProxSuite's point: not its optimum
        if not (violation <= 1e-6 * scale) or not (float(np.abs(polished - x).max()) <= 1e-3 * scale):
            self._last = None
            return None
        self.polished += 1
        return cast("np.ndarray", polished)

    def _stacked(self, n: int, n_in: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Buffers for ``[C; I]`` and its bounds, allocated once."""
        buffers = self.__dict__.get("_buffers")
        if buffers is None or buffers[0].shape != (n_in + n, n):
            G = np.zeros((n_in + n, n))
            G[n_in:] = np.eye(n)
            buffers = self._buffers = (G, np.zeros(n_in + n), np.zeros(n_in + n))
        return buffers


class DaqpQP:
    """The same QP solved by DAQP (dual active set), warm-started from the last active set.

    DAQP works on an exact active set, so its solutions need no polishing and repeat across
    processes. ``H`` must be positive definite; the QP controllers keep it so.

    Args:
        n: Variables.
        n_in: Inequality rows of ``C``.
        eps_abs: Unused by DAQP (kept for a common signature).
        max_iter: Iteration limit of DAQP.
    """

    _INF = 1e30

    def __init__(self, n: int, n_in: int, eps_abs: float = 1e-7, max_iter: int = 1000) -> None:
        import daqp  # noqa: F401 - fails here, at construction, when DAQP is missing

        # no reference to the module is kept: a controller that has run still pickles (the
        # process executor ships the problem, its controller included, to the workers)
        self._sense = np.zeros(n + n_in, dtype=np.int32)
        self.iterations = 0
        self.polished = 0
        self.max_iter = int(max_iter)

    def solve(
        self,
        H: np.ndarray,
        g: np.ndarray,
        C: np.ndarray,
        l: np.ndarray,  # noqa: E741
        u: np.ndarray,
        l_box: np.ndarray,
        u_box: np.ndarray,
    ) -> tuple[np.ndarray | None, str | None]:
        """The solution, or ``None`` with the reason it failed."""
        upper = np.minimum(np.concatenate([u_box, u]), self._INF)
        lower = np.maximum(np.concatenate([l_box, l]), -self._INF)
        import daqp

        sense = self._sense.copy()
        x, _, exitflag, info = daqp.solve(H, g, C, upper, lower, sense)
        self.iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if exitflag < 1 or x is None or not np.all(np.isfinite(x)):
            self._sense[:] = 0
            return None, f"DAQP ended with exit flag {exitflag}"
        active = np.asarray(info.get("lam", np.zeros(0))) if isinstance(info, dict) else np.zeros(0)
        if active.shape == self._sense.shape:
            self._sense[:] = (active != 0.0).astype(np.int32)  # warm start: last active set
        return np.asarray(x, dtype=float), None


class QpsolversQP(ActiveSets):
    """The same QP through qpsolvers with one of the solvers it has installed (``clarabel``,
    ``osqp``, ``piqp``, ``quadprog``, ...), the two-sided rows ``l <= C x <= u`` given as
    ``G x <= h`` (infinite sides left out). Its point is polished like ProxSuite's: the KKT system
    of its active set solved again with LAPACK, so that every solver that finds the optimum's
    active set returns the optimum to machine precision (an interior-point or ADMM point is only
    near it); the point stays as the solver gave it when that set is not the optimum's.

    Args:
        solver: A name in ``qpsolvers.available_solvers``.
        n: Variables.
        n_in: Inequality rows of ``C``.
    """

    def __init__(self, solver: str, n: int, n_in: int) -> None:
        import qpsolvers
        import qpsolvers.warnings

        self._qpsolvers, self.solver = qpsolvers, solver
        self.iterations = 0
        self.polished = 0

    def solve(
        self,
        H: np.ndarray,
        g: np.ndarray,
        C: np.ndarray,
        l: np.ndarray,  # noqa: E741
        u: np.ndarray,
        l_box: np.ndarray,
        u_box: np.ndarray,
    ) -> tuple[np.ndarray | None, str | None]:
        """The (polished) solution, or ``None`` with the reason it failed."""
        upper, lower = np.isfinite(u), np.isfinite(l)
        G = np.vstack([C[upper], -C[lower]])
        h = np.concatenate([u[upper], -l[lower]])
        problem = self._qpsolvers.Problem(H, g, G, h, lb=l_box, ub=u_box)
        with warnings.catch_warnings():  # dense on purpose (a sparse solver's conversion note),
            warnings.simplefilter("ignore", self._qpsolvers.warnings.SparseConversionWarning)
            warnings.simplefilter("ignore", PendingDeprecationWarning)  # OSQP's about its own API
            solution = self._qpsolvers.solve_problem(problem, solver=self.solver, **_ACCURACY.get(self.solver, {}))
        x = solution.x
        if not solution.found or x is None or not np.all(np.isfinite(x)):
            return None, f"{self.solver} (through qpsolvers) found no solution"
        stacked = np.vstack([C, np.eye(len(g))])
        polished = self.polish_point(
            H, g, stacked, np.concatenate([l, l_box]), np.concatenate([u, u_box]), np.asarray(x, dtype=float)
        )
        if polished is None:
            return np.asarray(x, dtype=float), None
        self.polished += 1
        return polished, None


#: Accuracy options of the solvers qpsolvers forwards them to (their own names): tight, so that
#: the polish finds the optimum's active set; a solver not listed runs with its defaults.
_ACCURACY: dict[str, dict[str, Any]] = {
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 100000},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
}


def qp_solver_names() -> list[str]:
    """Every ``qp_solver`` this machine has: the two driven directly, then qpsolvers' others."""
    import qpsolvers

    return [*QP_SOLVERS, *sorted(s for s in qpsolvers.available_solvers if s != "daqp")]


def make_qp(
    solver: str, n: int, n_in: int, eps_abs: float, max_iter: int, reuse_active_set: bool = True
) -> WarmQP | DaqpQP | QpsolversQP:
    """The QP backend named ``solver``: ``"proxsuite"`` (default), ``"daqp"``, or any other
    solver qpsolvers has installed (:func:`qp_solver_names`)."""
    if solver == "proxsuite":
        return WarmQP(n, n_in, eps_abs=eps_abs, max_iter=max_iter, reuse_active_set=reuse_active_set)
    if solver == "daqp":
        return DaqpQP(n, n_in, eps_abs=eps_abs, max_iter=max_iter)
    if solver in qp_solver_names():
        return QpsolversQP(solver, n, n_in)
    raise UnknownChoiceError("qp_solver", solver, qp_solver_names())
