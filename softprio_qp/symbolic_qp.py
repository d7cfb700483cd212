"""QPs inside a symbolic control step: what a controller's symbolic form asks for, recorded.

A controller's symbolic form calls :meth:`SymbolicQP.solve` with a QP's matrices as CasADi
expressions and gets back a *symbol* for the solution, a symbol saying whether the QP failed,
and symbols for any expressions it wants to reuse after the QP (``carry``). It may call it
again with a QP built from earlier solutions (a strict hierarchy solves one QP per level). The
compiled engine (:mod:`softprio_qp.compiled.qp`) then cuts the step into functions around the
recorded QPs and solves each with DAQP in the generated code. A controller with alternatives
that each hold QPs (a strict hierarchy that switches between orders) asks for a *selection*
(:meth:`SymbolicQP.select`): each alternative becomes a function with its own chain of QPs, and
a switch on the alternative's index runs only that one. A step may also hand part of its work to
a hand-written function (:meth:`SymbolicQP.call`, the GHC's projector sums): generated code runs
it as written, and its derivative is that of a CasADi *reference* of the same outputs.

A QP has *failed* when its point is not finite or violates a bound by more than DAQP's own
primal tolerance (:data:`DAQP_PRIMAL_TOL`, absolute: a point it calls optimal may miss a bound
by that much) plus :data:`FEASIBILITY_TOL` relative to the largest of its point's rows and its
finite bounds (the scale its rounding grows with; a level of a strict hierarchy moves a little
from a point with rows of hundreds): the numeric QP controllers fail on the solver's status; in
the generated code there is no status to read, and an infeasible QP's point is the one that shows.

This module sits below the controllers and the compiled engine, which both use it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import casadi as ca

from .errors import ConfigurationError

Symbolic = TypeVar("Symbolic", ca.SX, ca.MX)

#: A QP whose point violates a bound by more than DAQP_PRIMAL_TOL + this (times 1 + the largest
#: of its point's rows and its finite bounds) has failed.
FEASIBILITY_TOL = 1e-6
#: DAQP's primal feasibility tolerance (its ``DEFAULT_PRIM_TOL``, absolute), which the point of a
#: solved QP meets.
DAQP_PRIMAL_TOL = 1e-6
#: Bounds beyond this magnitude are infinite for DAQP.
INFINITE = 1e20
#: Proximal weight of the KKT system that differentiates a QP's solution (its relative effect
#: on the derivative is of this order).
KKT_REGULARISATION = 1e-10


@dataclass
class RecordedQP:
    """One QP of a step: its data (SX), and the symbols standing for its results."""

    inputs: list[ca.SX]
    solution: ca.SX
    failed: ca.SX
    carry: list[ca.SX] = field(default_factory=list)
    carried: list[ca.SX] = field(default_factory=list)

    def solver(self, index: int) -> ca.Function:
        """The DAQP conic of this QP's dimensions (dense)."""
        H, _, C = self.inputs[:3]
        # a failed QP is judged by its point (solve_mx), as in the generated code: no exception
        return ca.conic(
            f"softprio_qp{index}",
            "daqp",
            {"h": ca.Sparsity.dense(*H.shape), "a": ca.Sparsity.dense(*C.shape)},
            {"error_on_fail": False},
        )

    def solve_mx(self, inputs: Sequence[ca.MX], index: int, differentiable: bool = False) -> tuple[ca.MX, ca.MX]:
        """The solution and the failure flag in an MX graph, from the QP's data; with
        ``differentiable``, a solution whose derivative is the implicit one at its active set
        (:func:`differentiable_solution`)."""
        H, g, C, lower, upper, lbx, ubx = inputs
        solution = self.solver(index)(h=H, g=g, a=C, lba=lower, uba=upper, lbx=lbx, ubx=ubx)
        x = solution["x"]
        if differentiable:
            x = differentiable_solution(inputs, x, solution["lam_a"], solution["lam_x"])
        cx = ca.mtimes(C, x)
        violation = ca.mmax(ca.vertcat(lbx - x, x - ubx, lower - cx, cx - upper))
        bounds = finite_magnitudes(ca.vertcat(lbx, ubx, lower, upper))
        scale = 1 + ca.mmax(ca.vertcat(ca.fabs(ca.vertcat(x, cx)), bounds))
        failed = ca.logic_not(violation <= DAQP_PRIMAL_TOL + FEASIBILITY_TOL * scale)  # NaN fails too
        return x, failed


def finite_magnitudes(values: Symbolic, infinite: float = INFINITE) -> Symbolic:
    """``|values|`` (SX or MX), with the absent bounds (at ``infinite`` or beyond, :data:`INFINITE`
    once a QP's data are clipped) as zero: the scale of a QP's finite bounds."""
    magnitudes = ca.fabs(values)
    finite: Symbolic = ca.if_else(magnitudes < 0.5 * infinite, magnitudes, 0.0)
    return finite


def differentiable_solution(inputs: Sequence[ca.MX], x: ca.MX, lam_a: ca.MX, lam_x: ca.MX) -> ca.MX:
    """DAQP's solution ``x`` with the derivative of the QP's solution with respect to its data.

    Held at the active set DAQP found (the bounds whose multipliers are not zero, and every
    equality row), the solution is that of an equality-constrained QP, a linear KKT system
    whose solution is differentiable in the data; its derivative is the implicit derivative of
    the QP's solution wherever the active set does not change under a small change of the data
    (strictly complementary, linearly independent active rows). The value returned is DAQP's
    ``x`` itself (``x + (k - stop_diff(k))`` with ``k`` the KKT solution), so a differentiable step
    computes exactly what the plain one does. At an active-set switch the derivative is a
    one-sided one: the fitness is continuous there but has a kink. A tiny proximal term
    (:data:`KKT_REGULARISATION`) keeps the system solvable when active rows are dependent.
    """
    H, g, C, lower, upper, lbx, ubx = inputs
    n = int(g.shape[0])
    rows = ca.vertcat(C, ca.MX.eye(n))
    low, up = ca.vertcat(lower, lbx), ca.vertcat(upper, ubx)
    held = ca.stop_diff(ca.vertcat(x, lam_a, lam_x), 1)  # one call: DAQP's outputs are read together
    point, lam = held[:n], held[n:]
    active = ca.logic_or(ca.fabs(lam) > 0, low == up)
    bound = ca.if_else(active, ca.if_else(lam < 0, low, up), 0)
    kkt = ca.blockcat(
        [
            [H + KKT_REGULARISATION * ca.MX.eye(n), rows.T],
            [ca.mtimes(ca.diag(active), rows), ca.diag(1 - active) - KKT_REGULARISATION * ca.diag(active)],
        ]
    )
    solved = ca.solve(kkt, ca.vertcat(-g + KKT_REGULARISATION * point, bound))[:n]
    return point + (solved - ca.stop_diff(solved, 1))  # exactly DAQP's point, in value


@dataclass
class RecordedCall:
    """A hand-written function of the step (C that CasADi generates as written, and runs
    in-process compiled), with a CasADi *reference* of the same outputs: the derivative of the
    call is the reference's."""

    function: ca.Function
    reference: Callable[[], ca.Function] | None  # built when a derivative is asked for
    inputs: list[ca.SX]
    outputs: list[ca.SX]

    def call_mx(self, inputs: Sequence[ca.MX], differentiable: bool = False) -> list[ca.MX]:
        """The outputs in an MX graph; with ``differentiable``, the function's value with the
        reference's derivative (``stop_diff(f) + (r - stop_diff(r))``: exactly the function's
        value; CasADi would otherwise differentiate the C by finite differences as well)."""
        values = list(self.function.call(list(inputs)))  # a list whatever the number of outputs
        if not differentiable or self.reference is None:  # None: a CasADi function, its own derivative
            return values
        reference = self.reference().call(list(inputs))
        return [ca.stop_diff(v, 1) + (r - ca.stop_diff(r, 1)) for v, r in zip(values, reference)]


@dataclass
class Selection:
    """A choice between alternatives of the step, each with QPs of its own: only the alternative
    ``index`` picks runs (a switch in the generated code)."""

    index: ca.SX
    branches: list[tuple[SymbolicQP, list[ca.SX]]]
    symbols: list[ca.SX]


class SymbolicQP:
    """Records the QPs a controller's symbolic form asks for, in the order it asks."""

    def __init__(self) -> None:
        self.events: list[RecordedQP | RecordedCall | Selection] = []
        self._reported: Any = None

    @property
    def problems(self) -> list[RecordedQP]:
        """The QPs asked for outside any selection."""
        return [e for e in self.events if isinstance(e, RecordedQP)]

    @property
    def used(self) -> bool:
        """Whether the step holds a QP or a call (in a selection's alternatives too): whether it
        must be cut around them."""
        return any(not isinstance(e, Selection) or any(b.used for b, _ in e.branches) for e in self.events)

    def select(self, index: Any, branches: Sequence[Callable[[SymbolicQP], list[ca.SX]]]) -> list[ca.SX]:
        """Alternatives of which only one runs per step: each ``branch(qp)`` builds its outputs
        (its own QPs through the ``qp`` it is given, from the step's inputs and kinematics); the
        returned symbols stand for the outputs of alternative ``index`` (an expression of the
        step's inputs, 0 .. len - 1). Every alternative must give outputs of the same shapes."""
        recorded = []
        for build in branches:
            sub = SymbolicQP()
            recorded.append((sub, [ca.densify(ca.SX(o)) for o in build(sub)]))
        shapes = [[o.shape for o in outs] for _, outs in recorded]
        if any(shape != shapes[0] for shape in shapes):
            raise ConfigurationError(f"the alternatives of a selection give outputs of other shapes: {shapes}")
        k = len(self.events)
        symbols = [ca.SX.sym(f"selected{k}_{i}", *shape) for i, shape in enumerate(shapes[0])]
        self.events.append(Selection(ca.densify(ca.SX(index)), recorded, symbols))
        return symbols

    def report(self, failed: Any) -> None:
        """Say which failure the step reports (an expression of the failure symbols), when not
        every QP counts (a controller that solves several alternatives and uses one)."""
        self._reported = failed

    @property
    def failed(self) -> Any:
        """True when the step failed: what :meth:`report` said, else when any QP failed."""
        if self._reported is not None:
            return self._reported
        flags = [p.failed for p in self.problems]
        if not flags:
            return ca.SX(0)
        result: Any = flags[0]
        for flag in flags[1:]:
            result = ca.logic_or(result, flag)
        return result

    def call(
        self, function: ca.Function, reference: Callable[[], ca.Function] | None, inputs: Sequence[ca.SX]
    ) -> list[ca.SX]:
        """``function(*inputs)``, run as written in generated code, differentiated as
        ``reference()(*inputs)`` (``reference`` builds a CasADi function of the same inputs and
        outputs, when a derivative is asked for; ``None`` for a CasADi function, which CasADi
        differentiates itself). Its outputs reach a QP asked for after it as they are, without a
        copy through the step's stages. Returns symbols standing for its outputs."""
        k = len(self.events)
        data = [ca.densify(ca.SX(v)) for v in inputs]
        outputs = [ca.SX.sym(f"call{k}_{i}", *function.size_out(i)) for i in range(function.n_out())]
        self.events.append(RecordedCall(function, reference, data, outputs))
        return outputs

    def solve(
        self,
        H: ca.SX,
        g: ca.SX,
        C: ca.SX,
        lower: ca.SX,
        upper: ca.SX,
        lbx: ca.SX | ca.DM,
        ubx: ca.SX | ca.DM,
        carry: Sequence[ca.SX] = (),
    ) -> tuple[ca.SX, ca.SX, list[ca.SX]]:
        """``argmin 1/2 x'Hx + g'x  s.t.  lower <= C x <= upper, lbx <= x <= ubx``.

        The data may depend on the solutions of the QPs asked for before.

        Returns:
            ``(x, failed, carry)``: symbols standing for the solution, for its failure flag, and
            for each expression of ``carry`` (use them after the QP instead of the expressions).
        """
        k = len(self.events)

        def clip(v: ca.SX | ca.DM) -> ca.SX:
            return ca.fmin(ca.fmax(ca.densify(ca.SX(v)), -INFINITE), INFINITE)

        inputs = [ca.densify(ca.SX(H)), ca.densify(ca.SX(g)), ca.densify(ca.SX(C))]
        inputs += [clip(v) for v in (lower, upper, lbx, ubx)]
        carried = [ca.densify(ca.SX(c)) for c in carry]
        problem = RecordedQP(
            inputs,
            ca.SX.sym(f"x_qp{k}", int(g.shape[0])),
            ca.SX.sym(f"qp_failed{k}"),
            carried,
            [ca.SX.sym(f"carry{k}_{i}", *c.shape) for i, c in enumerate(carried)],
        )
        self.events.append(problem)
        return problem.solution, problem.failed, list(problem.carried)
