"""Generalized projectors (GHC) against classical null-space projectors, by hypothesis."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softprio_qp.controllers import generalized_projectors, pair_priority_matrix


def _random_jacobians(rng, n, dims, deficient):
    jacobians = []
    for m in dims:
        J = rng.normal(size=(m, n))
        if deficient and m >= 2:
            J[-1] = J[0] * rng.normal() + (J[1] if m > 2 else 0.0)  # a dependent row
        jacobians.append(J)
    if deficient and len(jacobians) >= 2:
        jacobians[1][0] = jacobians[0][0]  # a row shared between tasks
    return jacobians


def _null_projector(J, metric=None):
    """I - J^+ J (identity metric) or I - M^-1 J^T (J M^-1 J^T)^+ J (inertia metric)."""
    n = J.shape[1]
    if metric is None:
        return np.eye(n) - np.linalg.pinv(J) @ J
    minv = np.linalg.inv(metric)
    return np.eye(n) - minv @ J.T @ np.linalg.pinv(J @ minv @ J.T) @ J


scenes = st.tuples(
    st.integers(0, 10_000),
    st.integers(4, 9),
    st.lists(st.integers(1, 4), min_size=2, max_size=4),
    st.booleans(),
)


@settings(max_examples=60, deadline=None)
@given(scene=scenes, use_inertia=st.booleans())
def test_binary_priorities_give_the_null_space_projector_of_the_higher_tasks(scene, use_inertia):
    seed, n, dims, deficient = scene
    rng = np.random.default_rng(seed)
    jacobians = _random_jacobians(rng, n, dims, deficient)
    nt = len(jacobians)
    order = rng.permutation(nt)  # order[0] is the highest priority
    rank = np.empty(nt, dtype=int)
    rank[order] = np.arange(nt)
    alpha = np.array([[1.0 if rank[j] < rank[i] else 0.0 for j in range(nt)] for i in range(nt)])
    inertia = None
    chol = None
    if use_inertia:
        B = rng.normal(size=(n, n))
        inertia = B @ B.T + n * np.eye(n)
        chol = np.linalg.cholesky(inertia).T  # upper R with M = R^T R
    projectors = generalized_projectors(jacobians, alpha, chol)
    for i in range(nt):
        higher = [jacobians[j] for j in range(nt) if alpha[i, j] == 1.0]
        expected = np.eye(n) if not higher else _null_projector(np.vstack(higher), inertia)
        np.testing.assert_allclose(projectors[i], expected, atol=1e-8)
        for j in range(nt):
            if alpha[i, j] == 1.0:
                np.testing.assert_allclose(jacobians[j] @ projectors[i], 0.0, atol=1e-8)
        if use_inertia:
            # dynamical consistency: P M^-1 is symmetric (P is self-adjoint in the M metric)
            weighted = projectors[i] @ np.linalg.inv(inertia)
            np.testing.assert_allclose(weighted, weighted.T, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(scene=scenes, alpha_seed=st.integers(0, 10_000))
def test_intermediate_priorities_interpolate_continuously(scene, alpha_seed):
    seed, n, dims, deficient = scene
    jacobians = _random_jacobians(np.random.default_rng(seed), n, dims, deficient)
    nt = len(jacobians)
    rng = np.random.default_rng(alpha_seed)
    pairs = rng.uniform(0.0, 1.0, nt * (nt - 1) // 2)
    base = generalized_projectors(jacobians, pair_priority_matrix(pairs, nt))
    step = 1e-6
    moved = generalized_projectors(jacobians, pair_priority_matrix(np.clip(pairs + step, 0, 1), nt))
    for p, q in zip(base, moved):
        assert np.max(np.abs(p - q)) <= 10 * step * nt  # Lipschitz in the priorities
    # P_i is affine in alpha_ij for a fixed order: the midpoint of two nearby values
    a = generalized_projectors(jacobians, pair_priority_matrix(np.clip(pairs - 1e-7, 0, 1), nt))
    b = generalized_projectors(jacobians, pair_priority_matrix(np.clip(pairs + 1e-7, 0, 1), nt))
    for p, x, y in zip(base, a, b):
        np.testing.assert_allclose(p, 0.5 * (x + y), atol=1e-9)


def test_ties_do_not_depend_on_the_order():
    rng = np.random.default_rng(3)
    jacobians = _random_jacobians(rng, 6, [3, 3, 2], True)
    alpha = np.array([[0.0, 0.4, 0.4], [0.6, 0.0, 0.2], [0.6, 0.8, 0.0]])
    swapped = [jacobians[0], jacobians[2], jacobians[1]]
    alpha_swapped = alpha[[0, 2, 1]][:, [0, 2, 1]]
    p = generalized_projectors(jacobians, alpha)
    q = generalized_projectors(swapped, alpha_swapped)
    np.testing.assert_allclose(p[0], q[0], atol=1e-10)


def test_full_deactivation_projects_out_the_task_itself():
    rng = np.random.default_rng(0)
    jacobians = _random_jacobians(rng, 6, [3, 2], False)
    alpha = pair_priority_matrix(np.array([0.0]), 2, activations=np.array([1.0, 0.0]))
    projectors = generalized_projectors(jacobians, alpha)
    np.testing.assert_allclose(jacobians[0] @ projectors[0], 0.0, atol=1e-10)


def _enumerated_projector(rows, weights, n):
    """``P_i = I - sum_S c_iS Q_S`` over every task set ``S``, ``c_iS = max(0, min_{j in S} a_ij -
    max_{j not in S} a_ij)``: the definition summed by parts, written without any sorting (an
    independent derivation; ``Q_S`` by an SVD, not by Gram-Schmidt)."""
    from itertools import combinations

    nt = len(rows)
    projector = np.eye(n)
    for k in range(1, nt + 1):
        for members in combinations(range(nt), k):
            low = min(weights[j] for j in members)
            high = max([weights[j] for j in range(nt) if j not in members], default=0.0)
            c = max(0.0, low - high)
            if c > 0.0:
                stacked = np.vstack([rows[j] for j in members])
                _, sv, vt = np.linalg.svd(stacked)
                basis = vt[: int(np.sum(sv > 1e-9 * sv.max()))]
                projector -= c * basis.T @ basis
    return projector


@pytest.mark.parametrize("posture", [False, True])
def test_sorted_projectors_equal_the_sum_over_task_sets_ties_included(posture):
    rng = np.random.default_rng(3)
    n = 7
    for nt in (2, 3, 5, 6):
        for trial in range(6):
            jacobians = [rng.normal(size=(int(m), n)) for m in rng.integers(1, 4, nt)]
            if posture:
                jacobians[trial % nt] = np.eye(n)  # a task that spans everything
            a = rng.uniform(0, 1, (nt, nt))
            if trial % 2:
                a = np.round(a, 1)  # ties
            projectors = generalized_projectors(jacobians, a)
            for i in range(nt):
                np.testing.assert_allclose(projectors[i], _enumerated_projector(jacobians, a[i], n), atol=1e-9)


@pytest.mark.parametrize("metric", ["identity", "inertia"])
def test_symbolic_projectors_equal_the_numeric_ones_at_a_dozen_tasks(metric):
    """The symbolic form sorts by comparisons, for any number of tasks: 12 tasks, ties, two tasks
    that span everything, both metrics."""
    import casadi as ca

    from softprio_qp.controllers.projectors import symbolic_generalized_projectors

    rng = np.random.default_rng(12)
    n, nt = 9, 12
    jacobians = [rng.normal(size=(int(m), n)) for m in rng.integers(1, 4, nt)]
    jacobians[4] = jacobians[9] = np.eye(n)
    a = np.round(rng.uniform(0, 1, (nt, nt)), 1)
    B = rng.normal(size=(n, n))
    inertia = B @ B.T + n * np.eye(n)
    chol = np.linalg.cholesky(inertia).T if metric == "inertia" else None
    expected = generalized_projectors(jacobians, a, chol)
    alpha = ca.SX.sym("alpha", nt, nt)
    chol_sym = ca.SX(ca.DM(chol)) if chol is not None else None
    symbolic = symbolic_generalized_projectors(
        [ca.SX(ca.DM(J)) for J in jacobians], [[alpha[i, j] for j in range(nt)] for i in range(nt)], chol_sym
    )
    value = ca.Function("p", [alpha], symbolic)(a)
    for p, q in zip(value, expected):
        np.testing.assert_allclose(np.asarray(p), q, atol=1e-9)


def test_a_ranking_gives_transitive_complementary_pairs_and_the_same_ghc_as_its_pairs(jaco_wall):
    from softprio_qp.controllers import for_scenario
    from softprio_qp.controllers.projectors import ranked_pair_values
    from softprio_qp.kinematics import Kinematics
    from softprio_qp.stack import TaskStack

    levels = [0.2, 0.5, 0.9]
    pairs = ranked_pair_values(levels)  # (0, 1), (0, 2), (1, 2): alpha_ij = priority of j over i
    assert pairs[0] > 0.5 and pairs[1] > pairs[0] and pairs[2] > 0.5
    assert ranked_pair_values([0.3, 0.3]) == [pytest.approx(0.5)]
    # alpha_ij = sigmoid(logit r_j - logit r_i)
    logit = np.log(np.array(levels) / (1 - np.array(levels)))
    assert pairs[1] == pytest.approx(1 / (1 + np.exp(-(logit[2] - logit[0]))))
    ranking = for_scenario(jaco_wall, "ghc", {"pairs": "ranking"})
    full = for_scenario(jaco_wall, "ghc")
    assert ranking.profiles(3) == 3 and ranking.profiles(12) == 12 and full.profiles(12) == 66
    kin = Kinematics(jaco_wall.robot)
    kin.update(jaco_wall.q0, np.zeros(6))
    for task in jaco_wall.tasks:
        task.reset(kin, jaco_wall.times)
    stack = TaskStack(jaco_wall.tasks, 6)
    stack.update(kin, 0)
    for c in (ranking, full):
        c.reset(jaco_wall.robot, jaco_wall.tasks, jaco_wall.dt)
    u_rank = ranking.torques(kin, stack, np.array(levels))
    u_full = full.torques(kin, stack, np.array(pairs))
    np.testing.assert_allclose(np.asarray(u_rank), np.asarray(u_full), atol=1e-9)
