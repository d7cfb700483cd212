"""Replay a priority profile in pybullet beside the Pinocchio simulation it was learned on.

The same controller, tasks and priorities drive both simulations (the controller reads the
state of the simulator it runs in, closed loop); both run to the horizon whatever happens.
The report gives the two fitnesses, the end-effector path difference (RMS and worst), the
collisions our sphere cover sees in each, the exact distance of the links' collision meshes to
each obstacle along the Pinocchio run (coal), and the collisions pybullet sees between the
links' own collision meshes and the obstacles. ``render`` draws frames offscreen
(TinyRenderer) into a GIF or a PNG contact sheet. ``sim="mujoco"`` replays in MuJoCo instead
(:mod:`softprio_qp.simulators.mujoco_sim`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .contexts import replayed_problem
from .cover_check import mesh_clearances
from .errors import ConfigurationError
from .problem import Problem
from .records import Rollout
from .rollout import RolloutEngine
from .scenarios import Scenario
from .scenarios import make as make_scenario
from .simulators.base import check_substeps
from .standing import StandingReport, standing_report
from .userfiles import field, number_vector, read_json

#: pybullet (or MuJoCo) steps per control period of a replay (the CLI's default too).
REPLAY_SUBSTEPS = 4
#: The validation simulators a profile replays in.
SIMULATORS = ("pybullet", "mujoco")


@dataclass(frozen=True)
class ReplayReport:
    """Pinocchio and pybullet (or MuJoCo) runs of one profile, compared.

    Attributes:
        reference: The Pinocchio rollout.
        replay: The pybullet rollout (margins from our cover on pybullet's states).
        path_rms_m: RMS distance between the two end-effector paths [m].
        path_max_m: Largest distance between them [m].
        mesh_distance_m: Smallest distance of pybullet's link meshes to each obstacle, by
            obstacle name [m] (negative: contact; capped at the query distance).
        mesh_contact_time_s: Time of pybullet's first mesh contact, or ``None``.
        query_distance_m: Distances at or above this were not resolved further [m] (MuJoCo:
            the value of an obstacle without contact).
        simulator: ``"pybullet"`` or ``"mujoco"``. With MuJoCo the "mesh" figures are its
            contacts of the cover spheres (it reports penetrations, not distances apart).
        standing: On a mission with contacts, how the replay stood (its soles, base and centre
            of mass against the Pinocchio run: :mod:`softprio_qp.standing`); else ``None``.
        miss_m: The end effector's distance to its goal at the end, in Pinocchio and in the
            replay [m].
        reached: The mission's success test (:meth:`~softprio_qp.scenarios.Scenario.reached`)
            in Pinocchio and in the replay; on contacts, the replay's also asks that the robot
            stayed up (:attr:`StandingReport.stayed_up <softprio_qp.standing.StandingReport>`).
        coal_distance_m: The Pinocchio run's smallest exact distance from the links' collision
            meshes to each obstacle, by name [m] (coal, every step:
            :func:`softprio_qp.cover_check.mesh_clearances`): what the cover's margin bounds.
            The fitness and the feasibility read the cover; this is the mesh's own figure beside it.
    """

    reference: Rollout
    replay: Rollout
    path_rms_m: float
    path_max_m: float
    mesh_distance_m: dict[str, float]
    mesh_contact_time_s: float | None
    query_distance_m: float = 0.1
    simulator: str = "pybullet"
    standing: StandingReport | None = None
    miss_m: tuple[float, float] = (float("nan"), float("nan"))
    reached: tuple[bool, bool] = (False, False)
    coal_distance_m: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def reference_collides(self) -> bool:
        """Our cover touches an obstacle in the Pinocchio run."""
        return bool(self.reference.margins.get("collision", np.inf) < 0.0)

    @property
    def replay_collides(self) -> bool:
        """pybullet's link meshes touch an obstacle."""
        return self.mesh_contact_time_s is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            "pinocchio": {
                "fitness": self.reference.fitness,
                "feasible": self.reference.feasible,
                "miss_m": self.miss_m[0],
                "reached": self.reached[0],
                "reason": self.reference.reason,
                "margins": self.reference.margins,
                "coal_distance_m": self.coal_distance_m,
            },
            self.simulator: {
                "fitness": self.replay.fitness,
                "feasible": self.replay.feasible,
                "miss_m": self.miss_m[1],
                "reached": self.reached[1],
                "reason": self.replay.reason,
                "margins": self.replay.margins,
                "mesh_distance_m": self.mesh_distance_m,
                "mesh_contact_time_s": self.mesh_contact_time_s,
            },
            "path_rms_m": self.path_rms_m,
            "path_max_m": self.path_max_m,
            **({"standing": self.standing.to_dict()} if self.standing is not None else {}),
        }


def replay(
    scenario: Scenario | str,
    controller: str = "uf",
    params: np.ndarray | str = "manual",
    *,
    controller_options: dict[str, Any] | None = None,
    substeps: int = REPLAY_SUBSTEPS,
    render: str | Path | None = None,
    frames: int = 40,
    html: str | Path | None = None,
    reference: Rollout | None = None,
    sim: str = "pybullet",
    exact_distances: bool = True,
) -> ReplayReport:
    """Run ``params`` with ``controller`` in Pinocchio and in pybullet (or MuJoCo) and compare.

    Args:
        scenario: The mission (or its registered name).
        controller: Controller name (built with the scenario's tuned options).
        params: Priority parameters or ``"manual"``.
        controller_options: Options over the scenario's tuned ones.
        substeps: The validation simulator's steps per control period.
        render: ``.gif`` (an animation of ``frames`` frames) or ``.png`` (a sheet of 6); pybullet only.
        frames: Frames of the GIF.
        html: Also write the replayed run as an interactive 3D scene to this ``.html`` file.
        reference: The Pinocchio rollout of these ``params`` when the caller already ran it (a
            whole detailed episode: a learning run's ``rollout`` that reached the horizon).
        sim: ``"pybullet"`` (the links' own collision shapes) or ``"mujoco"`` (MuJoCo's reading
            of the URDF, colliding through the package's cover spheres).
        exact_distances: Book coal's mesh distances (``coal_distance_m``; seconds on a run
            that grazes an obstacle long), or leave them empty.

    Raises:
        ConfigurationError: For a ``render`` or ``html`` file of another kind, or a
            ``reference`` that is not a whole detailed episode of ``params``, an unknown ``sim``,
            or ``render`` with MuJoCo.
    """
    scenario = make_scenario(scenario) if isinstance(scenario, str) else scenario
    _check_outputs(sim, render, html, bool(scenario.contacts))
    substeps = check_substeps(substeps)  # before any work
    problem = Problem.of(scenario, controller, stop_on_violation=False, controller_options=controller_options)
    if reference is None:
        reference = RolloutEngine(problem).run(params, detail=True)
    else:
        _check_reference(reference, scenario, params)
    simulator = _validation_simulator(sim, scenario, substeps)
    try:
        engine = RolloutEngine(problem, simulator=simulator)
        replayed = engine.run(params, detail=True)
        mesh, contact_time = _mesh_contacts(simulator, scenario, replayed)
        if render is not None:
            _render(simulator, scenario, replayed, Path(render), frames)
        if html is not None:
            from .viewer import write_html

            write_html(scenario, replayed, html, sole_forces=getattr(simulator, "sole_forces", None) or None)
    finally:
        simulator.close()
    report = _compared(scenario, reference, replayed, (mesh, contact_time, simulator.query_distance), sim)
    return _with_mesh_distances(report, scenario) if exact_distances else report


def _with_mesh_distances(report: ReplayReport, scenario: Scenario) -> ReplayReport:
    """``report`` with its Pinocchio run's exact mesh distances (coal) booked."""
    exact = mesh_clearances(scenario.robot, scenario.obstacles, report.reference.q, report.reference.t)
    return dataclasses.replace(report, coal_distance_m=exact)


def _compared(
    scenario: Scenario, reference: Rollout, replayed: Rollout, contacts: tuple[Any, Any, float], sim: str
) -> ReplayReport:
    """The :class:`ReplayReport` of the two runs: their paths, how the replay stood (on contacts),
    the misses and the success test in both; ``contacts`` the replay's mesh figures."""
    gap = _path_gap(reference, replayed)
    rms, worst = float(np.sqrt(np.mean(gap**2))), float(gap.max())
    standing = (
        standing_report(scenario.robot, scenario.contacts, reference.q, replayed.q) if scenario.contacts else None
    )
    miss = (float(scenario.miss(reference.end_effector)), float(scenario.miss(replayed.end_effector)))
    reached = (
        scenario.reached(reference.feasible, reference.end_effector),
        scenario.reached(replayed.feasible, replayed.end_effector) and (standing is None or standing.stayed_up),
    )
    mesh, contact_time, query = contacts
    return ReplayReport(reference, replayed, rms, worst, mesh, contact_time, query, sim, standing, miss, reached)


def _path_gap(reference: Rollout, replayed: Rollout) -> np.ndarray:
    """The distance between the two end-effector paths at each state both reached [m]."""
    n = min(len(reference.end_effector), len(replayed.end_effector))
    return np.asarray(np.linalg.norm(reference.end_effector[:n] - replayed.end_effector[:n], axis=1))


def _check_outputs(sim: str, render: str | Path | None, html: str | Path | None, contacts: bool = False) -> None:
    """Refuse an unknown simulator, pybullet for a mission on contacts, or a render or HTML file
    of another kind, before any work."""
    if sim not in SIMULATORS:
        raise ConfigurationError(f"the replay's simulator must be one of {list(SIMULATORS)}, got {sim!r}")
    if contacts and sim != "mujoco":
        raise ConfigurationError(
            "a mission on contacts replays on MuJoCo's floor (--sim mujoco); its pybullet replay has no floor contact"
        )
    if render is not None and sim != "pybullet":
        raise ConfigurationError("--render draws pybullet's frames: replay with --sim pybullet (or use --html)")
    if render is not None and Path(render).suffix.lower() not in (".gif", ".png"):
        raise ConfigurationError(f"--render takes a .gif or .png file, got {render}")
    if html is not None and Path(html).suffix.lower() not in (".html", ".htm"):
        raise ConfigurationError(f"--html takes a .html file, got {html}")


def _mesh_contacts(simulator: Any, scenario: Scenario, replayed: Rollout) -> tuple[dict[str, float], float | None]:
    """The smallest mesh distance to each obstacle over the replay [m], and the time of the
    first contact (``None`` without one)."""
    distances = simulator.distances[: replayed.steps + 1]
    names = [o.name for o in scenario.obstacles]
    if not names:
        return {}, None
    mesh = {name: float(distances[:, k].min()) for k, name in enumerate(names)}
    contact_rows = np.flatnonzero((distances < 0.0).any(axis=1))
    return mesh, (float(replayed.t[contact_rows[0]]) if len(contact_rows) else None)


def _validation_simulator(sim: str, scenario: Scenario, substeps: int) -> Any:
    """The pybullet or MuJoCo simulator of ``scenario``'s robot and obstacles."""
    if sim == "mujoco":
        from .simulators.mujoco_sim import MujocoSimulator as Kind
    else:
        from .simulators.pybullet_sim import PybulletSimulator as Kind  # type: ignore[assignment]
    robot, dt, damping = scenario.robot, scenario.dt, scenario.joint_damping
    common: dict[str, Any] = {
        "substeps": substeps, "damping": damping, "obstacles": scenario.obstacles, "plant": scenario.plant
    }  # fmt: skip
    if scenario.contacts:  # MuJoCo only (checked): its floor under the soles
        common["contacts"] = scenario.contacts
    return Kind(robot, dt, **common)


def _check_reference(reference: Rollout, scenario: Scenario, params: np.ndarray | str) -> None:
    """A given reference rollout must be a whole detailed episode of ``params``."""
    whole = reference.steps == scenario.n_steps and len(reference.end_effector) == reference.steps + 1
    if not whole:
        raise ConfigurationError(
            f"the reference rollout must be a whole episode in detail ({scenario.n_steps} steps, "
            f"{scenario.n_steps + 1} end-effector positions); got {reference.steps} steps and "
            f"{len(reference.end_effector)} positions"
        )
    if not isinstance(params, str):
        given = np.asarray(params, dtype=float).ravel()
        if given.shape != reference.params.shape or not np.array_equal(given, reference.params):
            raise ConfigurationError("the reference rollout was run with other priority parameters than params")


class LearnedRun(NamedTuple):
    """What a ``softprio learn`` folder holds: the mission (a run over contexts: its variant),
    the controller's name and options, the learned priority parameters."""

    scenario: Scenario
    controller: str
    options: dict[str, Any] | None
    params: np.ndarray


def learned_run(folder: str | Path) -> LearnedRun:
    """The run in ``folder`` (its ``result.json``, read as data and checked).

    Raises:
        ConfigurationError: When ``folder`` holds no run or a malformed one (naming the key).
    """
    path = Path(folder) / "result.json"
    if not path.is_file():
        raise ConfigurationError(f"{folder} holds no learning run (expected {path})")
    result = read_json(path, "learning result (result.json)")
    if not isinstance(result, dict):
        raise ConfigurationError(f"{path} must hold a JSON object, got {type(result).__name__}")
    options = result.get("controller_options")
    if options is not None and not isinstance(options, dict):
        raise ConfigurationError(f"{path}: 'controller_options' must be an object")
    scenario = make_scenario(field(result, "scenario", str, str(path)))
    params = number_vector(field(result, "params", list, str(path)), f"{path}: 'params'")
    # a run over contexts: its own variant (per-context) or its profile at the nominal context
    scenario, params = replayed_problem(scenario, params, result.get("contexts"), str(path))
    return LearnedRun(scenario, field(result, "controller", str, str(path)), options or None, params)


def replay_run(folder: str | Path, **kwargs: Any) -> ReplayReport:
    """:func:`replay` of the learned profile in ``folder`` (a ``softprio learn`` output)."""
    run = learned_run(folder)
    return replay(run.scenario, run.controller, run.params, controller_options=run.options, **kwargs)


def _render(sim: Any, scenario: Scenario, rollout: Rollout, path: Path, frames: int) -> None:
    """Pose pybullet's robot along ``rollout`` and draw frames into ``path``."""
    from PIL import Image, ImageDraw

    count = 6 if path.suffix.lower() == ".png" else max(2, int(frames))
    picks = np.linspace(0, len(rollout.q) - 1, count).astype(int)
    goals = scenario.goal_points
    goal = np.array([0.0, 0.0, 0.8]) if goals is None else goals[0]
    for point in [] if goals is None else goals:
        sim.add_marker(point)  # the goals, red
    target = 0.5 * goal + [0.0, 0.0, 0.2]
    # the camera looks across the base-to-goal direction, from above: the obstacles between
    # the arm and its goal (a wall, a table) are then seen edge-on, not in front of the arm
    yaw = float(np.degrees(np.arctan2(goal[1], goal[0])))
    images = []
    for k in picks:
        sim.reset(rollout.q[k], rollout.qd[k])
        frame = Image.fromarray(sim.render(target=target, yaw=yaw, pitch=-35.0, distance=1.9))
        ImageDraw.Draw(frame).text((8, 6), f"t = {rollout.t[k]:.1f} s  (red: goal)", fill=(0, 0, 0))
        images.append(np.asarray(frame))
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        first, *rest = [Image.fromarray(img) for img in images]
        first.save(path, save_all=True, append_images=rest, duration=int(1000 * rollout.t[-1] / count), loop=0)
    else:
        height, width, _ = images[0].shape
        sheet = np.zeros((2 * height, 3 * width, 3), dtype=np.uint8)
        for i, img in enumerate(images):
            r, c = divmod(i, 3)
            sheet[r * height : (r + 1) * height, c * width : (c + 1) * width] = img
        Image.fromarray(sheet).save(path)
