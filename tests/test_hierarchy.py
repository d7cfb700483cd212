"""The strict hierarchy checked against independent derivations: each level against a general QP
solver in the full space (the higher levels' task accelerations as equality constraints), the
stated bounds against an LP, the elastic QP's slack against the LP of the least shortfall, and
the null-space bases' identities."""

from __future__ import annotations

import time

import numpy as np
import pytest
import qpsolvers
from scipy import sparse
from scipy.optimize import linprog

from softprio_qp import controllers, scenarios
from softprio_qp.controllers.base import as_torques
from softprio_qp.controllers.elastic import relax
from softprio_qp.controllers.hqp import level_terms
from softprio_qp.controllers.null_space import null_basis, symbolic_null_projector
from softprio_qp.controllers.qp_solvers import DaqpQP
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine
from softprio_qp.testing import prepare_step, random_state

#: The reference solver of the levels (an interior point method, neither DAQP's nor ProxSuite's
#: algorithm), at tight tolerances.
REFERENCE = {"solver": "clarabel", "tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}

#: The missions whose stated bounds the random states probe (the standard benchmark's arms).
ARMS = ["jaco-wall", "kuka-table", "panda-shelf", "iiwa-ball", "ur5-via"]


def step_at(engine, q, qd, step, schedule=0.5):
    """The hqp step at ``(q, qd)`` (``testing.prepare_step``): its torques record, the limits it
    was given (``lo, hi`` on ``qdd``, the inertia, the torque rows' sides) and the seconds its
    ``torques`` took."""
    prepare_step(engine, q, qd, step)
    kin, controller = engine.kin, engine.controller
    start = time.perf_counter()
    torques = as_torques(controller.torques(kin, engine.stack, np.array([schedule])))
    seconds = time.perf_counter() - start
    lo, hi = controller._bounds(kin)
    effort = np.asarray(engine.scenario.robot.effort_limit, dtype=float)
    return torques, lo, hi, kin.inertia, -effort - kin.bias, effort - kin.bias, seconds


def lp_feasible(lo, hi, mass, low, up) -> bool:
    """Whether some qdd meets the bounds and the torque rows (HiGHS, an LP: no QP solver)."""
    bounds = [(a if np.isfinite(a) else None, b if np.isfinite(b) else None) for a, b in zip(lo, hi)]
    res = linprog(
        np.zeros(len(lo)), A_ub=np.vstack([mass, -mass]), b_ub=np.concatenate([up, -low]), bounds=bounds, method="highs"
    )
    return bool(res.status == 0)


@pytest.mark.parametrize("mission", ARMS)
def test_hqp_keeps_every_stated_bound_wherever_the_bounds_can_be_met(mission):
    """At random states (fast ones, where braking bounds bind), every state whose stated bounds an
    LP finds feasible gets an acceleration inside them; every other state is reported, naming the
    conflict."""
    engine = RolloutEngine(Problem.of(mission, "hqp"))
    robot = engine.scenario.robot
    rng = np.random.default_rng(7)
    feasible = 0
    for _ in range(60):
        q, qd = random_state(robot, rng, speed=1.0)
        torques, lo, hi, mass, low, up, _ = step_at(engine, q, qd, int(rng.integers(engine.scenario.n_steps)))
        qdd = np.linalg.solve(mass, torques.u - engine.kin.bias)
        scale = 1.0 + np.abs(np.concatenate([lo[np.isfinite(lo)], hi[np.isfinite(hi)]])).max()
        if lp_feasible(lo, hi, mass, low, up):
            feasible += 1
            assert torques.failure is None
            assert np.all(qdd >= lo - 1e-6 * scale) and np.all(qdd <= hi + 1e-6 * scale)
        else:
            assert torques.failure is not None and torques.failure.startswith("the limits conflict: joint ")
    assert feasible >= 30


def reference_levels(controller, stack, order, lo, hi, mass, low, up):
    """Each level of ``order`` solved in the full space by Clarabel (an interior point method):
    ``min |A_k qdd - b_k|^2 + eps |qdd - x_k|^2`` with every higher level's rows held at their
    accelerations (``A_j qdd = A_j x_k``, the rows' span from an SVD), the bounds and the torque
    rows."""
    w, nv = controller.regularization, mass.shape[0]
    x, points, above = np.zeros(nv), [], np.zeros((0, nv))
    for level in order:
        A, b = level_terms(stack, level)
        if above.shape[0]:
            _, sv, vt = np.linalg.svd(above)
            span = vt[: int(np.sum(sv > 1e-9 * sv[0]))]
        else:
            span = np.zeros((0, nv))
        if span.shape[0] == nv:
            break
        P = 2.0 * (A.T @ A + w * np.eye(nv))
        g = -2.0 * (A.T @ b + w * x)
        G = np.vstack([mass, -mass])
        h = np.concatenate([up, -low])
        y = qpsolvers.solve_qp(
            sparse.csc_matrix(P), g, sparse.csc_matrix(G), h,
            sparse.csc_matrix(span) if span.shape[0] else None, span @ x if span.shape[0] else None,
            lb=lo, ub=hi, **REFERENCE,
        )  # fmt: skip
        if y is None:
            return None  # the reference solver found no point (counted apart by the benchmark)
        x = np.asarray(y)
        points.append(x)
        above = np.vstack([above, A])
    return points


def levels_agree(ours, reference, stack, order, tol=1e-6, margin=1e-4) -> bool:
    """Whether every level is optimal against the reference: its task's residual
    ``|A_k qdd_k - b_k|`` no worse than the reference's by more than ``tol`` (relative), and every
    higher task's acceleration held: ``A_j qdd_k = A_j qdd_j`` within ``tol``. A residual may be better than
    the reference's by up to ``margin``: the levels hold a bound the level above ended on a
    hundredth of the solver's tolerance beyond it (``bounds.rounding_allowed``), which buys a
    stiff task up to 8e-6 of its residual here. (The points themselves may differ along
    directions no task sees, where only the regularisation ``eps |z|^2`` decides.)"""
    if len(ours) != len(reference):
        return False
    for k, (mine, theirs) in enumerate(zip(ours, reference)):
        A, b = level_terms(stack, order[k])
        residual, expected = np.linalg.norm(A @ mine - b), np.linalg.norm(A @ theirs - b)
        if not -margin * (1.0 + expected) <= residual - expected <= tol * (1.0 + expected):
            return False
        for j, earlier in zip(order[:k], ours[:k]):  # each higher level's acceleration, held exactly
            rows = level_terms(stack, j)[0]
            held = rows @ earlier
            if np.max(np.abs(rows @ mine - held)) > tol * (1.0 + np.abs(held).max()):
                return False
    return True


def levels_checked(engine, order, rng, states):
    """At ``states`` random states, every level of ``order`` against the full-space reference
    (asserted); the number of states compared (those whose step did not fail)."""
    controller, compared = engine.controller, 0
    for _ in range(states):
        q, qd = random_state(engine.scenario.robot, rng, speed=0.3)
        torques, lo, hi, mass, low, up, _ = step_at(engine, q, qd, int(rng.integers(engine.scenario.n_steps)))
        if torques.failure is not None:
            continue
        reference = reference_levels(controller, engine.stack, order, lo, hi, mass, low, up)
        assert reference is not None
        assert levels_agree(controller.last_levels, reference, engine.stack, order)
        compared += 1
    return compared


@pytest.mark.parametrize("mission", ["kuka-table", "jaco-wall"])
def test_each_level_is_the_optimum_of_the_full_space_problem_with_the_levels_above_held(mission):
    engine = RolloutEngine(Problem.of(mission, "hqp"))
    orders = engine.controller.resolve_orders(engine.tasks)
    order = orders[min(len(orders) // 2, len(orders) - 1)]  # the one the schedule 0.5 runs
    assert levels_checked(engine, order, np.random.default_rng(3), 12) >= 6


def test_a_level_of_several_tasks_is_the_optimum_of_their_stacked_rows():
    """jaco-wall with the end effector and link 4 sharing the first level: that level against
    the full-space reference of their stacked rows, the posture below it."""
    problem = Problem.of("jaco-wall", "hqp", controller_options={"orders": [[["end-effector", "link 4"], "posture"]]})
    engine = RolloutEngine(problem)
    [order] = engine.controller.resolve_orders(engine.tasks)
    assert [len(level) for level in order] == [2, 1]
    assert levels_checked(engine, order, np.random.default_rng(4), 8) >= 4


def test_a_compiled_level_of_several_tasks_follows_the_numpy_one():
    from softprio_qp.compiled.rollout import CasadiRollout

    scenario = scenarios.make("jaco-wall").with_horizon(1.0)
    options = {"orders": "end-effector + link 4 > posture;end-effector > link 4 + posture"}
    problem = Problem.of(scenario, controllers.for_scenario(scenario, "hqp", options), stop_on_violation=False)
    schedule = np.array([-6.0, 0.0, 6.0, 6.0, 6.0])  # both orders, the second from about 0.5 s
    reference = RolloutEngine(problem).run(schedule, detail=True)
    trajectory = CasadiRollout(problem).trajectory(schedule)
    np.testing.assert_allclose(trajectory["u"][: reference.steps], reference.u, atol=1e-6)


def test_the_elastic_slack_is_zero_when_the_limits_can_be_met_and_the_least_shortfall_otherwise():
    """Against the LP ``min sum(s)`` over the same rows (HiGHS)."""
    rng = np.random.default_rng(5)
    solver = DaqpQP(8, 12)
    seen = {True: 0, False: 0}
    for _ in range(40):
        n = 4
        root = rng.normal(size=(n, n))
        mass = root @ root.T + n * np.eye(n)
        centre = rng.normal(0.0, 15.0, n)
        lo, hi = centre - rng.uniform(0.0, 5.0, n), centre + rng.uniform(0.0, 5.0, n)
        bias, effort = rng.normal(0.0, 5.0, n), rng.uniform(20.0, 300.0, n)
        low, up = -effort - bias, effort - bias
        relaxation = relax(solver, lo, hi, mass, low, up)
        c = np.concatenate([np.zeros(n), np.ones(n)])
        eye, zero = np.eye(n), np.zeros((n, n))
        A_ub = np.block([[-eye, -eye], [eye, -eye], [mass, zero], [-mass, zero]])
        b_ub = np.concatenate([-lo, hi, up, -low])
        lp = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * n + [(0, None)] * n, method="highs")
        assert lp.status == 0
        feasible = lp.fun <= 1e-9 * (1.0 + np.abs(centre).max())
        seen[feasible] += 1
        assert relaxation.feasible == feasible
        np.testing.assert_allclose(relaxation.slack.sum(), lp.fun, atol=1e-6 * (1.0 + lp.fun))
        if feasible:
            assert np.all(relaxation.slack == 0.0)
    assert seen[True] >= 5 and seen[False] >= 5


#: A jaco-wall state (t, q (9), qd (6)) of `export --check-random` whose limits conflict: joint 1's
#: velocity limit asks qdd <= -55.3 rad/s^2, its torque limits allow -36.4.
CONFLICTING = [
    7.907565415049243, 0.9601757469969027, -0.27939673383728, 4.275416799846133, 2.763530999381535,
    -0.8952152479570681, 0.4456339976092098, 4.605810362229095, -0.4383546809661986, 0.898802077030879,
    1.1809370320743906, -0.35521000469528125, -0.8550146773732593, -0.8246891240416185, -0.14809366399531504,
    0.40016575002123184,
]  # fmt: skip


def test_the_compiled_hierarchy_runs_on_the_bounds_the_elastic_level_moved():
    """Where the limits conflict, both forms run the cascade under the moved bounds and send its
    torques. Moved by the slack alone, the bound and the torque limit enclosed a sliver a rounding
    wide that the generated code's DAQP called infeasible there (sending gravity compensation, 62
    N.m from the Python torques); moved by the tolerance more, the two agree to the elastic
    slack's rounding (measured 1.5e-5 N.m)."""
    from softprio_qp.compiled.control import ControlGraph
    from softprio_qp.kinematics import Kinematics
    from softprio_qp.policy import Policy
    from softprio_qp.symbolic import theta_of

    problem = Problem.of("jaco-wall", "hqp", controller_options={"regularization": 1e-4})
    policy, graph = Policy(problem, "manual"), ControlGraph(problem)
    function, _ = graph.control_function()
    t, q, qd = CONFLICTING[0], np.array(CONFLICTING[1:10]), np.array(CONFLICTING[10:])
    numeric = policy.torques(t, q, qd)
    assert numeric.failure is not None and "the limits conflict: joint 1" in numeric.failure
    state = np.concatenate([theta_of(problem.scenario.robot, q), qd])
    u, failed = (
        np.asarray(v).ravel() for v in function(state, graph.data[:, policy.step(t)], policy.params, graph.param_values)
    )
    assert failed[0] == 1.0  # reported: the stated limits could not all be met
    robot = problem.scenario.robot
    kin = Kinematics(robot)
    kin.update(q, qd)
    gravity = np.clip(kin.bias, -robot.effort_limit, robot.effort_limit)
    assert np.abs(numeric.u - gravity).max() > 10.0  # the hierarchy's torques, not the fallback
    np.testing.assert_allclose(u, numeric.u, rtol=0.0, atol=1e-4)


def test_the_null_space_bases_are_orthonormal_annihilate_the_rows_above_and_see_their_rank(rng):
    """Against the SVD: the basis spans what the rows leave free, also where they are dependent
    (the freed directions of a singular state), and the symbolic twin spans the same space."""
    import casadi as ca

    from softprio_qp.controllers.projectors import symbolic_orthonormalised

    nv = 7
    independent = rng.normal(size=(3, nv))
    singular = np.vstack([independent[:2], 2.0 * independent[0] - independent[1]])  # rank 2
    for rows, rank in ((independent, 3), (singular, 2)):
        basis = null_basis(rows, 1e-6)
        assert basis.shape == (nv, nv - rank)
        np.testing.assert_allclose(basis.T @ basis, np.eye(nv - rank), atol=1e-12)
        np.testing.assert_allclose(rows @ basis, 0.0, atol=1e-12)
        vt = np.linalg.svd(rows)[2]
        np.testing.assert_allclose(basis @ basis.T, vt[rank:].T @ vt[rank:], atol=1e-10)
        columns = symbolic_orthonormalised([], [ca.SX(ca.DM(r)) for r in rows], 1e-6)
        projector = np.asarray(ca.DM(ca.evalf(symbolic_null_projector(ca.horzcat(*columns)))))
        np.testing.assert_allclose(projector, basis @ basis.T, atol=1e-10)


def test_uf_qp_tells_conflicting_limits_from_a_false_solver_report(monkeypatch):
    engine = RolloutEngine(Problem.of("jaco-wall", "uf-qp"))
    robot, controller = engine.scenario.robot, engine.controller
    rng = np.random.default_rng(1)
    conflict = false_report = None
    for _ in range(40):
        q, qd = random_state(robot, rng, speed=1.0)
        prepare_step(engine, q, qd, 0)
        kin = engine.kin
        alpha = np.full(controller.profiles(len(engine.tasks)), 0.5)
        result = as_torques(controller.torques(kin, engine.stack, alpha))
        if result.failure is not None and conflict is None:
            conflict = result.failure
        if result.failure is None and false_report is None:
            with monkeypatch.context() as patch:
                patch.setattr(controller._qp, "solve", lambda *a: (None, "a solver's false report"))
                false_report = as_torques(controller.torques(kin, engine.stack, alpha)).failure
        if conflict and false_report:
            break
    assert conflict is not None and "the limits conflict: joint " in conflict and "limit asks qdd" in conflict
    assert false_report is not None and "a solver's false report; the solver reported a failure" in false_report
    assert "can all be met" in false_report
