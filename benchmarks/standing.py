"""The Talos on its feet: one control step of ``talos-table`` for each controller, timed.

Per control step, over the manual profile's episode (200 steps, two 6-D sole contacts, the hand,
centre of mass, angular momentum and posture tasks, torque and joint bounds), the median of
``--repeats`` episodes:

* ``controller``: the tasks' update and the controller's torques from the step's one pass of the
  dynamics (what TSID's ``computeProblemData`` + solve does);
* ``robot-step``: the whole step, the dynamics pass, the controller, the constrained dynamics of
  the simulator and the contact checks, the constraint log.

Both on the numpy backend, one core. Then each controller's compiled control step (the floating
base's kinematics and dynamics, the task rows, and ``uf``'s closed form on the contact-consistent
dynamics or the contact QP of ``uf-qp``, ``ghc`` and ``hqp`` in generated C, DAQP in it) at every
state of the same episode, called through ``ctypes``: its torques against the numeric ones, its
cost, and for ``uf-qp`` the cost of the step up to its QP; the same on ``icub-stand`` (the authors' iCub on
its feet, 35 degrees of freedom). For scale, TSID 1.10 takes about 220 us per control
step from Python on this kind of machine for a Talos with two 6-D sole contacts, CoM, hand and
posture tasks (issue 34; TSID is not on PyPI, so it is not run here). The size of ``uf-qp``'s QP
is printed beside it.

    python benchmarks/standing.py --json benchmarks/standing.json
"""

from __future__ import annotations

import argparse
import ctypes
import json
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from softprio_qp import scenarios
from softprio_qp.compiled.build import build_library
from softprio_qp.compiled.control import ControlGraph
from softprio_qp.controllers.base import as_torques
from softprio_qp.controllers.contact_qp import ContactQP
from softprio_qp.controllers.qp_solvers import DaqpQP
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine
from softprio_qp.symbolic import SymbolicKinematics, SymbolicRobot, theta_of
from softprio_qp.testing import prepare_step

MISSION = "talos-table"
#: The controllers whose control step compiles on contacts.
COMPILED = ("uf", "uf-qp", "ghc", "hqp")


class _Timed:
    """A controller's ``torques`` with the seconds of each call kept in :attr:`seconds`."""

    def __init__(self, torques: Any) -> None:
        self.inner, self.seconds = torques, []  # type: ignore[var-annotated]

    def __call__(self, *args: Any) -> Any:
        start = time.perf_counter()
        out = self.inner(*args)
        self.seconds.append(time.perf_counter() - start)
        return out


def time_controller(controller: str, repeats: int, mission: str = MISSION) -> dict[str, Any]:
    """Median microseconds per control step and per robot-step over ``repeats`` episodes."""
    engine = RolloutEngine(Problem.of(mission, controller))
    engine.run("manual")  # warm: imports, the QP solver's first call
    timed = _Timed(engine.controller.torques)
    engine.controller.torques = timed  # type: ignore[method-assign]
    update = _Timed(engine.stack.update)
    engine.stack.update = update  # type: ignore[method-assign]
    per_step, per_control, fitness = [], [], 0.0
    for _ in range(repeats):
        timed.seconds.clear()
        update.seconds.clear()
        start = time.perf_counter()
        result = engine.run("manual")
        per_step.append((time.perf_counter() - start) / result.steps)
        per_control.append((sum(timed.seconds) + sum(update.seconds)) / result.steps)
        fitness = result.fitness
    row = {
        "controller_us": 1e6 * float(np.median(per_control)),
        "robot_step_us": 1e6 * float(np.median(per_step)),
        "steps": result.steps,
        "feasible": bool(result.feasible),
        "fitness": fitness,
    }
    print(controller, {k: round(v, 1) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    return row


class _CompiledStep:
    """A generated control step called through its C interface (``ctypes``, the buffers set up
    once): what one call costs in C, without CasADi's Python layer."""

    def __init__(self, library: Path, name: str, sizes: list[int]) -> None:
        lib = ctypes.CDLL(str(library))
        self.fn = getattr(lib, name)
        counts = [ctypes.c_longlong() for _ in range(4)]  # casadi_int: long long
        getattr(lib, f"{name}_work")(*[ctypes.byref(c) for c in counts])
        n_arg, n_res, n_iw, n_w = (c.value for c in counts)
        getattr(lib, f"{name}_incref")()
        self.mem = getattr(lib, f"{name}_checkout")()
        self.inputs = [np.zeros(n) for n in sizes]
        self.u = np.zeros(2 * 64)
        self.failed = np.zeros(1)
        double_p = ctypes.POINTER(ctypes.c_double)
        self.arg = (double_p * n_arg)(*[x.ctypes.data_as(double_p) for x in self.inputs])
        outputs = [self.u.ctypes.data_as(double_p), self.failed.ctypes.data_as(double_p)][:n_res]
        self.res = (double_p * n_res)(*outputs)
        self.iw = (ctypes.c_longlong * max(1, n_iw))()
        self.w = (ctypes.c_double * max(1, n_w))()

    def __call__(self, *values: np.ndarray) -> np.ndarray:
        for buffer, value in zip(self.inputs, values):
            buffer[:] = value
        if self.fn(self.arg, self.res, self.iw, self.w, self.mem) != 0:
            raise RuntimeError("the compiled step returned an error")
        return self.u


def time_compiled(controller: str, repeats: int, optimise: str, mission: str = MISSION) -> dict[str, Any]:
    """The compiled control step, as the C export builds it (DAQP's workspace set up once and
    kept), at every state of ``uf-qp``'s manual episode (the controller's manual profile, or
    zeros where the mission has none): its torques against the numeric controller's at the same
    states, the median microseconds of one call over ``repeats`` passes (a ``ctypes`` call's own
    cost included, measured beside it) and of the numeric step at the same states, timed in turn
    (the dynamics pass, the tasks' rows and the controller's torques); for ``uf-qp``, also of the
    step up to its QP alone (``qp_data_us``: the rest is DAQP's)."""
    problem = Problem.of(mission, controller)
    engine = RolloutEngine(Problem.of(mission, controller))
    run = RolloutEngine(Problem.of(mission, "uf-qp")).run("manual")
    has_manual = problem.scenario.manual_for(controller, engine.n_params) is not None
    params = engine.resolve_params("manual") if has_manual else np.zeros(engine.n_params)
    graph = ControlGraph(problem)
    function, with_qp = graph.control_function()
    robot, nv = problem.scenario.robot, problem.scenario.robot.nv
    states = [np.concatenate([theta_of(robot, run.q[k]), run.qd[k]]) for k in range(run.steps)]
    alphas = engine.priorities.profile(params, engine.times)
    with tempfile.TemporaryDirectory() as cache:
        library, _, seconds = build_library(
            [function], "standing_step", Path(cache), optimise, with_qp, persistent=True
        )
        step = _CompiledStep(library, function.name(), [function.size1_in(i) for i in range(4)])
        error = max(
            float(
                np.abs(
                    step(x, graph.data[:, k], params, graph.param_values)[:nv] - _numeric(engine, run, k, alphas)
                ).max()
            )
            for k, x in enumerate(states)
        )
        passes, numeric = [], []
        for _ in range(repeats):  # the numeric step timed in turn with it: their ratio is the figure
            start = time.perf_counter()
            for k, x in enumerate(states):
                step(x, graph.data[:, k], params, graph.param_values)
            passes.append((time.perf_counter() - start) / len(states))
            numeric.append(_numeric_pass(engine, run, alphas))
        null = _ctypes_call_cost(step, states[0], graph, params)
        if controller != "uf-qp":  # one QP to take apart: uf-qp's
            return _row(controller, passes, numeric, None, None, null, error, seconds, optimise)
        data_fn = _qp_data_function(graph)
        data_lib, _, _ = build_library([data_fn], "standing_qp_data", Path(cache), optimise)
        data = _CompiledStep(data_lib, data_fn.name(), [data_fn.size1_in(i) for i in range(4)])
        data.u = np.zeros(data_fn.size1_out(0))
        data.res[0] = data.u.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        data_passes = []
        for _ in range(repeats):
            start = time.perf_counter()
            for k, x in enumerate(states):
                data(x, graph.data[:, k], params, graph.param_values)
            data_passes.append((time.perf_counter() - start) / len(states))
    daqp = _daqp_python_us(engine, run, params)
    return _row(controller, passes, numeric, float(np.median(data_passes)), daqp, null, error, seconds, optimise)


def _numeric(engine: RolloutEngine, run: Any, k: int, alphas: np.ndarray) -> np.ndarray:
    """The numeric controller's torques at the episode's state ``k``, as a rollout has them."""
    prepare_step(engine, run.q[k], run.qd[k], k)
    return as_torques(engine.controller.torques(engine.kin, engine.stack, alphas[k])).u


def _numeric_pass(engine: RolloutEngine, run: Any, alphas: np.ndarray) -> float:
    """Microseconds per state of the numeric step over the episode's states: the dynamics pass,
    the tasks' rows and the controller's torques (the tasks' references set once, before)."""
    prepare_step(engine, run.q[0], run.qd[0], 0)
    kin, stack, controller = engine.kin, engine.stack, engine.controller
    start = time.perf_counter()
    for k in range(run.steps):
        kin.update(run.q[k], run.qd[k])
        stack.update(kin, k)
        controller.torques(kin, stack, alphas[k])
    return 1e6 * (time.perf_counter() - start) / run.steps


def _row(
    controller: str,
    passes: list[float],
    numeric: list[float],
    data: float | None,
    daqp: float | None,
    null: float,
    error: float,
    seconds: float,
    optimise: str,
) -> dict[str, Any]:
    row = {
        "step_us": 1e6 * float(np.median(passes)),
        "numeric_step_us": float(np.median(numeric)),
        "qp_data_us": None if data is None else 1e6 * data,
        "daqp_python_us": daqp,
        "ctypes_call_us": 1e6 * null,
        "max_abs_torque_error_Nm": error,
        "compile_s": seconds,
        "flags": optimise,
    }
    shown = {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}
    print(controller, "compiled", shown, flush=True)
    return row


def _qp_data_function(graph: ControlGraph) -> ca.Function:
    """``(state, d, pi, p) -> QP data``: the step up to its QP (the kinematics and dynamics, the
    task rows, the QP's matrices and bounds, flattened), without DAQP."""
    n = graph.n_config
    state, d = ca.SX.sym("state", n + graph.nv), ca.SX.sym("d", graph.data.shape[0])
    pi, p = ca.SX.sym("pi", graph.n_params), ca.SX.sym("p", graph.n_p)
    skin = SymbolicKinematics(SymbolicRobot(graph.robot), state[:n], state[n:])
    _, qp = graph.symbolic_control(skin, d, pi, p)
    flat = ca.vertcat(*[ca.vec(x) for x in skin.substitute(qp.problems[0].inputs)])
    return ca.Function("standing_qp_data", [state, d, pi, p], [flat], {"cse": True})


def _daqp_python_us(engine: RolloutEngine, run: Any, params: np.ndarray, step: int = 50) -> float:
    """Microseconds of one cold DAQP solve (PyPI's ``daqp``, its setup included) of the step's QP
    at ``step`` of the episode, as the numeric controller states it."""
    prepare_step(engine, run.q[step], run.qd[step], step)
    alpha = engine.priorities.profile(params, engine.times)[step]
    problem = engine.controller.stated_contact_qp(engine.kin, engine.stack, alpha)
    solver = DaqpQP(problem[0].shape[0], problem[2].shape[0])
    times = []
    for _ in range(7):
        start = time.perf_counter()
        for _ in range(100):
            solver._sense[:] = 0  # cold, as the generated code starts
            solver.solve(*problem)
        times.append((time.perf_counter() - start) / 100)
    return 1e6 * float(np.median(times))


def _ctypes_call_cost(step: _CompiledStep, state: np.ndarray, graph: ControlGraph, params: np.ndarray) -> float:
    """Seconds of the Python side of one call (copying the inputs, ``ctypes``' own call) without
    the step: a C function of no work (``abs``) called the same way."""
    libc, values = ctypes.CDLL(None), (state, graph.data[:, 0], params, graph.param_values)
    calls, start = 2000, time.perf_counter()
    for _ in range(calls):
        for buffer, value in zip(step.inputs, values):
            buffer[:] = value
        libc.abs(-1)
    return (time.perf_counter() - start) / calls


def qp_size() -> dict[str, int]:
    """Variables, equality and inequality rows of ``uf-qp``'s step QP on the mission."""
    mission = scenarios.make(MISSION)
    contact = ContactQP(mission.robot, mission.contacts)
    nv, n_f = mission.robot.nv, contact.n_wrench
    base = int(np.count_nonzero(~contact.actuated))
    return {
        "variables": nv + n_f,
        "equalities": base + n_f,
        "torque_rows": int(np.count_nonzero(contact.actuated)),
        "contact_condition_rows": int(contact.cone.shape[0]),
        "variable_bounds": nv,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--optimise", default="-O3", help="the C compiler's optimisation flag")
    args = parser.parse_args()
    out = {
        "mission": MISSION,
        "backend": "numpy",
        "python": platform.python_version(),
        "repeats": args.repeats,
        "tsid_reference_us": 220.0,
        "uf_qp_size": qp_size(),
        "controllers": {c: time_controller(c, args.repeats) for c in ("uf-qp", "hqp")},
        "compiled": {c: time_compiled(c, args.repeats, args.optimise) for c in COMPILED},
        "compiled_icub_stand": {c: time_compiled(c, args.repeats, args.optimise, "icub-stand") for c in COMPILED},
    }
    out["over_uf"] = {  # each compiled step's cost over uf's (issue 35: ghc at most 4x uf)
        key: {c: rows[c]["step_us"] / rows["uf"]["step_us"] for c in COMPILED}
        for key, rows in (("talos-table", out["compiled"]), ("icub-stand", out["compiled_icub_stand"]))
    }
    print(json.dumps(out["uf_qp_size"]), json.dumps(out["over_uf"]))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
