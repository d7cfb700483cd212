"""The GHC's ``S`` and ``c`` as one hand-written C function inside the generated step.

:meth:`~softprio_qp.controllers.ghc.GHCController.symbolic_torques` needs, per step, ``S = sum_i
P_i H_i^-1 P_i^T`` and ``c = sum_i P_i H_i^-1 A_i^T b_i`` (the module note of
:mod:`~softprio_qp.controllers.ghc`). As CasADi expressions the projectors cannot sort: each task
orthonormalises every row in a rank-by-rank gather, and each ``P_i H_i^-1 P_i^T`` is a dense
product. At a dozen tasks on the iCub that was about 0.7 million operations a step, 80 % of it
(``docs/speed.md``). ``ghc_kernel.c`` does what the numeric form does: a real sort of each
task's priorities, one Gram-Schmidt per distinct order (orders that begin alike share the
vectors of their common beginning), a stop once the basis spans the space, and ``S`` from each
task's own rows (``P^2 - F F^T``, the ``U^T E U`` parts summed once per shared vector), then
``S^-1`` and ``S^-1 c`` (a Cholesky factor in loops: what the QP reads, the ridge included). It
is the identity metric's form; the inertia metric keeps the CasADi one.

CasADi takes the C as the body of a generated function (``casadi.Function.jit`` with ``jit``
off: it is compiled with the rest of the step, never on its own), so it has no derivative of its
own. It enters the step as a *call* (:meth:`~softprio_qp.symbolic_qp.SymbolicQP.call`) with the
CasADi form as its *reference*: the plain step runs the C, the gradient's differentiable step
runs the C for the value and takes the derivative of the reference (the two agree to rounding;
``tests/test_ghc_kernel.py``). Evaluated in-process (outside generated code) the call evaluates
the reference.
"""

from __future__ import annotations

import atexit
import functools
import os
import tempfile
from collections.abc import Sequence
from importlib import resources
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ConfigurationError
from ..toolchain import compiler

#: The C body (the constants are written above it).
SOURCE = "ghc_kernel.c"


def kernel_applies(jacobians: Sequence[ca.SX], metric: str) -> bool:
    """Whether the C form computes this stack: the identity metric, every task of rows that do
    not span the space or of the identity (a posture task), and at least one of the former."""
    if metric != "identity":
        return False
    n = jacobians[0].shape[1]
    spanning = [_identity(a, n) for a in jacobians]
    for a, is_identity in zip(jacobians, spanning):
        if not is_identity and a.is_constant() and int(np.linalg.matrix_rank(np.asarray(ca.DM(a)))) == n:
            return False  # spans the space but is not the identity: the CasADi form handles it
    return not all(spanning)


def _identity(a: ca.SX, n: int) -> bool:
    return bool(a.is_constant()) and a.shape == (n, n) and np.array_equal(np.asarray(ca.DM(a)), np.eye(n))


@functools.lru_cache(maxsize=32)
def ghc_function(
    heights: tuple[int, ...], spanning: tuple[bool, ...], nv: int, w: float, rank_tol: float, s_ridge: float
) -> ca.Function:
    """``(rows, b, alpha) -> (S^-1, S^-1 c)`` for tasks of ``heights`` rows (``spanning``: the
    identity), with ``S`` the sum of the module note plus its ridge, ``s_ridge`` times its mean
    eigenvalue: what the QP reads.

    ``rows`` (nv, rows of the non-spanning tasks) holds their rows as columns, task after task;
    ``b`` every task's right-hand side; ``alpha`` (nt, nt) the step's priority matrix."""
    nt = len(heights)
    first_row, b_first, column, offset = [], [], 0, 0
    for h, full in zip(heights, spanning):
        first_row.append(-1 if full else column)
        column += 0 if full else h
        b_first.append(offset)
        offset += h
    members = sum(1 for full in spanning if not full)
    own = [h for h, full in zip(heights, spanning) if not full]
    constants = (
        f"  enum {{ NT = {nt}, NV = {nv}, NM = {members}, NR = {column}, MAXH = {max(own)}, NPOOL = {nt * nv + 1} }};\n"
        f"  static const int first_row[NT] = {{{', '.join(map(str, first_row))}}};\n"
        f"  static const int heights[NT] = {{{', '.join(map(str, heights))}}};\n"
        f"  static const int b_first[NT] = {{{', '.join(map(str, b_first))}}};\n"
        f"  const casadi_real ghc_w = {float(w)!r}, rank_tol = {float(rank_tol)!r}, s_ridge = {float(s_ridge)!r};\n"
    )
    body = "{\n" + constants + _source() + "}\n"
    sparsity_in = [ca.Sparsity.dense(nv, column), ca.Sparsity.dense(offset), ca.Sparsity.dense(nt, nt)]
    sparsity_out = [ca.Sparsity.dense(nv, nv), ca.Sparsity.dense(nv)]
    names = (["rows", "b", "alpha"], ["S", "c"])  # S^-1 and S^-1 c, in the C's names
    return ca.Function.jit("softprio_ghc_kernel", body, *names, sparsity_in, sparsity_out, _jit_options())


def kernel_inputs(
    heights: Sequence[int], spanning: Sequence[bool], nv: int
) -> tuple[list[ca.SX], list[ca.SX], list[ca.SX], list[list[ca.SX]]]:
    """Symbols for the kernel's inputs ``(rows, b, alpha)`` and, from them, each task's rows
    (the identity where it spans), right-hand side and priorities: what a CasADi form of the same
    function reads."""
    nt = len(heights)
    columns = np.cumsum([0, *[0 if full else h for h, full in zip(heights, spanning)]])
    rows, b, alpha = (
        ca.SX.sym("rows", nv, int(columns[-1])),
        ca.SX.sym("b", int(sum(heights))),
        ca.SX.sym("alpha", nt, nt),
    )
    jacobians = [ca.SX.eye(nv) if full else rows[:, columns[i] : columns[i + 1]].T for i, full in enumerate(spanning)]
    starts = np.cumsum([0, *heights])
    rhs = [b[starts[i] : starts[i + 1]] for i in range(nt)]
    return [rows, b, alpha], jacobians, rhs, [[alpha[i, j] for j in range(nt)] for i in range(nt)]


def _jit_options() -> dict[str, Any]:
    """Compiled once in-process too (what an in-process evaluation runs), in a folder of this
    process's own, with the compiler the engine uses."""
    cc = compiler()
    if cc is None:
        raise ConfigurationError("the ghc's compiled form needs a C compiler (gcc, cc or clang, or $CC)")
    folder = _folder()
    shell = {"compiler": cc, "flags": ["-O2"], "directory": f"{folder}{os.sep}", "cleanup": False}
    return {
        "jit": True, "compiler": "shell", "jit_name": "softprio_ghc_kernel", "jit_cleanup": False, "jit_options": shell,
    }  # fmt: skip


@functools.cache
def _folder() -> str:
    """A private folder for the in-process build, removed when the process ends."""
    folder = tempfile.TemporaryDirectory(prefix="softprio_ghc_kernel-")
    atexit.register(folder.cleanup)
    return folder.name


@functools.cache
def _source() -> str:
    return resources.files(__package__).joinpath(SOURCE).read_text()
