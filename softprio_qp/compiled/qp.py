"""QPs inside a compiled control step, solved by DAQP in the generated code.

A controller's symbolic form records its QPs on a :class:`~softprio_qp.symbolic_qp.SymbolicQP`.
The engine then cuts the step into SX functions around the QPs — the first stage computes the
kinematics once and the first QP's data, each later stage the next QP's data from the
solutions so far, the last one the torques, the integration and the accounting — and joins
them in one MX function through ``casadi.conic(..., "daqp", ...)`` (a hand-written call, the same
way: its inputs from what is known, its outputs known after it):

    stage0(x) -> QP_0 data, carry_0, kinematics
    x_0 = DAQP(QP_0 data)
    stage1(x, kinematics, x_0, carry_0) -> QP_1 data, carry_1          (and so on)
    after(x, kinematics, x_0 .. x_k, failed_0 .. failed_k, carries) -> next state

A selection's alternatives each become a function with their own chain, switched on the index.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from ..symbolic_qp import RecordedCall, RecordedQP, SymbolicQP


def split_step(
    qp: SymbolicQP, skin: Any, head: list[ca.SX], outputs: list[ca.SX], name: str, differentiable: bool = False
) -> ca.Function:
    """The MX step function around the QPs of ``qp`` (see the module text).

    Args:
        qp: The recorded QPs (and selections between alternatives).
        skin: The step's :class:`~softprio_qp.symbolic.SymbolicKinematics`.
        head: The step's inputs (state, data, priority parameters, parameters).
        outputs: The step's outputs, in terms of the inputs, the kinematics placeholders, the QPs'
            solution and failure symbols, the carried and the selected symbols.
        name: Function name.
        differentiable: Give every QP's solution its derivative (:func:`differentiable_solution`;
            for the gradient, it costs a KKT solve per QP).
    """
    mx_head = [ca.MX.sym(f"in{i}", *h.shape) for i, h in enumerate(head)]
    stage0 = ca.Function(f"{name}_kinematics", head, skin.expressions, {"cse": True})
    kinematics = list(stage0(*mx_head)) if skin.expressions else []
    known, known_mx = _chain(qp, [*head, *skin.placeholders], [*mx_head, *kinematics], name, differentiable)
    after = ca.Function(f"{name}_after", known, outputs, {"cse": True})
    return ca.Function(name, mx_head, list(after(*known_mx)))


def _chain(
    qp: SymbolicQP, known: list[ca.SX], known_mx: list[ca.MX], name: str, differentiable: bool
) -> tuple[list[ca.SX], list[ca.MX]]:
    """Append every event of ``qp`` to the graph: a QP's data from what is known, then its
    solution; a selection's alternatives as functions of what is known, switched by its index.
    Returns what is known after them, as symbols and as their MX values."""
    known, known_mx = list(known), list(known_mx)
    for k, event in enumerate(qp.events):
        tag = f"{name}_{k}"
        if isinstance(event, RecordedQP):
            out = _stage(f"{tag}_data", known, known_mx, event.inputs + event.carry)
            x, failed = event.solve_mx(out[: len(event.inputs)], k, differentiable)
            known += [event.solution, event.failed, *event.carried]
            known_mx += [x, failed, *out[len(event.inputs) :]]
            continue
        if isinstance(event, RecordedCall):
            data = _stage(f"{tag}_data", known, known_mx, event.inputs)
            known += event.outputs
            known_mx += event.call_mx(data, differentiable)
            continue
        index = ca.Function(f"{tag}_index", known, [event.index])(*known_mx)
        alternatives = []
        for b, (sub, outs) in enumerate(event.branches):
            inputs = [ca.MX.sym(f"k{i}", *s.shape) for i, s in enumerate(known)]
            sub_known, sub_mx = _chain(sub, known, inputs, f"{tag}_alt{b}", differentiable)
            result = ca.Function(f"{tag}_alt{b}_out", sub_known, outs, {"cse": True})(*sub_mx)
            alternatives.append(ca.Function(f"{tag}_alt{b}", inputs, list(result)))
        switch = ca.Function.conditional(f"{tag}_switch", alternatives[:-1], alternatives[-1])
        known += event.symbols
        known_mx += list(switch(index, *known_mx))
    return known, known_mx


def _stage(name: str, known: list[ca.SX], known_mx: list[ca.MX], outputs: list[ca.SX]) -> list[ca.MX]:
    """The MX values of ``outputs`` (SX in terms of ``known``): one that is a known symbol itself
    (a QP's data that a call computed, a carried matrix) is that symbol's MX value, passed on as
    it is; the others come from one SX function of the known (written element by element in the
    generated code: passing a 112 x 48 matrix through a stage cost 5376 lines of C)."""
    same = [_known_index(o, known) for o in outputs]
    computed = [o for o, i in zip(outputs, same) if i is None]
    values = iter(ca.Function(name, known, computed, {"cse": True}).call(known_mx) if computed else [])
    return [known_mx[i] if i is not None else next(values) for i in same]


def _known_index(expression: ca.SX, known: list[ca.SX]) -> int | None:
    """The index of the known symbol ``expression`` is, or ``None``."""
    if not expression.is_valid_input() or expression.numel() == 0:
        return None
    for i, symbol in enumerate(known):
        if symbol.shape == expression.shape and symbol.nnz() == expression.nnz() and ca.is_equal(symbol, expression):
            return i
    return None
