"""Figures (real, non-blank PNGs with labelled axes) and the pybullet replay."""

from __future__ import annotations

import dataclasses
import json

import matplotlib.image
import numpy as np
import pytest

from softprio_qp import learn, rollout, scenarios
from softprio_qp.browser import find_chromium, screenshot
from softprio_qp.cli import main
from softprio_qp.errors import ConfigurationError
from softprio_qp.plots import bench_figures, run_figures, write_plots
from softprio_qp.problem import Problem
from softprio_qp.replay import replay, replay_run
from softprio_qp.rollout import RolloutEngine
from softprio_qp.run_config import Keep


@pytest.fixture(scope="module")
def learned_jaco(tmp_path_factory):
    """A short jaco-wall learning run (compiled backend when it can), written to a folder."""
    out = tmp_path_factory.mktemp("jaco")
    learn("jaco-wall", generations=15, seed=0, keep=Keep(out=out))
    return out


def _assert_png(path, min_width=500, min_height=300):
    image = matplotlib.image.imread(path)
    height, width = image.shape[:2]
    assert width >= min_width and height >= min_height, (path, image.shape)
    rgb = image[..., :3]
    assert rgb.std() > 0.02, f"{path} looks blank"
    # drawn content: a fair share of pixels is not background white
    assert np.mean(rgb.min(axis=-1) < 0.9) > 0.01, f"{path} is almost all white"


def _assert_labelled(fig):
    for ax in fig.axes:
        assert ax.get_xlabel() and ax.get_ylabel(), ax.get_title()
        assert ax.get_legend() is not None, ax.get_title()
        assert ax.get_legend().get_texts(), ax.get_title()


def test_run_plots_are_labelled_pngs(learned_jaco, tmp_path):
    figures = run_figures(learned_jaco)
    assert list(figures)[0] == "summary"  # written first
    assert set(figures) == {"summary", "priorities", "task_errors", "end_effector_path", "joints", "torques", "fitness"}
    for fig in figures.values():
        _assert_labelled(fig)
    legend = [t.get_text() for t in figures["priorities"].axes[0].get_legend().get_texts()]
    assert legend == ["alpha end-effector", "alpha link 4", "alpha posture"]
    units = [ax.get_ylabel() for ax in figures["task_errors"].axes]  # one axis per unit
    assert units == ["error to the final target [m]", "error to the final target [rad]"]
    assert main(["plot", str(learned_jaco), "--out", str(tmp_path)]) == 0
    for name in figures:
        _assert_png(tmp_path / f"{name}.png")


def test_bench_plots_are_labelled_pngs(tmp_path):
    runs = [
        {"seed": s, "fitness": f, "feasible": f > -1, "curve": [f - 0.05, f - 0.01, f]}
        for s, f in enumerate((-0.2, -0.25, -1.0, -0.22))
    ]
    row = {
        "key": "kuka-table/uf/cmaes/random",
        "scenario": "kuka-table",
        "controller": "uf",
        "optimizer": "cmaes",
        "init": "random",
        "restarts": 4,
        "fitness_mean": -0.4,
        "feasible_fraction": 0.75,
        "step_ratio": 1.0,
        "runs": runs,
    }
    other = dict(row, key="kuka-table/ghc/cmaes/random", controller="ghc", step_ratio=4.0)
    results = {"suite": "x", "restarts": 4, "generations": 3, "rows": [row, other]}
    (tmp_path / "results.json").write_text(json.dumps(results))
    figures = bench_figures(tmp_path)
    assert set(figures) == {"mission_kuka-table"}  # no parameters: no Fig. 4
    assert len(figures["mission_kuka-table"].axes) == 2  # distributions and learning curves
    # with the runs' parameters, the mean paths and torques over the feasible runs (Fig. 4)
    manual = scenarios.make("kuka-table").manual_for("uf").tolist()
    row["runs"] = [dict(run, params=manual) for run in runs]
    row["controller_options"] = {}
    (tmp_path / "results.json").write_text(json.dumps(dict(results, rows=[row])))
    figures = bench_figures(tmp_path)
    assert set(figures) == {"mission_kuka-table", "paths_kuka-table"}
    assert len(figures["paths_kuka-table"].axes) == 2
    for fig in figures.values():
        _assert_labelled(fig)
    for path in write_plots(tmp_path):
        _assert_png(path)


def test_plot_of_an_empty_folder_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigurationError, match="neither a learning run"):
        write_plots(tmp_path)
    assert main(["plot", str(tmp_path)]) == 2


def test_pybullet_replay_follows_pinocchio_and_sees_no_contact(learned_jaco, tmp_path):
    report = replay_run(learned_jaco, render=tmp_path / "sheet.png")
    assert report.reference.feasible and report.reference.margins["collision"] >= 0.0
    assert report.path_rms_m < 0.01  # within 1 cm RMS over the whole 20 s
    assert not report.replay_collides  # pybullet's link meshes never touch the wall or the ground
    assert report.replay.margins["collision"] >= 0.0  # nor does our cover on pybullet's states
    assert report.replay.fitness == pytest.approx(report.reference.fitness, abs=5e-3)
    # our cover contains the meshes, so pybullet's mesh distance is never below the cover's
    assert report.mesh_distance_m["wall"] >= report.replay.margins["collision"] - 1e-3
    _assert_png(tmp_path / "sheet.png", min_width=900, min_height=400)


def test_pybullet_replay_flags_the_same_collision():
    # the end-effector and posture tasks on, link 4 off: the arm cuts through the wall
    theta = np.concatenate([np.full(5, 5.0), np.full(5, -5.0), np.full(5, 5.0)])
    report = replay("jaco-wall", "uf", theta, substeps=2)
    assert report.reference_collides and report.reference.reason == "collision"
    assert report.replay_collides and report.replay.reason == "collision"
    assert report.mesh_distance_m["wall"] < 0.0
    # the contact comes at about the same time in both (pybullet's comes later: meshes are
    # inside the cover)
    first_cover = report.reference.t[report.reference.failure_step]
    assert 0.0 <= report.mesh_contact_time_s - first_cover < 0.5


def test_replay_rejects_an_unknown_render_format(tmp_path):
    with pytest.raises(ConfigurationError, match="gif or .png"):
        replay("jaco-wall", "uf", "manual", render=tmp_path / "x.mp4")


def test_replay_reuses_a_whole_reference_and_refuses_a_partial_or_foreign_one():
    scenario = scenarios.make("ur5-via")
    engine = RolloutEngine(Problem.of(scenario, stop_on_violation=False))
    theta = engine.resolve_params("manual")
    whole = engine.run(theta, detail=True)
    given = replay(scenario, "uf", theta, substeps=1, reference=whole)
    assert given.reference is whole
    assert given.path_rms_m == replay(scenario, "uf", theta, substeps=1).path_rms_m  # same as running it
    stopped = dataclasses.replace(whole, steps=10, end_effector=whole.end_effector[:11])  # as if it stopped early
    with pytest.raises(ConfigurationError, match="whole episode"):
        replay(scenario, "uf", theta, reference=stopped)
    with pytest.raises(ConfigurationError, match="other priority parameters"):
        replay(scenario, "uf", theta + 1.0, reference=whole)


def test_links_without_inertial_are_massless_in_pybullet_too():
    from softprio_qp.simulators.pybullet_sim import _with_negligible_inertials

    text = (
        '<robot><link name="a"/><link name="b"><inertial><mass value="2"/></inertial></link>'
        '<link name="c"><visual/></link></robot>'
    )
    filled = _with_negligible_inertials(text)
    assert filled.count("<inertial>") == 3 and '<mass value="2"/>' in filled
    assert filled.count('<mass value="1e-9"/>') == 2 and "<visual/></link>" in filled


@pytest.mark.parametrize("scenario", ["kuka-table", "jaco-wall"])
@pytest.mark.parametrize("controller", ["uf", "ghc"])
def test_pybullet_replay_agrees_with_pinocchio_to_millimetres(scenario, controller):
    # the LWR's flange has no <inertial> (pybullet gave it 1 kg: 5 cm RMS) and both arms have
    # drive armature, which pybullet lacks and the simulator adds as a torque
    report = replay(scenario, controller, "manual", substeps=4)
    assert report.reference.feasible and report.replay.feasible and not report.replay_collides
    assert report.path_rms_m < 0.005


def _robot_pixels(png):
    """Pixels of the robot's dark grey links (MeshCat's background is a blue gradient)."""
    from PIL import Image

    rgb = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    grey = (np.abs(rgb[:, :, 0] - rgb[:, :, 2]) < 20) & (np.abs(rgb[:, :, 0] - rgb[:, :, 1]) < 20)
    value = rgb.max(axis=2)
    return int(np.sum(grey & (value > 25) & (value < 110)))  # not the black "Open Controls" bar


def test_html_replay_is_one_self_contained_page(tmp_path):
    from softprio_qp.viewer import write_html

    scenario = scenarios.make("kuka-table").with_horizon(2.0)
    page = write_html(scenario, rollout(scenario, "uf", "manual"), tmp_path / "replay.html")
    text = page.read_text()
    # (booleans first: pytest's diff of a megabyte-long string would take minutes)
    has_viewer = "new MeshCat.Viewer" in text
    external = [tag for tag in ("<script src", "<link ", "<img src") if tag in text]  # nothing fetched
    commands = text.count("data:application/octet-binary;base64,")
    assert has_viewer and not external, external
    assert commands >= 10, commands  # links, obstacles, goal, trail, start poses, animation, camera
    with pytest.raises(ConfigurationError, match=".html"):
        write_html(scenario, rollout(scenario, "uf", "manual"), tmp_path / "replay.txt")


@pytest.mark.skipif(find_chromium() is None, reason="no Chromium installed (.ci/run installs Debian's chromium)")
def test_html_replay_shows_the_robot_in_a_browser(learned_jaco, tmp_path):
    # what a user types: softprio replay RUN --html replay.html --screenshot shot.png
    from softprio_qp.cli import main

    shot = tmp_path / "shot.png"
    assert main(["replay", str(learned_jaco), "--html", str(tmp_path / "replay.html"), "--screenshot", str(shot)]) == 0
    _assert_png(shot, min_width=900, min_height=700)
    assert _robot_pixels(shot) > 2000  # the arm's links are drawn
    # and not without the robot: the same viewer on an empty scene has no such pixels
    empty = tmp_path / "empty.html"
    empty.write_text((tmp_path / "replay.html").read_text().split('fetch("data:')[0] + "</script></body></html>\n")
    assert _robot_pixels(screenshot(empty, tmp_path / "empty.png", wait_ms=3000)) < 200


def test_a_replay_screenshot_must_be_a_png_and_is_refused_before_the_replay(learned_jaco, tmp_path, capsys):
    from softprio_qp.cli import main

    assert main(["replay", str(learned_jaco), "--screenshot", str(tmp_path / "shot.jpg")]) == 2
    assert "--screenshot takes a .png file" in capsys.readouterr().err
    assert not (learned_jaco / "replay.json").exists() or (learned_jaco / "replay.json").stat().st_size > 0
