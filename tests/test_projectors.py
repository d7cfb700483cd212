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


def test_sorted_set_coefficients_equal_the_enumerated_ones_ties_included():
    from softprio_qp.controllers.projectors import set_coefficients, sorted_set_coefficients, task_sets

    rng = np.random.default_rng(3)
    for nt in (2, 3, 5, 7):
        for trial in range(10):
            a = rng.uniform(0, 1, (nt, nt))
            if trial % 2:
                a = np.round(a, 1)  # ties
            sets = task_sets(nt)
            enumerated = set_coefficients(a, sets)
            for i, drops in enumerate(sorted_set_coefficients(a)):
                expected = {sets[s]: enumerated[i, s] for s in np.flatnonzero(enumerated[i] > 0)}
                got = dict(drops)
                assert got.keys() == expected.keys()
                assert all(abs(got[m] - expected[m]) < 1e-12 for m in got)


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
