"""The ``casadi`` rollout backend: whole closed-loop episodes as compiled CasADi graphs.

The engine holds no formula of its own. It asks every part of the scenario for its symbolic
form and composes them into one control step — the kinematics
(:class:`~softprio_qp.symbolic.SymbolicKinematics`), the priorities, the tasks' rows, the
controller (with DAQP for a QP, :mod:`.qp`), the simulator's step, the constraint margins
(:class:`~softprio_qp.constraints.Limits`) and the fitness accumulators — then chains the step
over the horizon in chunks, generates C, compiles it once (:mod:`.build`, cached on disk) and
maps it over a population with threads. "Compilable" means every part has a symbolic form
(:func:`supports` asks them), a user's own parts included.

What is a *parameter* of the compiled function (changing it needs no recompilation): the
priority parameters, the task gains, the controller's numbers (``lambda``), the friction, the
goal, the obstacle poses and sizes, the references of every task over the horizon (so the
targets), and the initial state. What is *structure* (a new compilation): the robot, the task
types and frames, the controller and its options, the obstacle types, the horizon and the time
step.

Early stop: the horizon runs in chunks; between chunks the candidates that have failed (an
enforced constraint, a failed QP, divergence) are dropped, so they cost what they ran.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import casadi as ca
import numpy as np

from ..cache import cache_dir
from ..constraints import BIG, CONSTRAINTS, Limits, first_failure, squared_violation, worst
from ..control_law import carried_state
from ..errors import ConfigurationError
from ..plant import hold_torque, symbolic_channel
from ..problem import Problem, require_problem
from ..records import Evaluation
from ..scenarios import Scenario
from ..signals import HeldSignals
from ..simulators import PinocchioSimulator
from ..simulators.contact_sim import ContactSimulator
from ..symbolic import SymbolicKinematics, SymbolicRobot, theta_of
from ..symbolic_qp import SymbolicQP
from .build import build_library, compiler
from .control import ControlGraph, supports
from .parts import EpisodeInputs, Layout, call, first_index, structure_differs
from .qp import split_step

__all__ = ["CasadiRollout", "EpisodeInputs", "cache_dir", "compiler", "supports"]

#: Steps per chunk of the horizon (the last chunk holds the rest).
CHUNK = 100


class CasadiRollout(ControlGraph):
    """Compiled episodes of one scenario under one controller.

    Args:
        problem: The :class:`~softprio_qp.problem.Problem`, whose every part has a symbolic form
            (:func:`supports`).
        threads: Threads the population map uses.
        cache: Folder of compiled libraries (:func:`cache_dir` by default).
        max_speed: Joint speed that counts as divergence [rad/s] (the simulator's default).
        early_stop: Drop failed candidates between chunks of the horizon (their margins then
            cover the part they ran, like the numpy backend's ``stop_on_violation``); ``None``:
            the problem's stop rule.

    Raises:
        ConfigurationError: On anything but a Problem, when a part has no symbolic form, or when
            no C compiler is found.
    """

    rollout = True

    def __init__(
        self,
        problem: Problem,
        threads: int = 2,
        cache: str | Path | None = None,
        max_speed: float = 50.0,
        early_stop: bool | None = None,
    ) -> None:
        problem = require_problem(problem, "CasadiRollout")
        if early_stop is None:
            early_stop = problem.stop_on_violation
        super().__init__(problem, max_speed)
        scenario = self.scenario
        self.threads = max(1, int(threads))
        self.cache = Path(cache) if cache is not None else cache_dir()
        self.early_stop = bool(early_stop)
        self.limits = Limits(self.robot, scenario.obstacles, scenario.self_collision)
        plant = scenario.plant
        buffer = 0 if plant is None else plant.max_delay * self.nv
        carried = carried_state(self.controller)
        observer = 0 if carried is None else carried.state_size(self.nv)
        self.layout = Layout(self.nv, scenario.fitness.accumulators, buffer, self.n_config, observer)
        self.compile_seconds = 0.0
        self.cached = False
        self._gradients: dict[bool, ca.Function] = {}  # without and with the smooth effort
        self._maps: dict[tuple[str, int], ca.Function] = {}
        self._lock = threading.Lock()
        self._build()

    # -- the inputs of an episode ----------------------------------------------------------------
    def _initial_state(self, scenario: Scenario) -> np.ndarray:
        acc = self.layout.initial(scenario.fitness.initial_accumulators())
        if scenario.plant is not None:  # the drives hold f(q0, qd0) until the first command arrives
            hold = hold_torque(self.robot, scenario.q0, np.asarray(scenario.qd0, float))
            acc[self.layout.buffer] = np.tile(hold, scenario.plant.max_delay)
        return np.concatenate([theta_of(self.robot, scenario.q0), np.asarray(scenario.qd0, float), acc])

    def inputs_for(self, variant: Scenario) -> EpisodeInputs:
        """What an episode of ``variant`` feeds the compiled library: a scenario of the same
        structure (robot, task types and frames, obstacle types, horizon, time step, constraints)
        whose numbers differ — targets, gains, goal, obstacle poses and sizes, initial state,
        friction. No recompilation.

        Raises:
            ConfigurationError: When ``variant`` differs in structure (naming what differs).
        """
        why = structure_differs(self.scenario, variant)
        if why is not None:
            raise ConfigurationError(f"scenario {variant.name!r} cannot run on {self.scenario.name!r}'s library: {why}")
        data = self.step_data(variant)[0]
        values = np.concatenate(
            [np.atleast_1d(np.asarray(v, dtype=float)).ravel() for v in self.parameter_parts(variant)]
        )
        return EpisodeInputs(data, values, self._initial_state(variant))

    # -- the graph ------------------------------------------------------------------------------
    def _build(self) -> None:
        sym = SymbolicRobot(self.robot)
        step, qp_used = self._step_function(sym)
        terminal = self._terminal_function(sym)
        functions = self._library_functions(step, terminal)
        self.step_instructions = int(step.n_instructions()) if step.is_a("SXFunction") else -1
        self.x0 = self._initial_state(self.scenario)
        # the nominal episode's per-step data and parameters as CasADi matrices, converted once:
        # converting a chunk's data from NumPy cost more than running its 100 steps (350 us vs
        # 200 us on jaco-wall)
        starts = np.cumsum([0, *self._chunk_lengths()])
        self._data_chunks = [ca.DM(self.data[:, a:b]) for a, b in zip(starts[:-1], starts[1:])]
        self._param_dm = ca.DM(self.param_values)
        library, self.cached, seconds = build_library(functions, "softprio_rollout", self.cache, with_qp=qp_used)
        self.library = library
        self.compile_seconds += seconds
        try:
            self._external = {fn.name(): ca.external(fn.name(), str(library)) for fn in functions}
        except RuntimeError as exc:  # a compiler that exited 0 but wrote something else
            message = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            raise ConfigurationError(f"the compiled rollout {library} does not load ({message})") from None

    def _step_function(self, sym: SymbolicRobot) -> tuple[ca.Function, bool]:
        """``(x, d, pi, p) -> (x_next, u, ee)``: one control step with its fitness and constraint
        accounting, and whether it calls DAQP."""
        layout, nv, p = self.layout, self.nv, self.p
        x = ca.SX.sym("x", layout.n_x)
        d = ca.SX.sym("d", self.data.shape[0])
        pi = ca.SX.sym("pi", self.n_params)
        n = self.n_config
        acc = [x[i] for i in range(layout.n_state, layout.n_x)]
        skin = SymbolicKinematics(sym, x[:n], x[n : n + nv])
        k = d[0]
        obstacle_params = [self.part(p, b) for b in self.obstacle_parts]
        # state k: distance term and margins (held, so a QP step computes them before its QP)
        ee = skin.frame_position(self.scenario.end_effector_id)
        groups = SymbolicQP()  # the cover's sphere groups: one call, whose far groups' members are skipped
        self._account_state(acc, skin, d[1], k, self.part(p, self.fitness_part), obstacle_params, groups)
        # control: priorities, task rows, controller
        u, qp = self.symbolic_control(skin, d, pi, p)
        carried = carried_state(self.controller)
        if carried is not None:  # a disturbance observer's estimate fed forward
            watch = layout.observer
            u, state = carried.symbolic_sent(
                ca.vertcat(*acc[watch]), u, skin, self.part(p, self.controller_part), self.scenario.dt,
                self.problem.symbolic_gain(pi),
            )  # fmt: skip
            acc[watch] = [state[i] for i in range(state.shape[0])]
        self._account_torques(acc, u, k)
        if qp.used:
            i_qp = layout.slot("first-qp-failed")
            acc[i_qp] = first_index(acc[i_qp], qp.failed, k)
        # the plant's torque channel (delay, noise), then the simulator's step
        simulator_params = self.part(p, self.simulator_part)
        applied = u
        if self.scenario.plant is not None:
            buffer = layout.buffer
            assert isinstance(self.simulator, PinocchioSimulator)  # a plant has no contacts
            delay = self.simulator.symbolic_delay(simulator_params)
            noise = d[self.data.shape[0] - nv :]
            applied, shifted = symbolic_channel(u, ca.vertcat(*acc[buffer]), delay, noise)
            acc[buffer] = [shifted[i] for i in range(shifted.shape[0])]
        if isinstance(self.simulator, ContactSimulator):  # a contact that cannot hold: a fall
            theta_next, qd_next, diverged, margins = self.simulator.symbolic_step(skin, applied, simulator_params)
            i_fell = layout.slot("first-fell")
            acc[i_fell] = first_index(acc[i_fell], ca.logic_not(ca.mmin(margins) >= 0), k)
        else:
            theta_next, qd_next, diverged = self.simulator.symbolic_step(skin, applied, simulator_params)
        i_div = layout.slot("first-diverged")
        acc[i_div] = first_index(acc[i_div], diverged, k)
        outputs = [ca.vertcat(theta_next, qd_next, *acc), u, ee]
        head = [x, d, pi, p]
        events = SymbolicQP()
        events.events = groups.events + qp.events
        if events.used:
            step = split_step(events, skin, head, outputs, "softprio_step")
        else:
            step = ca.Function("softprio_step", head, skin.substitute(outputs), {"cse": True})
        self.with_qp = qp.used  # the controller calls DAQP (or C of its own): link it
        self.step = step
        self._step_parts = (events, skin, head, outputs)  # the gradient's differentiable step
        return step, self.with_qp

    def _terminal_function(self, sym: SymbolicRobot) -> ca.Function:
        """``(x_T, p) -> (final state, ee)``: the terminal state's distance term and margins."""
        layout, nv, p = self.layout, self.nv, self.p
        xt = ca.SX.sym("xT", layout.n_x)
        n = self.n_config
        skin_t = SymbolicKinematics(sym, xt[:n], xt[n : n + nv])
        acc_t = [xt[i] for i in range(layout.n_state, layout.n_x)]
        ee_t = skin_t.frame_position(self.scenario.end_effector_id)
        obstacle_params = [self.part(p, b) for b in self.obstacle_parts]
        fitness_params = self.part(p, self.fitness_part)
        groups = SymbolicQP()
        self._account_state(acc_t, skin_t, ca.SX(1), ca.SX(self.n_steps), fitness_params, obstacle_params, groups)
        final = ca.vertcat(xt[: layout.n_state], *acc_t)
        if groups.used:
            terminal = split_step(groups, skin_t, [xt, p], [final, ee_t], "softprio_terminal")
        else:
            terminal = ca.Function("softprio_terminal", [xt, p], skin_t.substitute([final, ee_t]))
        self._terminal_sx = terminal
        return terminal

    def _library_functions(self, step: ca.Function, terminal: ca.Function) -> list[ca.Function]:
        """The library's functions: the lean chunks of the learning path (the state only), the
        terminal accounting and the detailed episode."""
        n_data = self.data.shape[0]
        x0 = ca.MX.sym("x0", self.layout.n_x)
        pi_mx = ca.MX.sym("pi", self.n_params)
        p_mx = ca.MX.sym("p", self.n_p)
        # the learning path keeps only the state: fold, no per-step columns
        step_in = step.mx_in()
        lean = ca.Function("softprio_lean", step_in, [step(*step_in)[0]])
        functions = []
        self._chunk_names = {}
        for length in sorted(set(self._chunk_lengths())):
            name = self._chunk_names[length] = f"softprio_chunk{length}"
            data_chunk = ca.MX.sym("data", n_data, length)
            # the parameters are the same at every step: shapes given, so they are not mapped
            x_end = lean.fold(length)(x0, data_chunk, pi_mx, p_mx)
            functions.append(ca.Function(name, [x0, data_chunk, pi_mx, p_mx], [x_end]))
        functions.append(ca.Function("softprio_final", [x0, p_mx], [terminal(x0, p_mx)[0]]))
        data_mx = ca.MX.sym("data", n_data, self.n_steps)
        xs, us, ees = step.mapaccum("softprio_chain", self.n_steps)(x0, data_mx, pi_mx, p_mx)
        x_final, ee_final = terminal(xs[:, -1], p_mx)
        functions.append(
            ca.Function(
                "softprio_detail",
                [pi_mx, x0, data_mx, p_mx],
                [ca.horzcat(x0, xs[:, :-1], x_final), us, ca.horzcat(ees, ee_final)],
            )
        )
        self._lean = lean
        return functions

    def _account_state(
        self,
        acc: list[ca.SX],
        skin: SymbolicKinematics,
        weight: ca.SX,
        index: ca.SX,
        fitness_params: ca.SX,
        obstacle_params: list[ca.SX],
        recorder: SymbolicQP,
    ) -> None:
        """Fold one state into the accumulators: the fitness' state term, the state margins (the
        cover's sphere groups recorded as calls on ``recorder``)."""
        limits = self.limits
        scenario = self.scenario
        ee = skin.frame_position(scenario.end_effector_id)
        points = ca.vertcat(ee, *[skin.frame_position(i) for i in scenario.fitness_frame_ids])
        scenario.fitness.symbolic_state(acc, points, weight, fitness_params)
        margins: dict[str, ca.SX] = {"velocity-limit": limits.velocity(skin.qd)}
        if len(limits.bounded):  # theta: the angles, or a floating base's configuration
            where = self.robot.angle_q_index[limits.bounded] if self.robot.floating else limits.bounded
            margins["joint-limit"] = limits.joint(skin.theta[where.tolist()])
        if limits.checks_collision:
            t = index * scenario.dt  # the state's time places the moving obstacles
            placements = self._cover_placements(skin)
            clearances, groups = limits.symbolic_clearances(placements, obstacle_params, t, recorder)
            if clearances.numel():  # held in terms of the state, not of the held placements
                clearances = skin.hold("clearance", skin.substitute([clearances])[0])
            self._fold(acc, "collision", clearances, index, groups)
        for name, values in margins.items():
            self._fold(acc, name, values, index)

    def _cover_placements(self, skin: SymbolicKinematics) -> list[tuple[ca.SX, ca.SX]]:
        """The joints' world placements, those a sphere group moves with held (computed once
        in the step's first stage, then handed to each group's call)."""
        placements = list(skin.placements)
        for joint in self.limits.group_joints:
            rotation, origin = placements[joint]
            held = skin.hold(("cover-placement", joint), ca.horzcat(rotation, origin))
            placements[joint] = (held[:, :3], held[:, 3])
        return placements

    def _account_torques(self, acc: list[ca.SX], u: ca.SX, k: ca.SX) -> None:
        """Fold one step's torques in: the fitness' effort, the torque margins (reported at the
        next state, like the numpy backend)."""
        self.scenario.fitness.symbolic_control(acc, u)
        self._fold(acc, "torque-limit", self.limits.torque(u), k + 1)

    def _fold(self, acc: list[ca.SX], name: str, values: ca.SX, index: ca.SX, groups: Any = None) -> None:
        """Fold margins ``values`` into the worst, first-violation and penalty accumulators of
        ``name``; ``groups`` (2, g): sphere groups' least margins and penalties besides."""
        i_m, i_f, i_p = (self.layout.slot(f"{w}-{name}") for w in ("margin", "first", "penalty"))
        penalty = squared_violation(values) if values.numel() else 0.0
        least = worst(values) if values.numel() else ca.SX(BIG)
        if groups is not None and groups.shape[1]:
            least = ca.fmin(least, ca.mmin(groups[0, :]))
            penalty = penalty + ca.sum2(groups[1, :])
        acc[i_m] = ca.fmin(acc[i_m], least)
        acc[i_f] = first_index(acc[i_f], least < 0, index)
        acc[i_p] = acc[i_p] + penalty

    def _chunk_lengths(self) -> list[int]:
        full, rest = divmod(self.n_steps, CHUNK)
        return [CHUNK] * full + ([rest] if rest else [])

    # -- evaluation -----------------------------------------------------------------------------
    def _mapped(self, name: str, n: int) -> ca.Function:
        with self._lock:
            fn = self._maps.get((name, n))
            if fn is None:
                fn = self._maps[(name, n)] = self._external[name].map(n, "thread", min(self.threads, n))
            return fn

    def _failed(self, rows: np.ndarray) -> np.ndarray:
        """Which candidates (rows of states) have failed for good."""
        index = self.layout.index
        names = [f"first-{c}" for c in self.scenario.constraints] + ["first-qp-failed", "first-diverged", "first-fell"]
        failed = np.zeros(len(rows), dtype=bool)
        for name in names:
            failed |= rows[:, index[name]] >= 0
        return cast("np.ndarray", failed | ~np.all(np.isfinite(rows[:, : self.layout.n_state]), axis=1))

    def accumulators(
        self, candidates: Sequence[np.ndarray], inputs: Sequence[EpisodeInputs] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Final state and accumulators of every candidate (len, n_x), and the steps each ran.

        ``inputs``: one :class:`EpisodeInputs` per candidate (:meth:`inputs_for`: the candidate
        runs that scenario variant), or ``None`` for this engine's scenario for all.
        """
        pis = np.column_stack([self.priorities.check(c) for c in candidates])  # priority parameters
        n = pis.shape[1]
        if inputs is not None and len(inputs) != n:
            raise ConfigurationError(f"got {len(inputs)} episode inputs for {n} candidates")
        params: ca.DM | np.ndarray
        if inputs is None:
            states = np.tile(self.x0[:, None], (1, n))
            params = self._param_dm
        else:
            states = np.column_stack([i.x0 for i in inputs])
            params_all = np.column_stack([i.params for i in inputs])
        steps = np.zeros(n, dtype=int)
        alive = np.arange(n)
        start = 0
        data: ca.DM | np.ndarray
        with HeldSignals() as interrupt:  # a Ctrl-C inside CasADi waits for the next chunk
            for chunk, length in enumerate(self._chunk_lengths()):
                if inputs is None:
                    data = self._data_chunks[chunk]
                else:  # one block of columns per candidate: the map splits them
                    data = np.hstack([inputs[int(i)].data[:, start : start + length] for i in alive])
                    params = params_all[:, alive]
                fn = self._mapped(self._chunk_names[length], len(alive))
                out = call(fn, states[:, alive], data, pis[:, alive], params)
                states[:, alive] = out.reshape(self.layout.n_x, len(alive))
                start += length
                steps[alive] = start
                interrupt.check()
                if self.early_stop:
                    alive = alive[~self._failed(states[:, alive].T)]
                    if len(alive) == 0:
                        break
            done = steps == self.n_steps
            if done.any():
                final = self._mapped("softprio_final", int(done.sum()))
                final_params = self._param_dm if inputs is None else params_all[:, done]
                states[:, done] = call(final, states[:, done], final_params).reshape(self.layout.n_x, -1)
        return states.T, steps

    def evaluate(
        self, candidates: Sequence[np.ndarray], inputs: Sequence[EpisodeInputs] | None = None
    ) -> list[Evaluation]:
        """The evaluations of ``candidates`` (as :func:`softprio_qp.evaluation.evaluate` gives);
        ``inputs`` as in :meth:`accumulators`."""
        if len(candidates) == 0:
            return []
        rows, steps = self.accumulators(candidates, inputs)
        return [self.summarise(row, int(s)) for row, s in zip(rows, steps)]

    def summarise(self, row: np.ndarray, ran: int | None = None) -> Evaluation:
        """An :class:`Evaluation` from a final state and its accumulators (``ran``: steps run)."""
        index, scenario = self.layout.index, self.scenario
        ran = self.n_steps if ran is None else ran
        acc = row[self.layout.n_state :]
        raw = scenario.fitness.from_accumulators(acc[: self.layout.n_fitness])
        events = [(row[index[f"first-{c}"]], c) for c in scenario.constraints]
        events += [(row[index["first-qp-failed"]], "qp-failed"), (row[index["first-diverged"]], "diverged")]
        events += [(row[index["first-fell"]], "fall")]
        first = first_failure(events)
        reason = None if first is None else first[1]
        if reason is None and ran < self.n_steps:
            reason = "diverged"
        margins = {}
        for c in CONSTRAINTS:
            m = float(row[index[f"margin-{c}"]])
            margins[c] = float("inf") if m >= BIG / 2 else m
        ended = [int(row[index[name]]) for name in ("first-diverged", "first-fell") if row[index[name]] >= 0]
        steps = min(ended) if ended else ran  # the simulation stopped there
        feasible = reason is None
        return Evaluation(raw if feasible else -1.0, raw, feasible, reason, margins, steps, self.penalties(row))

    def penalties(self, row: np.ndarray) -> dict[str, float]:
        """Per constraint, ``sum_t sum_i min(margin_ti, 0)^2`` over the episode (i: spheres or joints)."""
        return {c: float(row[self.layout.index[f"penalty-{c}"]]) for c in CONSTRAINTS}

    def trajectory(self, params: np.ndarray) -> dict[str, np.ndarray]:
        """One episode in detail: joint ``angles`` (on a floating base the configurations, T + 1, nq),
        velocities (T + 1, nv), torques (T, nv),
        end-effector path (T + 1, 3) and the final accumulators."""
        pi = self.priorities.check(params)
        xs, us, ees = self._external["softprio_detail"](pi, self.x0, self.data, self.param_values)
        xs = np.asarray(xs).T
        return {
            "angles": xs[:, : self.n_config],
            "qd": xs[:, self.n_config : self.layout.n_state],
            "u": np.asarray(us).T,
            "end_effector": np.asarray(ees).T,
            "final": xs[-1],
        }

    def describe(self) -> dict[str, Any]:
        """What was compiled, for logs and benchmarks."""
        return {
            "library": str(self.library),
            "cached": self.cached,
            "compile_s": self.compile_seconds,
            "step_instructions": self.step_instructions,
            "threads": self.threads,
            "qp": self.with_qp,
            "early_stop": self.early_stop,
        }
