"""Figures of a learning run (the paper's Fig. 5 panels) and of a benchmark (Fig. 3 / Fig. 6 style).

:func:`run_figures` reads a folder written by ``softprio learn`` (``result.json`` and
``rollout.npz``) and draws a one-page summary (priorities, distance to the goal, clearance,
learning curve), then the priorities over time, the task errors, the end-effector path
with the obstacles, the joint positions, the torques with their limits and the fitness per
generation. :func:`bench_figures` reads a folder written by ``softprio bench``
(``results.json``) and draws the final-fitness distribution of every entry, its learning
curve, mean +- std over the restarts against the manual profile's level (the paper's Fig. 3
and Fig. 6), and the mean +- std of the end-effector path and the torques over the feasible
restarts (Fig. 4). :func:`write_plots` saves whichever applies as PNGs.
Matplotlib runs on its non-interactive ``Agg`` backend: no display is needed.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigurationError
from .records import write_atomically
from .userfiles import history_entries, read_arrays, read_json


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _profile_labels(n_profiles: int, task_names: list[str]) -> list[str]:
    """Names of the priority profiles: one per task, or per task pair (GHC) and activations."""
    n = len(task_names)
    if n_profiles == n:
        return [f"alpha {name}" for name in task_names]
    pairs = [f"alpha {task_names[i]} over {task_names[j]}" for i in range(n) for j in range(i + 1, n)]
    if n_profiles == len(pairs):
        return pairs
    if n_profiles == len(pairs) + n:
        return pairs + [f"activation {name}" for name in task_names]
    return [f"alpha {k + 1}" for k in range(n_profiles)]


def _draw_obstacles(ax: Any, obstacles: list[Any], dims: tuple[int, int]) -> None:
    """Boxes as their axis-aligned footprint on the plane ``dims`` (labelled once), moving
    spheres as the band they sweep."""
    from matplotlib.patches import Circle, Rectangle

    from .obstacles import Box, MovingSphere

    for k, ball in enumerate(o for o in obstacles if isinstance(o, MovingSphere)):
        ends = np.array([ball.start, ball.end])[:, list(dims)]
        ax.plot(*ends.T, color="C3", alpha=0.6, linestyle="--", label="moving ball's centre" if k == 0 else None)
        for end in ends:  # the ball where it starts and where it stops
            ax.add_patch(Circle(tuple(end), ball.radius, color="C3", alpha=0.25, zorder=0))

    for k, box in enumerate(o for o in obstacles if isinstance(o, Box)):
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        corners = box.center + (signs * box.half_extents) @ box.rotation.T
        lo, hi = corners[:, list(dims)].min(axis=0), corners[:, list(dims)].max(axis=0)
        ax.add_patch(Rectangle(lo, *(hi - lo), color="0.6", alpha=0.5, label="obstacle" if k == 0 else None, zorder=0))


def check_run_files(result: Any, data: dict[str, np.ndarray], folder: Path) -> None:
    """Refuse a ``result.json`` / ``rollout.npz`` pair the figures cannot draw, naming what is wrong:
    the fields the titles and curves read, and arrays of consistent shapes (one row per state)."""
    where = f"{folder}/result.json"
    if not isinstance(result, dict):
        raise ConfigurationError(f"{where} must hold a JSON object, got {type(result).__name__}")
    for key, kind in (("scenario", str), ("controller", str), ("seed", int), ("fitness", (int, float))):
        if isinstance(result.get(key), bool) or not isinstance(result.get(key), kind):
            raise ConfigurationError(f"{where}: {key!r} is missing or of the wrong type")
    manual = result.get("manual_fitness")
    if manual is not None and (isinstance(manual, bool) or not isinstance(manual, (int, float))):
        raise ConfigurationError(f"{where}: 'manual_fitness' must be a number or null")
    history_entries(result.get("history", []), where)
    missing = [k for k in ("t", "q", "u", "alpha", "task_errors", "end_effector") if k not in data]
    if missing:
        raise ConfigurationError(f"{folder} holds no readable learning run (rollout.npz lacks {missing})")
    t = data["t"]
    if t.ndim != 1 or len(t) < 2 or not np.issubdtype(t.dtype, np.number):
        raise ConfigurationError(f"{folder}/rollout.npz: 't' must be a 1-D array of at least 2 times, got {t.shape}")
    n = len(t)
    for key, rows in (("q", (n,)), ("u", (n - 1, n)), ("alpha", (n - 1, n)), ("task_errors", (n - 1, n))):
        a = data[key]
        if a.ndim != 2 or len(a) not in rows or a.shape[1] == 0 or not np.issubdtype(a.dtype, np.number):
            raise ConfigurationError(f"{folder}/rollout.npz: {key!r} must be (states, k) for {n} states, got {a.shape}")
    ee = data["end_effector"]
    if ee.ndim != 2 or len(ee) != n or ee.shape[1] < 3 or not np.issubdtype(ee.dtype, np.number):
        raise ConfigurationError(f"{folder}/rollout.npz: 'end_effector' must be ({n}, 3), got {ee.shape}")


def run_figures(folder: str | Path) -> dict[str, Any]:
    """The Fig. 5 panels of the learning run in ``folder``, by file stem.

    Raises:
        ConfigurationError: When ``folder`` has no ``result.json`` / ``rollout.npz``.
    """
    result, data, scenario = _read_run(Path(folder))
    plt = _pyplot()
    t, errors = data["t"], data["task_errors"]
    if scenario is not None:
        task_names = [task.name for task in scenario.tasks]
    else:
        task_names = [f"task {k + 1}" for k in range(errors.shape[1] if errors.ndim == 2 else 0)]
    title = f"{result['scenario']} / {result['controller']} / seed {result['seed']}: fitness {result['fitness']:.4f}"
    figures: dict[str, Any] = {"summary": _summary_figure(plt, result, data, scenario, task_names, title)}
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    alpha = data["alpha"]
    for k, label in enumerate(_profile_labels(alpha.shape[1], task_names)):
        ax.plot(t[: len(alpha)], alpha[:, k], label=label)
    ax.set(xlabel="time [s]", ylabel="priority alpha(t) [-]", title=f"priorities: {title}", ylim=(-0.05, 1.05))
    ax.legend(loc="best", fontsize=8)
    figures["priorities"] = fig
    figures["task_errors"] = _task_errors_figure(plt, t, errors, scenario, task_names)
    figures["end_effector_path"] = _path_figure(plt, t, data["end_effector"], scenario)
    figures["joints"] = _joints_figure(plt, t, data["q"], scenario)
    figures["torques"] = _torques_figure(plt, t, data["u"], scenario)
    figures["fitness"] = _fitness_figure(plt, result)
    return figures


def _read_run(folder: Path) -> tuple[dict[str, Any], dict[str, np.ndarray], Any]:
    """A learning run's result, its rollout's arrays (both checked) and its scenario, or
    ``None`` for a scenario built in Python and not registered (generic labels then)."""
    result_path, rollout_path = folder / "result.json", folder / "rollout.npz"
    if not result_path.is_file() or not rollout_path.is_file():
        raise ConfigurationError(
            f"{folder} holds no learning run (expected result.json and rollout.npz from 'softprio learn')"
        )
    result = read_json(result_path, "learning result (result.json)")
    data = read_arrays(rollout_path, "rollout (rollout.npz)")
    check_run_files(result, data, folder)
    try:
        from .scenarios import make

        return result, data, make(result["scenario"])
    except Exception:  # a scenario built in Python and not registered: generic labels
        return result, data, None


def _task_errors_figure(plt: Any, t: np.ndarray, errors: np.ndarray, scenario: Any, task_names: list[str]) -> Any:
    """The task errors, one axis per unit: a posture error of radians beside Cartesian errors of
    centimetres would hide them."""
    units = _task_units(scenario, errors.shape[1] if errors.ndim == 2 else 0)
    groups = list(dict.fromkeys(units)) or ["m or rad"]
    fig, axes = plt.subplots(len(groups), 1, figsize=(7, 2.6 + 1.8 * len(groups)), dpi=110, sharex=True, squeeze=False)
    for ax, unit in zip(axes[:, 0], groups):
        for k in [k for k, u in enumerate(units) if u == unit]:
            name = task_names[k] if k < len(task_names) else f"task {k + 1}"
            ax.plot(t[: len(errors)], errors[:, k], label=name)
        ax.set(xlabel="time [s]", ylabel=f"error to the final target [{unit}]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    axes[0, 0].set_title("task errors")
    fig.tight_layout()
    return fig


def _path_figure(plt: Any, t: np.ndarray, ee: np.ndarray, scenario: Any) -> Any:
    """The end effector's path in the three coordinate planes, with the obstacles and goals."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5), dpi=110)
    goals = scenario.goal_points if scenario is not None else None
    for ax, (i, j) in zip(axes, ((0, 1), (0, 2), (1, 2))):
        names = "xyz"
        if scenario is not None:
            _draw_obstacles(ax, list(scenario.obstacles), (i, j))
        ax.plot(ee[:, i], ee[:, j], color="C0", label="end-effector path")
        ax.plot(ee[0, i], ee[0, j], "o", color="C2", label="start")
        ax.plot(ee[-1, i], ee[-1, j], "s", color="C1", markersize=7, label=f"end (t = {t[-1]:.1f} s)")
        for k, point in enumerate([] if goals is None else goals):  # the end effector's, then the others'
            label = "goal" if k == 0 or scenario is None else f"goal of {scenario.fitness_frames[k - 1]}"
            ax.plot(point[i], point[j], "*" if k == 0 else "x", color="C3", markersize=12 if k == 0 else 8, label=label)
        plane = f"{names[i]}-{names[j]} plane"
        ax.set(xlabel=f"{names[i]} [m]", ylabel=f"{names[j]} [m]", title=f"end-effector path, {plane}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def _joints_figure(plt: Any, t: np.ndarray, q: np.ndarray, scenario: Any) -> Any:
    angles = scenario.robot.joint_angles_trajectory(q) if scenario is not None else q
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for k in range(angles.shape[1]):
        line = ax.plot(t, angles[:, k], label=f"joint {k + 1}")[0]
        if scenario is not None and scenario.robot.bounded[k]:
            for bound in (scenario.robot.lower[k], scenario.robot.upper[k]):
                ax.axhline(float(bound), color=line.get_color(), linestyle=":", linewidth=0.8)
    ax.set(xlabel="time [s]", ylabel="joint position [rad] (dotted: limits)", title="joint positions")
    ax.legend(loc="best", fontsize=8, ncol=2)
    return fig


def _torques_figure(plt: Any, t: np.ndarray, u: np.ndarray, scenario: Any) -> Any:
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for k in range(u.shape[1]):
        line = ax.plot(t[: len(u)], u[:, k], label=f"joint {k + 1}")[0]
        if scenario is not None:
            limit = float(scenario.robot.effort_limit[k])
            ax.axhline(limit, color=line.get_color(), linestyle=":", linewidth=0.8)
            ax.axhline(-limit, color=line.get_color(), linestyle=":", linewidth=0.8)
    ax.set(xlabel="time [s]", ylabel="torque [N.m] (dotted: limits)", title="joint torques")
    ax.legend(loc="best", fontsize=8, ncol=2)
    return fig


def _fitness_figure(plt: Any, result: dict[str, Any]) -> Any:
    history = result.get("history", [])
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    if history:
        gens = [h["generation"] for h in history]
        ax.plot(gens, [h["best_so_far"] for h in history], label="best so far", linewidth=3, alpha=0.35)
        ax.plot(gens, [h["mean"] for h in history], label="mean of the generation", alpha=0.7)
        # markers on top: the best of each generation stays visible where it is the best so far
        ax.plot(gens, [h["best"] for h in history], "o", markersize=3, label="best of the generation", zorder=3)
        ax.xaxis.set_major_locator(_integer_ticks())
    if result.get("manual_fitness") is not None:
        ax.axhline(result["manual_fitness"], color="0.4", linestyle="--", label="manual profile")
    ax.set(xlabel="generation", ylabel="fitness [-]", title="fitness per generation")
    ax.legend(loc="best", fontsize=8)
    return fig


def _summary_figure(
    plt: Any, result: dict[str, Any], data: dict[str, Any], scenario: Any, names: list[str], title: str
) -> Any:
    """One page: the priorities, the end-effector's distance to the goal, the clearance to the
    obstacles and the fitness per generation."""
    t, alpha, ee = data["t"], data["alpha"], data["end_effector"]
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5), dpi=110)
    ax = axes[0, 0]
    for k, label in enumerate(_profile_labels(alpha.shape[1], names)):
        ax.plot(t[: len(alpha)], alpha[:, k], label=label)
    ax.set(xlabel="time [s]", ylabel="priority alpha(t) [-]", title="priorities", ylim=(-0.05, 1.05))
    ax.legend(loc="best", fontsize=8)
    ax = axes[0, 1]
    goals = scenario.goal_points if scenario is not None else None
    if goals is not None:
        distance = np.linalg.norm(ee - goals[0], axis=1)
        ax.plot(t[: len(distance)], 100.0 * distance, label="end-effector to goal")
        ax.annotate(f"{100.0 * distance[-1]:.1f} cm at {t[-1]:.1f} s", (t[len(distance) - 1], 100.0 * distance[-1]),
                    textcoords="offset points", xytext=(-90, 12), fontsize=8)  # fmt: skip
    ax.set(xlabel="time [s]", ylabel="distance [cm]", title="distance to the goal")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1, 0]
    clearance = data.get("clearance")
    if clearance is not None and len(clearance):
        ax.plot(t[: len(clearance)], 100.0 * np.asarray(clearance), label="closest link cover to an obstacle")
        ax.axhline(0.0, color="C3", linestyle="--", linewidth=1, label="contact")
    ax.set(xlabel="time [s]", ylabel="clearance [cm]", title="clearance to the obstacles")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1, 1]
    history = result.get("history", [])
    if history:
        ax.plot([h["generation"] for h in history], [h["best_so_far"] for h in history], label="best so far")
        ax.xaxis.set_major_locator(_integer_ticks())
    if result.get("manual_fitness") is not None:
        ax.axhline(result["manual_fitness"], color="0.4", linestyle="--", label="manual profile")
    ax.set(xlabel="generation", ylabel="fitness [-]", title="learning")
    ax.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _integer_ticks() -> Any:
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(integer=True)


def _task_units(scenario: Any, n_tasks: int) -> list[str]:
    """The unit of each task's error norm: metres for positions, radians for postures."""
    if scenario is None:
        return ["m or rad"] * n_tasks
    from .tasks import FramePoseTask, FramePositionTask, PostureTask

    units = []
    for task in scenario.tasks[:n_tasks]:
        if isinstance(task, PostureTask):
            units.append("rad")
        elif isinstance(task, FramePositionTask):
            units.append("m")
        elif isinstance(task, FramePoseTask):
            units.append("m and rad (pose)")
        else:
            units.append("task units")
    return units


def bench_figures(folder: str | Path) -> dict[str, Any]:
    """The figures of the benchmark in ``folder``, by file stem: per mission ``mission_NAME``
    (its entries' final fitness distributions and learning curves) and ``paths_NAME`` (Fig. 4,
    when it has feasible learned runs)."""
    from .bench import BenchResult

    result = BenchResult.load(Path(folder) / "results.json")
    plt = _pyplot()
    figures: dict[str, Any] = {}
    for scenario in dict.fromkeys(row["scenario"] for row in result.rows):
        rows = [r for r in result.rows if r["scenario"] == scenario]
        fig, (ax_fitness, ax_curves) = plt.subplots(1, 2, figsize=(6.0 + 0.7 * len(rows), 4.8), dpi=110)
        _fitness_distributions(ax_fitness, rows, scenario)
        _learning_curves(ax_curves, rows, scenario)
        fig.tight_layout()
        figures[f"mission_{scenario}"] = fig
        paths = _mean_paths_figure(result, scenario)
        if paths is not None:
            figures[f"paths_{scenario}"] = paths
    return figures


def _fitness_distributions(ax: Any, rows: list[dict[str, Any]], scenario: str) -> None:
    """Box plots of the entries' final fitness, every run a point (crosses: infeasible)."""
    samples = [[run["fitness"] for run in r["runs"]] for r in rows]
    labels = [f"{r['controller']}\n{r['init']}" for r in rows]
    ax.boxplot(samples, showfliers=False)
    rng = np.random.default_rng(0)  # jitter for the points only
    for k, values in enumerate(samples):
        feasible = np.array([run["feasible"] for run in rows[k]["runs"]], dtype=bool)
        x = k + 1 + rng.uniform(-0.12, 0.12, len(values))
        y = np.asarray(values, dtype=float)
        ax.plot(x[feasible], y[feasible], "o", color="C0", alpha=0.7, label="feasible run" if k == 0 else None)
        ax.plot(x[~feasible], y[~feasible], "x", color="C3", label="infeasible run (-1)" if k == 0 else None)
    ax.set_xticks(range(1, len(rows) + 1), labels, fontsize=8)
    ax.set(xlabel="entry", ylabel="final fitness [-]", title=f"{scenario}: final fitness per run")
    ax.legend(loc="best", fontsize=8)


def _learning_curves(ax: Any, rows: list[dict[str, Any]], scenario: str) -> None:
    """Mean +- std over the runs of each entry's best fitness so far, per generation."""
    for row in rows:
        curves = [run["curve"] for run in row["runs"] if run["curve"]]
        label = f"{row['controller']} ({row['optimizer']}, {row['init']})"
        if not curves:  # the manual profile: a level
            ax.axhline(row["fitness_mean"], color="0.4", linestyle="--", label=label)
            continue
        length = min(len(c) for c in curves)
        stack = np.array([c[:length] for c in curves])
        gens = np.arange(1, length + 1)
        mean, std = stack.mean(axis=0), stack.std(axis=0)
        line = ax.plot(gens, mean, label=f"{label}, mean +- std")[0]
        ax.fill_between(gens, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    ax.xaxis.set_major_locator(_integer_ticks())
    ax.set(xlabel="generation", ylabel="best fitness so far [-]", title=f"{scenario}: learning curves")
    ax.legend(loc="best", fontsize=7)


def _mean_paths_figure(result: Any, scenario_name: str) -> Any:
    """The paper's Fig. 4: mean +- std over the feasible restarts of each learned entry of the
    end-effector coordinates and of the joint torques (the runs replayed from their parameters
    on the numpy engine), or ``None`` when no entry has a feasible learned run."""
    from .problem import Problem
    from .rollout import RolloutEngine
    from .scenarios import make as make_scenario

    rows = [r for r in result.rows if r["scenario"] == scenario_name and r["optimizer"] != "none"]
    batches = []
    for row in rows:
        feasible = [run for run in row["runs"] if run["feasible"] and run.get("params")]
        if feasible:
            batches.append((row, feasible))
    if not batches:
        return None
    scenario = make_scenario(scenario_name)
    plt = _pyplot()
    fig, axes = plt.subplots(len(batches), 2, figsize=(12, 3.6 * len(batches)), dpi=110, squeeze=False)
    goals = scenario.goal_points
    for (row, runs), (ax_path, ax_torque) in zip(batches, axes):
        problem = Problem.of(
            scenario, row["controller"], stop_on_violation=False, controller_options=row["controller_options"]
        )
        engine = RolloutEngine(problem)
        episodes = [engine.run(np.asarray(run["params"], dtype=float), detail=False) for run in runs]
        paths = np.array([e.end_effector for e in episodes])
        torques = np.array([e.u for e in episodes])
        t, tu = episodes[0].t, episodes[0].t[:-1]
        for k, axis in enumerate("xyz"):
            mean, std = paths[:, :, k].mean(axis=0), paths[:, :, k].std(axis=0)
            line = ax_path.plot(t, mean, label=f"{axis} mean +- std")[0]
            ax_path.fill_between(t, mean - std, mean + std, color=line.get_color(), alpha=0.25)
            if goals is not None:
                ax_path.axhline(goals[0, k], color=line.get_color(), linestyle=":", linewidth=1)
        ax_path.set(
            xlabel="time [s]",
            ylabel="end-effector position [m]",
            title=f"{row['controller']} ({row['init']} init): {len(runs)} feasible runs; dotted: goal",
        )
        ax_path.legend(loc="best", fontsize=8)
        for j in range(torques.shape[2]):
            mean, std = torques[:, :, j].mean(axis=0), torques[:, :, j].std(axis=0)
            line = ax_torque.plot(tu, mean, linewidth=1, label=f"joint {j + 1}")[0]
            ax_torque.fill_between(tu, mean - std, mean + std, color=line.get_color(), alpha=0.2)
        ax_torque.set(xlabel="time [s]", ylabel="torque [N.m]", title="joint torques, mean +- std")
        ax_torque.legend(loc="best", fontsize=7, ncol=2)
    fig.suptitle(f"{scenario_name}: mean and spread of the learned motions (paper Fig. 4)")
    fig.tight_layout()
    return fig


def write_plots(folder: str | Path, out: str | Path | None = None) -> list[Path]:
    """Write the PNGs of the run or benchmark in ``folder`` (into ``out``, default ``folder``).

    Raises:
        ConfigurationError: When ``folder`` holds neither a learning run nor a benchmark.
    """
    folder = Path(folder)
    if (folder / "results.json").is_file():
        figures = bench_figures(folder)
    elif (folder / "result.json").is_file():
        figures = run_figures(folder)
    else:
        raise ConfigurationError(
            f"{folder} holds neither a learning run (result.json + rollout.npz) nor a benchmark (results.json)"
        )
    target = Path(out) if out is not None else folder
    target.mkdir(parents=True, exist_ok=True)
    plt = _pyplot()
    paths = []
    for name, fig in figures.items():
        path = target / f"{name}.png"
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png")
        write_atomically(path, buffer.getvalue())  # whole, or the previous figure
        plt.close(fig)
        paths.append(path)
    return paths
