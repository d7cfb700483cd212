"""The ``casadi`` rollout backend: a whole closed-loop episode as one compiled CasADi graph.

One control step — kinematics and dynamics (:mod:`.symbolic`), the tasks' rows, the ``uf``
controller (eq. 6 + 8), the priority profiles (eq. 9), semi-implicit Euler with implicit joint
friction, the collision clearances of the cover spheres, the constraint margins and the
fitness accumulators — is one SX function ``step``. ``step.mapaccum`` chains it over the
horizon; the result is generated to C, compiled once with the system C compiler and cached on
disk under the hash of the generated code, and ``map``-ped over a population with threads.

What is a *parameter* of the compiled function (changing it needs no recompilation): the
priority parameters, the task gains, the ``lambda`` values, the joint friction, the goal, the
obstacle poses and sizes, the references of every task over the horizon (so the targets), and
the initial state. What is *structure* (a new key, so a new compilation): the robot, the task
types and frames, the controller metric, the obstacle types, the horizon and the time step.

State of a step: joint angles ``theta`` (nv), velocities (nv) and the accumulators of
:data:`ACCUMULATORS`. The numpy backend (:class:`~softprio_qp.rollout.RolloutEngine`) is the
reference; tests hold the two to 1e-6 on trajectories and 1e-9 on fitness.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..controllers import Controller
from ..controllers.uf import UFController
from ..errors import ConfigurationError
from ..evaluation import Evaluation
from ..fitness import ReachingFitness
from ..kinematics import Kinematics
from ..obstacles import Box, HalfSpace
from ..priorities import RBFPriorities
from ..references import minimum_jerk
from ..scenarios import Scenario
from ..tasks import FramePositionTask, PostureTask
from .symbolic import SymbolicRobot, cholesky_solve

#: Accumulators carried in the state after ``theta`` and ``qd``, in this order.
ACCUMULATORS = (
    "distance",  # sum over states 1..T of |p_ee - goal| [m]
    "effort",  # sum of |u|^2 [N^2 m^2] or max |u|_inf [N.m]
    "margin-collision",  # worst clearance of the cover spheres [m]
    "margin-joint-limit",  # worst distance to a joint range bound [rad]
    "margin-torque-limit",  # worst effort-limit slack [N.m]
    "margin-velocity-limit",  # worst velocity-limit slack [rad/s]
    "first-collision",  # first state (or step + 1 for torques) violating it, -1 if none
    "first-joint-limit",
    "first-torque-limit",
    "first-velocity-limit",
    "first-diverged",  # first step after which a joint speed exceeded max_speed (or NaN)
    "penalty-collision",  # sum over states and spheres/joints of min(margin, 0)^2 (Rollout.violations)
    "penalty-joint-limit",
    "penalty-torque-limit",
    "penalty-velocity-limit",
)
_ACC = {name: i for i, name in enumerate(ACCUMULATORS)}
_CONSTRAINTS = ("collision", "joint-limit", "torque-limit", "velocity-limit")
_BIG = 1e300  # stands for an infinite limit in the compiled code
#: Bumped whenever the graph changes in a way the generated code's hash would not show.
GRAPH_VERSION = 1


def compiler() -> str | None:
    """The C compiler the backend uses (``$CC``, else ``gcc``/``cc`` on the path), or ``None``."""
    for candidate in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if candidate and shutil.which(candidate):
            return candidate
    return None


def cache_dir() -> Path:
    """Folder of compiled rollouts: ``$SOFTPRIO_CACHE``, else ``~/.cache/softprio_qp``."""
    root = os.environ.get("SOFTPRIO_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "softprio_qp"


def supports(scenario: Scenario, controller: Controller) -> str | None:
    """Why the casadi backend cannot run this pair (``None`` when it can)."""
    if not isinstance(controller, UFController) or type(controller) is not UFController:
        return f"the casadi backend compiles the 'uf' controller only, not {controller.name!r}"
    if controller.adaptive:
        return "the casadi backend does not compile uf's adaptive lambda"
    for task in scenario.tasks:
        if type(task) not in (FramePositionTask, PostureTask):
            return (
                f"the casadi backend compiles FramePositionTask and PostureTask; task {task.name!r} "
                f"is a {type(task).__name__}"
            )
    if not isinstance(scenario.fitness, ReachingFitness):
        return f"the casadi backend compiles ReachingFitness, not {type(scenario.fitness).__name__}"
    for obstacle in scenario.obstacles:
        if not isinstance(obstacle, (Box, HalfSpace)):
            return f"the casadi backend compiles Box and HalfSpace obstacles, not {type(obstacle).__name__}"
    try:
        SymbolicRobot(scenario.robot)
    except ConfigurationError as exc:
        return str(exc)
    return None


class _Packer:
    """Names and slices of a flat parameter vector."""

    def __init__(self) -> None:
        self.values: list[np.ndarray] = []
        self.size = 0

    def add(self, value: np.ndarray | float, symbols: ca.SX) -> ca.SX:
        value = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
        start = self.size
        self.size += value.size
        self.values.append(value)
        return symbols[start : start + value.size]


class CasadiRollout:
    """Compiled episodes of one scenario under the ``uf`` controller.

    Args:
        scenario: The mission.
        controller: A :class:`~softprio_qp.controllers.UFController` (not adaptive).
        threads: Threads the population map uses.
        cache: Folder of compiled libraries (:func:`cache_dir` by default).
        max_speed: Joint speed that counts as divergence [rad/s] (the simulator's default).

    Raises:
        ConfigurationError: When the pair is not supported (see :func:`supports`) or no C
            compiler is found.
    """

    def __init__(
        self,
        scenario: Scenario,
        controller: Controller,
        threads: int = 2,
        cache: str | Path | None = None,
        max_speed: float = 50.0,
    ) -> None:
        why = supports(scenario, controller)
        if why is not None:
            raise ConfigurationError(why)
        assert isinstance(controller, UFController)
        self.scenario = scenario
        self.controller = controller
        self.threads = max(1, int(threads))
        self.cache = Path(cache) if cache is not None else cache_dir()
        self.max_speed = float(max_speed)
        robot = scenario.robot
        self.robot = robot
        self.nv = robot.nv
        self.n_steps = scenario.n_steps
        n_tasks = len(scenario.tasks)
        priorities = scenario.priorities_for(controller.profiles(n_tasks))
        if not isinstance(priorities, RBFPriorities):
            raise ConfigurationError("the casadi backend compiles RBF priorities")
        self.priorities: RBFPriorities = priorities
        self._gradient: ca.Function | None = None
        self.n_params = self.priorities.n_params
        self.compile_seconds = 0.0
        self.cached = False
        self._maps: dict[int, ca.Function] = {}
        self._lock = threading.Lock()
        self._build()

    # -- graph -----------------------------------------------------------------------------
    def _build(self) -> None:
        scenario, robot, controller = self.scenario, self.robot, self.controller
        sym = SymbolicRobot(robot)
        nv, tasks = self.nv, list(scenario.tasks)
        n_tasks = len(tasks)
        prio = self.priorities
        n_basis, n_prof = prio.n_basis, prio.n_profiles
        times = scenario.times
        kin = Kinematics(robot)
        kin.update(scenario.q0, np.asarray(scenario.qd0))
        theta0 = robot.joint_angles(scenario.q0)
        continuous = robot._angle_kind == 1

        # Per-step data: [weight of the distance term, normalised RBF basis, task references]
        data_rows: list[np.ndarray] = [(np.arange(self.n_steps) >= 1).astype(float)[:, None], prio.basis(times)]
        n_data = 1 + n_basis
        task_slices = []
        for task in tasks:
            s, sd, sdd = minimum_jerk(times, task.duration)
            if isinstance(task, FramePositionTask):
                start = kin.frame_position(task.frame_id).copy()
                delta = task.target - start
            else:
                start = theta0.copy()
                delta = _angle_difference(theta0, robot.joint_angles(task.target_q), continuous)
            ref = np.hstack([start + s[:, None] * delta, sd[:, None] * delta, sdd[:, None] * delta])
            data_rows.append(ref)
            task_slices.append(slice(n_data, n_data + ref.shape[1]))
            n_data += ref.shape[1]
        self.data = np.ascontiguousarray(np.hstack(data_rows).T)  # (n_data, T), column per step

        # Parameters
        packer = _Packer()
        p_sym = ca.SX.sym("p", 4096)  # trimmed below
        gains = []
        for task in tasks:
            gains.append((packer.add(task.kp, p_sym), packer.add(task.kd, p_sym)))
        lam = np.broadcast_to(controller.lam, (n_tasks,))
        inv_lam = [1.0 / packer.add(lam[i], p_sym) for i in range(n_tasks)]
        damping = packer.add(np.broadcast_to(np.asarray(scenario.joint_damping, float), (nv,)), p_sym)
        fitness = scenario.fitness
        assert isinstance(fitness, ReachingFitness)
        goal = packer.add(fitness.goal, p_sym)
        obstacle_params = []
        for obstacle in scenario.obstacles:
            if isinstance(obstacle, Box):
                obstacle_params.append(
                    (
                        "box",
                        packer.add(obstacle.center, p_sym),
                        ca.reshape(packer.add(obstacle.rotation.T.ravel(), p_sym), 3, 3).T,
                        packer.add(obstacle.half_extents, p_sym),
                    )
                )
            else:
                assert isinstance(obstacle, HalfSpace)
                obstacle_params.append(("half", packer.add(obstacle.normal, p_sym), packer.add(obstacle.offset, p_sym)))
        max_speed = packer.add(self.max_speed, p_sym)
        self.param_values = np.concatenate(packer.values) if packer.values else np.zeros(0)
        n_p = packer.size

        # Constants of the robot
        bounded = np.flatnonzero(robot.bounded)
        lower, upper = robot.lower[bounded], robot.upper[bounded]
        effort = np.where(np.isfinite(robot.effort_limit), robot.effort_limit, _BIG)
        velocity = np.where(np.isfinite(robot.velocity_limit), robot.velocity_limit, _BIG)
        cover = robot.cover
        ee_id = scenario.end_effector_id
        metric = controller.metric
        dt, substeps = scenario.dt, scenario.substeps
        h = dt / substeps
        sum_squared = fitness.effort == "sum-squared"

        theta = ca.SX.sym("theta", nv)
        qd = ca.SX.sym("qd", nv)
        acc = ca.SX.sym("acc", len(ACCUMULATORS))
        d_k = ca.SX.sym("d", n_data)
        pi = ca.SX.sym("pi", self.n_params)
        p = p_sym[:n_p]
        k = ca.SX.sym("k")  # step index

        def state_terms(th: ca.SX, v: ca.SX, placements: list) -> dict[str, ca.SX]:
            """Margins and penalties of one state."""
            out: dict[str, ca.SX] = {}
            if len(bounded):
                angles = th[bounded.tolist()]
                joint = ca.fmin(angles - ca.DM(lower), ca.DM(upper) - angles)
                out["joint-limit"] = ca.mmin(joint)
                out["pen-joint-limit"] = ca.sumsqr(ca.fmin(joint, 0))
            else:
                out["joint-limit"] = ca.SX(_BIG)
                out["pen-joint-limit"] = ca.SX(0)
            vel = ca.DM(velocity) - ca.fabs(v)
            out["velocity-limit"] = ca.mmin(vel)
            out["pen-velocity-limit"] = ca.sumsqr(ca.fmin(vel, 0))
            if obstacle_params:
                clear = []
                for s in range(len(cover.sphere_radius)):
                    r_j, p_j = placements[int(cover.sphere_joint[s])]
                    centre = p_j + r_j @ ca.DM(cover.sphere_center[s])
                    dist = None
                    for obs in obstacle_params:
                        if obs[0] == "box":
                            _, c, rot, half = obs
                            local = rot.T @ (centre - c)
                            excess = ca.fabs(local) - half
                            # exact signed distance, with a derivative that stays finite at 0
                            squared = ca.sumsqr(ca.fmax(excess, 0))
                            positive = squared > 0
                            outside = ca.if_else(positive, ca.sqrt(ca.if_else(positive, squared, 1)), 0)
                            inside = ca.fmin(ca.mmax(excess), 0)
                            value = outside + inside
                        else:
                            _, normal, offset = obs
                            value = ca.dot(normal, centre) - offset
                        dist = value if dist is None else ca.fmin(dist, value)
                    clear.append(dist - float(cover.sphere_radius[s]))
                clear_v = ca.vertcat(*clear)
                out["collision"] = ca.mmin(clear_v)
                out["pen-collision"] = ca.sumsqr(ca.fmin(clear_v, 0))
            else:
                out["collision"] = ca.SX(_BIG)
                out["pen-collision"] = ca.SX(0)
            return out

        def first(previous: ca.SX, violated: ca.SX, index: ca.SX) -> ca.SX:
            return ca.if_else(previous < 0, ca.if_else(violated, index, -1), previous)

        def accumulate_state(a: list, terms: dict, weight: ca.SX, ee: ca.SX, index: ca.SX) -> None:
            a[_ACC["distance"]] += weight * ca.norm_2(ee - goal)
            for name in ("collision", "joint-limit", "velocity-limit"):
                a[_ACC[f"margin-{name}"]] = ca.fmin(a[_ACC[f"margin-{name}"]], terms[name])
                a[_ACC[f"first-{name}"]] = first(a[_ACC[f"first-{name}"]], terms[name] < 0, index)
                a[_ACC[f"penalty-{name}"]] += terms[f"pen-{name}"]

        # ---- one control step at state k ----
        placements = sym.joint_placements(theta)
        mass = sym.inertia(theta)
        bias = sym.bias(theta, qd)
        ee = sym.frame_position(theta, ee_id, placements)
        a_list = [acc[i] for i in range(len(ACCUMULATORS))]
        accumulate_state(a_list, state_terms(theta, qd, placements), d_k[0], ee, k)

        weights = ca.reshape(pi, n_basis, n_prof).T  # row i: RBF weights of profile i
        alpha = 1 / (1 + ca.exp(-(weights @ d_k[1 : 1 + n_basis])))  # eq. 9
        rows_a, rows_b = [], []
        for task, sl, (kp, kd) in zip(tasks, task_slices, gains):
            ref = d_k[sl]
            dim = ref.shape[0] // 3
            x_ref, xd_ref, xdd_ref = ref[:dim], ref[dim : 2 * dim], ref[2 * dim :]
            if isinstance(task, FramePositionTask):
                pos = sym.frame_position(theta, task.frame_id, placements)
                jac = sym.frame_jacobian(theta, task.frame_id, placements)
                jdqd = ca.jtimes(jac @ qd, theta, qd)  # Jdot qd, one directional derivative
                rows_a.append(jac)
                rows_b.append(xdd_ref + kd * (xd_ref - jac @ qd) + kp * (x_ref - pos) - jdqd)
            else:
                error = _angle_difference_sx(theta, x_ref, continuous)
                rows_a.append(ca.SX.eye(nv))
                rows_b.append(xdd_ref + kd * (xd_ref - qd) + kp * error)
        minv_f = cholesky_solve(mass, bias)
        u = ca.SX.zeros(nv)
        for i, (a_i, b_i) in enumerate(zip(rows_a, rows_b)):
            m_i = a_i.shape[0]
            rhs = b_i + a_i @ minv_f
            if metric == "resolved-acceleration":
                gram = a_i @ a_i.T
                back = None
            else:
                minv_at = cholesky_solve(mass, a_i.T)
                gram = a_i @ minv_at if metric == "operational-space" else minv_at.T @ minv_at
                back = minv_at
            gram = gram + inv_lam[i] * ca.SX.eye(m_i)
            y = cholesky_solve(gram, rhs)  # eq. 6
            weighted = alpha[i] * y  # eq. 8
            if metric == "operational-space":
                u += a_i.T @ weighted
            elif metric == "resolved-acceleration":
                u += mass @ (a_i.T @ weighted)
            else:
                u += back @ weighted

        # torque accumulators (step k, reported at k + 1 like the numpy backend)
        torque_slack = ca.DM(effort) - ca.fabs(u)
        tmin = ca.mmin(torque_slack)
        a_list[_ACC["margin-torque-limit"]] = ca.fmin(a_list[_ACC["margin-torque-limit"]], tmin)
        a_list[_ACC["first-torque-limit"]] = first(a_list[_ACC["first-torque-limit"]], tmin < 0, k + 1)
        a_list[_ACC["penalty-torque-limit"]] += ca.sumsqr(ca.fmin(torque_slack, 0))
        if sum_squared:
            a_list[_ACC["effort"]] += ca.sumsqr(u)
        else:
            a_list[_ACC["effort"]] = ca.fmax(a_list[_ACC["effort"]], ca.mmax(ca.fabs(u)))

        # semi-implicit Euler, friction implicit: (M + h D) qd+ = M qd + h (u - f)
        th_next, qd_next = theta, qd
        m_sub, f_sub = mass, bias
        for sub in range(substeps):
            if sub > 0:
                m_sub, f_sub = sym.inertia(th_next), sym.bias(th_next, qd_next)
            damped = m_sub + h * ca.diag(damping)
            qd_next = qd_next + h * cholesky_solve(damped, u - f_sub - damping * qd_next)
            th_next = th_next + h * qd_next
        speed_ok = ca.mmax(ca.fabs(qd_next)) <= max_speed
        a_list[_ACC["first-diverged"]] = first(a_list[_ACC["first-diverged"]], ca.logic_not(speed_ok), k)

        x = ca.vertcat(theta, qd, acc)
        x_next = ca.vertcat(th_next, qd_next, *a_list)
        inputs = [x, ca.vertcat(k, d_k), pi, p]
        step = ca.Function("softprio_step", inputs, [x_next, u, ee], {"cse": True})

        # terminal state T: distance term and state margins
        xt = ca.SX.sym("xT", x.shape[0])
        th_t, qd_t = xt[:nv], xt[nv : 2 * nv]
        pl_t = sym.joint_placements(th_t)
        a_t = [xt[2 * nv + i] for i in range(len(ACCUMULATORS))]
        accumulate_state(
            a_t, state_terms(th_t, qd_t, pl_t), ca.SX(1), sym.frame_position(th_t, ee_id, pl_t), self.n_steps
        )
        terminal = ca.Function(
            "softprio_terminal", [xt, p], [ca.vertcat(th_t, qd_t, *a_t), sym.frame_position(th_t, ee_id, pl_t)]
        )

        # whole episode
        n_x = x.shape[0]
        self.n_x = n_x
        self.n_p = n_p
        self.n_data = n_data + 1
        chain = step.mapaccum("softprio_chain", self.n_steps, 1)
        x0 = ca.MX.sym("x0", n_x)
        pi_mx = ca.MX.sym("pi", self.n_params)
        p_mx = ca.MX.sym("p", n_p)
        data_mx = ca.MX.sym("data", self.n_data, self.n_steps)
        xs, us, ees = chain(x0, data_mx, pi_mx, p_mx)
        x_final, ee_final = terminal(xs[:, -1], p_mx)
        # the learning path keeps only the last state: fold, not mapaccum, so no per-step
        # columns are written (the cost per step grew with the horizon when they were)
        lean = ca.Function("softprio_lean_step", inputs, [x_next], {"cse": True})
        x_last = lean.fold(self.n_steps)(x0, data_mx, pi_mx, p_mx)
        self.rollout_fn = ca.Function("softprio_rollout", [pi_mx, x0, data_mx, p_mx], [terminal(x_last, p_mx)[0]])
        self.detail_fn = ca.Function(
            "softprio_detail",
            [pi_mx, x0, data_mx, p_mx],
            [ca.horzcat(x0, xs[:, :-1], x_final), us, ca.horzcat(ees, ee_final)],
        )
        self.step_instructions = step.n_instructions()

        # initial state and the data matrix including the step index row
        acc0 = np.zeros(len(ACCUMULATORS))
        for name in _CONSTRAINTS:
            acc0[_ACC[f"margin-{name}"]] = _BIG
            acc0[_ACC[f"first-{name}"]] = -1.0
        acc0[_ACC["first-diverged"]] = -1.0
        if not sum_squared:
            acc0[_ACC["effort"]] = 0.0
        self.x0 = np.concatenate([theta0, np.asarray(scenario.qd0, float), acc0])
        self.data = np.vstack([np.arange(self.n_steps, dtype=float)[None, :], self.data])
        self._compile()

    # -- smooth fitness and its gradient --------------------------------------------------
    def smooth_loss(self, final: ca.MX, weights: ca.MX) -> ca.MX:
        """A differentiable loss of the accumulators: ``-phi`` without its -1 cliff, plus
        ``weights[c] / T`` times the summed squared violations of each enforced constraint
        (in units of :data:`~softprio_qp.optimizers.constrained.SCALES`)."""
        from ..optimizers.constrained import SCALES

        fitness = self.scenario.fitness
        assert isinstance(fitness, ReachingFitness)
        acc = final[2 * self.nv :]
        effort_scale = 2.0 * fitness.u_max if fitness.effort == "sum-squared" else fitness.u_max
        loss = 0.5 * (acc[_ACC["distance"]] / fitness.eps_max + acc[_ACC["effort"]] / effort_scale)
        for i, name in enumerate(_CONSTRAINTS):
            if name in self.scenario.constraints:
                loss += weights[i] / self.n_steps * acc[_ACC[f"penalty-{name}"]] / SCALES[name] ** 2
        return loss

    def value_and_gradient(self, params: np.ndarray, weights: Sequence[float]) -> tuple[float, np.ndarray, Evaluation]:
        """The smooth loss, its exact gradient (reverse mode through the whole episode) and the
        real evaluation of the same forward pass. Compiles the gradient on first use."""
        theta = self.priorities.check(params)
        if self._gradient is None:
            self._gradient = self._compile_gradient()
        loss, grad, final = self._gradient(theta, self.x0, self.data, self.param_values, np.asarray(weights, float))
        row = np.asarray(final, dtype=float).ravel()
        return float(loss), np.asarray(grad, dtype=float).ravel(), self.summarise(row)

    def _compile_gradient(self) -> ca.Function:
        pi = ca.MX.sym("pi", self.n_params)
        x0 = ca.MX.sym("x0", self.n_x)
        data = ca.MX.sym("data", self.n_data, self.n_steps)
        p = ca.MX.sym("p", self.n_p)
        weights = ca.MX.sym("w", len(_CONSTRAINTS))
        final = self.rollout_fn(pi, x0, data, p)
        loss = self.smooth_loss(final, weights)
        fn = ca.Function("softprio_gradient", [pi, x0, data, p, weights], [loss, ca.gradient(loss, pi), final])
        # -O1: the adjoint code is 4x the forward one; -O3 took 2.3x longer to compile here for
        # no faster code (6.7 vs 7.6 ms per 300-step gradient, jaco-wall)
        library = self._build_library([fn], "softprio_gradient", optimise="-O1")
        return ca.external("softprio_gradient", str(library))

    # -- compilation -----------------------------------------------------------------------
    def _compile(self) -> None:
        self.library = self._build_library([self.rollout_fn, self.detail_fn], "softprio_rollout")
        self._rollout = ca.external("softprio_rollout", str(self.library))
        self._detail = ca.external("softprio_detail", str(self.library))

    def _build_library(self, functions: list[ca.Function], stem: str, optimise: str = "-O3") -> Path:
        """Generate C for ``functions``, compile it (or find it in the cache); the library path."""
        import time

        cc = compiler()
        if cc is None:
            raise ConfigurationError("the casadi backend needs a C compiler (gcc, cc or clang, or $CC)")
        gen = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
        for fn in functions:
            gen.add(fn)
        with tempfile.TemporaryDirectory() as tmp:
            cwd = os.getcwd()
            os.chdir(tmp)
            try:
                gen.generate()
                source = Path(tmp, f"{stem}.c").read_text()
            finally:
                os.chdir(cwd)
        flags = [optimise, "-fPIC", "-shared"]
        key = hashlib.sha256(
            "\n".join([str(GRAPH_VERSION), ca.CasadiMeta.version(), cc, " ".join(flags), source]).encode()
        ).hexdigest()[:20]
        folder = self.cache / "casadi" / key
        library = folder / f"{stem}.so"
        if library.exists():
            self.cached = True
            return library
        start = time.perf_counter()
        folder.mkdir(parents=True, exist_ok=True)
        tag = f"{os.getpid()}.{threading.get_ident()}"  # concurrent builds never share a file
        c_file = folder / f"{stem}.{tag}.c"
        c_file.write_text(source)
        partial = folder / f"{stem}.{tag}.so"
        result = subprocess.run(
            [cc, *flags, str(c_file), "-o", str(partial), "-lm"], capture_output=True, text=True, check=False
        )
        if result.returncode != 0:
            raise ConfigurationError(f"compiling the rollout with {cc} failed:\n{result.stderr[-2000:]}")
        os.replace(partial, library)  # atomic: concurrent runs never load a half-written file
        os.replace(c_file, folder / f"{stem}.c")  # the source, kept beside the library
        self.cached = False
        self.compile_seconds += time.perf_counter() - start
        return library

    def _mapped(self, n: int) -> ca.Function:
        with self._lock:
            fn = self._maps.get(n)
            if fn is None:
                fn = self._maps[n] = self._rollout.map(n, "thread", self.threads)
            return fn

    # -- evaluation ------------------------------------------------------------------------
    def accumulators(self, candidates: Sequence[np.ndarray]) -> np.ndarray:
        """Final state and accumulators of every candidate, shape (len, n_x)."""
        thetas = np.column_stack([self.priorities.check(c) for c in candidates])
        out = self._mapped(thetas.shape[1])(thetas, self.x0, self.data, self.param_values)
        return np.asarray(out, dtype=float).T

    def evaluate(self, candidates: Sequence[np.ndarray]) -> list[Evaluation]:
        """The evaluations of ``candidates`` (as :func:`softprio_qp.evaluation.evaluate` gives)."""
        if len(candidates) == 0:
            return []
        return [self.summarise(row) for row in self.accumulators(candidates)]

    def summarise(self, row: np.ndarray) -> Evaluation:
        """An :class:`Evaluation` from a final state and its accumulators.

        Margins cover the whole horizon (the compiled episode does not stop at a violation).
        """
        acc = row[2 * self.nv :]
        fitness_fn = self.scenario.fitness
        assert isinstance(fitness_fn, ReachingFitness)
        distance = acc[_ACC["distance"]] / fitness_fn.eps_max
        if fitness_fn.effort == "sum-squared":
            effort = acc[_ACC["effort"]] / (2.0 * fitness_fn.u_max)
        else:
            effort = acc[_ACC["effort"]] / fitness_fn.u_max
        value = -0.5 * (distance + effort)
        raw = float(np.clip(value, -1.0, 0.0)) if np.isfinite(value) else -1.0
        diverged = acc[_ACC["first-diverged"]]
        firsts: list[tuple[float, str]] = []
        for name in ("torque-limit", "joint-limit", "velocity-limit", "collision"):  # the numpy order
            index = acc[_ACC[f"first-{name}"]]
            if name in self.scenario.constraints and index >= 0 and (diverged < 0 or index <= diverged):
                firsts.append((index, name))
        reason = None
        if firsts:
            reason = min(firsts, key=lambda item: item[0])[1]
        elif diverged >= 0:
            reason = "diverged"
        margins = {}
        for name in _CONSTRAINTS:
            m = float(acc[_ACC[f"margin-{name}"]])
            margins[name] = float("inf") if m >= _BIG / 2 else m
        feasible = reason is None
        steps = self.n_steps if diverged < 0 else int(diverged)
        return Evaluation(raw if feasible else -1.0, raw, feasible, reason, margins, steps, self.penalties(row))

    def penalties(self, row: np.ndarray) -> dict[str, float]:
        """Per constraint, ``sum_t sum_i min(margin_ti, 0)^2`` over the episode (i: spheres or joints)."""
        acc = row[2 * self.nv :]
        return {name: float(acc[_ACC[f"penalty-{name}"]]) for name in _CONSTRAINTS}

    def trajectory(self, params: np.ndarray) -> dict[str, np.ndarray]:
        """One episode in detail: joint angles, velocities (T + 1, nv), torques (T, nv),
        end-effector path (T + 1, 3) and the final accumulators."""
        theta = self.priorities.check(params)
        xs, us, ees = self._detail(theta, self.x0, self.data, self.param_values)
        xs = np.asarray(xs).T
        return {
            "theta": xs[:, : self.nv],
            "qd": xs[:, self.nv : 2 * self.nv],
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
        }


def _angle_difference(start: np.ndarray, end: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    """``end (-) start`` per joint [rad], wrapped to (-pi, pi] for continuous joints."""
    d = np.asarray(end, float) - np.asarray(start, float)
    d[continuous] = np.arctan2(np.sin(d[continuous]), np.cos(d[continuous]))
    return d


def _angle_difference_sx(theta: ca.SX, target: ca.SX, continuous: np.ndarray) -> ca.SX:
    parts = []
    for i in range(theta.shape[0]):
        d = target[i] - theta[i]
        parts.append(ca.atan2(ca.sin(d), ca.cos(d)) if continuous[i] else d)
    return ca.vertcat(*parts)
