"""One QP inside a compiled control step, solved by DAQP in the generated code.

A controller's symbolic form calls :meth:`SymbolicQP.solve` with the QP's matrices as CasADi
expressions and gets back a *symbol* for the solution, a symbol saying whether the QP failed,
and symbols for any expressions it wants to reuse after the QP (``carry``). The engine then
cuts the step in two SX functions around the QP — before it (assemble the QP, compute the
kinematics once) and after it (torques, integration, accounting) — and joins them in one MX
function through ``casadi.conic(..., "daqp", ...)``:

    before(x) -> H, g, C, l, u, lbx, ubx, carry, kinematics
    x_qp = DAQP(H, g, C, l, u, lbx, ubx)
    after(x, kinematics, x_qp, failed, carry) -> next state

A QP has *failed* when its point is not finite or violates a bound by more than
:data:`FEASIBILITY_TOL` (relative): the numeric QP controllers fail on the solver's status; here
the generated code has no status to read, and an infeasible QP's point is the one that shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca

from ..errors import ConfigurationError

#: A QP whose point violates a bound by more than this (times 1 + its largest row) has failed.
FEASIBILITY_TOL = 1e-6
#: Bounds beyond this magnitude are infinite for DAQP.
INFINITE = 1e20


class SymbolicQP:
    """Records the QP a controller's symbolic form asks for (at most one per step)."""

    def __init__(self) -> None:
        self.inputs: list[ca.SX] | None = None
        self.solution: ca.SX | None = None
        self.failed: ca.SX | None = None
        self.carry: list[ca.SX] = []
        self.carried: list[ca.SX] = []

    @property
    def used(self) -> bool:
        """Whether the step holds a QP."""
        return self.inputs is not None

    def solve(
        self,
        H: ca.SX,
        g: ca.SX,
        C: ca.SX,
        lower: ca.SX,
        upper: ca.SX,
        lbx: ca.SX,
        ubx: ca.SX,
        carry: Sequence[ca.SX] = (),
    ) -> tuple[ca.SX, ca.SX, list[ca.SX]]:
        """``argmin 1/2 x'Hx + g'x  s.t.  lower <= C x <= upper, lbx <= x <= ubx``.

        Returns:
            ``(x, failed, carry)``: symbols standing for the solution, for its failure flag, and
            for each expression of ``carry`` (use them after the QP instead of the expressions).
        """
        if self.used:
            raise ConfigurationError("a compiled control step holds at most one QP")
        n = int(g.shape[0])

        def clip(v: ca.SX) -> ca.SX:
            return ca.fmin(ca.fmax(ca.densify(ca.SX(v)), -INFINITE), INFINITE)

        self.inputs = [
            ca.densify(ca.SX(H)),
            ca.densify(ca.SX(g)),
            ca.densify(ca.SX(C)),
            clip(lower),
            clip(upper),
            clip(lbx),
            clip(ubx),
        ]
        self.solution = ca.SX.sym("x_qp", n)
        self.failed = ca.SX.sym("qp_failed")
        self.carry = [ca.densify(ca.SX(c)) for c in carry]
        self.carried = [ca.SX.sym(f"carry{i}", *c.shape) for i, c in enumerate(self.carry)]
        return self.solution, self.failed, list(self.carried)

    def solver(self) -> ca.Function:
        """The DAQP conic of this QP's dimensions (dense)."""
        assert self.inputs is not None
        H, _, C = self.inputs[:3]
        return ca.conic("softprio_qp", "daqp", {"h": ca.Sparsity.dense(*H.shape), "a": ca.Sparsity.dense(*C.shape)})

    def solve_mx(self, inputs: list[ca.MX]) -> tuple[ca.MX, ca.MX]:
        """The solution and the failure flag in an MX graph, from the QP's inputs."""
        H, g, C, lower, upper, lbx, ubx = inputs
        x = self.solver()(h=H, g=g, a=C, lba=lower, uba=upper, lbx=lbx, ubx=ubx)["x"]
        cx = ca.mtimes(C, x)
        violation = ca.mmax(ca.vertcat(lbx - x, x - ubx, lower - cx, cx - upper))
        scale = 1 + ca.mmax(ca.fabs(ca.vertcat(x, cx)))
        failed = ca.logic_not(violation <= FEASIBILITY_TOL * scale)  # NaN fails too
        return x, failed


def split_step(qp: SymbolicQP, skin: Any, head: list[ca.SX], outputs: list[ca.SX], name: str) -> ca.Function:
    """The MX step function around ``qp`` (see the module text).

    Args:
        qp: The recorded QP.
        skin: The step's :class:`~softprio_qp.symbolic.SymbolicKinematics`.
        head: The step's inputs (state, data, priority parameters, parameters).
        outputs: The step's outputs, in terms of the inputs, the kinematics placeholders, the QP's
            solution and failure symbols and the carried symbols.
        name: Function name.
    """
    assert qp.inputs is not None and qp.solution is not None and qp.failed is not None
    holders = skin.placeholders
    before_out = skin.substitute(qp.inputs + qp.carry) + skin.expressions
    before = ca.Function(f"{name}_before", head, before_out, {"cse": True})
    after = ca.Function(f"{name}_after", head + holders + [qp.solution, qp.failed] + qp.carried, outputs, {"cse": True})
    mx_head = [ca.MX.sym(f"in{i}", *h.shape) for i, h in enumerate(head)]
    values = before(*mx_head)
    n_qp, n_carry = len(qp.inputs), len(qp.carry)
    x, failed = qp.solve_mx(list(values[:n_qp]))
    carried = list(values[n_qp : n_qp + n_carry])
    kinematics = list(values[n_qp + n_carry :])
    result = after(*mx_head, *kinematics, x, failed, *carried)
    return ca.Function(name, mx_head, list(result))
