"""The GHC's hand-written C (controllers/ghc_kernel.c) against the definition, term by term.

The reference here is the GHC's formula written directly: the numeric projectors
(``generalized_projectors``, checked against the projector identities in test_projectors.py)
and ``S = sum_i P_i (A_i^T A_i + w I)^-1 P_i^T``, ``c = sum_i P_i (A_i^T A_i + w I)^-1 A_i^T b_i``
by dense solves, not the kernel's Woodbury form nor its shared Gram-Schmidt; the kernel gives
the QP's ``(S + ridge)^-1`` and ``(S + ridge)^-1 c``, compared with ``numpy.linalg.solve``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from softprio_qp.controllers import GHCController
from softprio_qp.controllers.ghc import S_RIDGE, _inverse_terms
from softprio_qp.controllers.ghc_kernel import ghc_function, kernel_applies, kernel_inputs
from softprio_qp.controllers.projectors import generalized_projectors, pair_priority_matrix, ranked_pair_values
from softprio_qp.symbolic_qp import RecordedCall

W = 1e-4
#: Relative agreement with the dense solves (both carry the (|A|^2 + w) / w conditioning).
TOL = 1e-9


def _direct(jacobians: list[np.ndarray], rhs: list[np.ndarray], alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = jacobians[0].shape[1]
    projectors = generalized_projectors(jacobians, alpha, None, 1e-6)
    S, c = np.zeros((n, n)), np.zeros(n)
    for P, A, b in zip(projectors, jacobians, rhs):
        H = A.T @ A + W * np.eye(n)
        S += P @ np.linalg.solve(H, P.T)
        c += P @ np.linalg.solve(H, A.T @ b)
    S += S_RIDGE * np.trace(S) / n * np.eye(n)
    return np.linalg.inv(S), np.linalg.solve(S, c)


def _kernel(jacobians: list[np.ndarray], rhs: list[np.ndarray], alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = jacobians[0].shape[1]
    spanning = tuple(A.shape == (n, n) and np.array_equal(A, np.eye(n)) for A in jacobians)
    kernel = ghc_function(tuple(A.shape[0] for A in jacobians), spanning, n, W, 1e-6, S_RIDGE)
    rows = np.hstack([A.T for A, full in zip(jacobians, spanning) if not full])
    S, c = kernel(rows, np.concatenate(rhs), alpha)
    return np.asarray(S), np.asarray(c).ravel()


def _agree(jacobians: list[np.ndarray], rhs: list[np.ndarray], alpha: np.ndarray) -> None:
    S, c = _direct(jacobians, rhs, alpha)
    S_k, c_k = _kernel(jacobians, rhs, alpha)
    assert np.abs(S_k - S).max() <= TOL * np.abs(S).max()
    assert np.abs(c_k - c).max() <= TOL * np.abs(c).max()
    assert np.array_equal(S_k, S_k.T)


def _stack(rng: np.random.Generator, n: int, heights: list[int]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Tasks of ``heights`` rows (``n``: the identity, a posture task)."""
    jacobians = [np.eye(n) if h == n else rng.normal(size=(h, n)) for h in heights]
    return jacobians, [rng.normal(size=h) for h in heights]


@pytest.mark.parametrize("seed", range(4))
def test_a_dozen_tasks_ranked_or_paired_match_the_definition(seed: int) -> None:
    """The iCub's shape (20 joints, ten 2-3-row tasks, two posture-like ones): the ranking
    parametrisation (orders that share their beginnings) and free pair values (orders of their
    own), with and without activations."""
    rng = np.random.default_rng(seed)
    heights = [3, 3, 3, 3, 3, 2, 3, 3, 3, 3, 20, 20]
    jacobians, rhs = _stack(rng, 20, heights)
    nt = len(heights)
    if seed % 2 == 0:
        values = np.array(ranked_pair_values(list(rng.uniform(0.05, 0.95, nt))))
    else:
        values = rng.uniform(0.0, 1.0, nt * (nt - 1) // 2)
    activations = rng.uniform(0.0, 0.5, nt) if seed >= 2 else None
    _agree(jacobians, rhs, pair_priority_matrix(values, nt, activations))


def test_ties_saturated_priorities_and_dependent_rows() -> None:
    """Priorities of exactly 0, 1/2 and 1 (sorting ties by index), a task repeating another's
    rows and a zero row (both dropped by the rank rule), more rows than joints."""
    rng = np.random.default_rng(7)
    n = 7
    jacobians, rhs = _stack(rng, n, [3, 3, 2, 4, n])
    jacobians[1] = np.vstack([jacobians[0][:2], np.zeros(n)])  # dependent on task 0, and a zero row
    values = np.array([1.0, 0.5, 0.0, 0.5, 1.0, 0.5, 0.0, 1.0, 0.5, 0.5])
    for activations in (None, np.array([0.0, 0.5, 1.0, 0.0, 0.25])):
        _agree(jacobians, rhs, pair_priority_matrix(values, len(jacobians), activations))


def test_an_arm_without_a_posture_task() -> None:
    rng = np.random.default_rng(3)
    jacobians, rhs = _stack(rng, 6, [3, 2, 1])
    _agree(jacobians, rhs, pair_priority_matrix(rng.uniform(0.0, 1.0, 3), 3))


def test_kernel_applies_to_the_identity_metric_with_identity_or_free_rows() -> None:
    rows = ca.SX.sym("a", 2, 3)
    assert kernel_applies([rows, ca.SX.eye(3)], "identity")
    assert not kernel_applies([rows, ca.SX.eye(3)], "inertia")
    assert not kernel_applies([ca.SX.eye(3), ca.SX.eye(3)], "identity")  # nothing to orthonormalise
    assert not kernel_applies([rows, 2.0 * ca.SX.eye(3)], "identity")  # spans, but is not the identity


def test_a_differentiable_call_has_the_kernels_value_and_the_references_derivative() -> None:
    """:class:`RecordedCall`: the value is the C's, bit for bit; the derivative is the CasADi
    reference's, checked against central differences of the kernel itself."""
    kernel = ghc_function((2, 3), (False, True), 3, W, 1e-6, S_RIDGE)
    symbols, jacobians, rhs, priorities = kernel_inputs((2, 3), (False, True), 3)
    sums = GHCController()._symbolic_sums(jacobians, rhs, priorities, None)
    reference = ca.Function("reference", symbols, list(_inverse_terms(*sums)))
    call = RecordedCall(kernel, lambda: reference, [], [])
    x = ca.MX.sym("x", 6 + 5 + 4)
    args = [ca.reshape(x[:6], 3, 2), x[6:11], ca.reshape(x[11:], 2, 2)]
    S, c = call.call_mx(args, differentiable=True)
    loss = ca.sumsqr(S) + ca.sumsqr(c)
    f = ca.Function("f", [x], [loss, ca.gradient(loss, x)])
    plain = ca.Function("plain", [x], [ca.sumsqr(kernel(*args)[0]) + ca.sumsqr(kernel(*args)[1])])
    rng = np.random.default_rng(0)
    x0 = np.concatenate([rng.normal(size=11), [0.0, 0.3, 0.7, 0.0]])
    value, gradient = f(x0)
    assert float(value) == float(plain(x0))
    h = 1e-6
    for k in range(x0.size):
        step = np.zeros_like(x0)
        step[k] = h
        numeric = (float(plain(x0 + step)) - float(plain(x0 - step))) / (2 * h)
        assert abs(float(gradient[k]) - numeric) <= 1e-5 * max(1.0, abs(numeric))
