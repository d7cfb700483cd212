"""Covers fitted to the meshes: supersets of the links, their excess as stated, checked with coal."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import softprio_qp as sp
from softprio_qp.cli import main
from softprio_qp.cover_check import compare_with_coal, cover_excess, random_configurations
from softprio_qp.robots import example_robot_data_dir, example_robot_urdf
from softprio_qp.robots.cover import link_triangles

TOLERANCE = 0.009  # [m] the fitted cover's stated excess over each link's hull
UR5_READY = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])  # upper arm up, its elbow housing on the base


def _world_spheres(robot: sp.Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    cover = robot.cover
    return np.array(
        [data.oMi[int(j)].act(c) for j, c in zip(cover.sphere_joint, cover.sphere_center)]
    ), cover.sphere_radius


def test_the_fitted_cover_holds_every_point_of_every_mesh(fitted_ur5):
    """Points drawn uniformly on the URDF's own triangles (not the subdivided ones the fit saw)
    all lie in some sphere of their link."""
    rng = np.random.default_rng(3)
    parts = link_triangles(fitted_ur5.geometry_model)
    cover = fitted_ur5.cover
    for k, capsule in enumerate(cover.capsules):
        part = parts[capsule.joint_id]
        corners = part.vertices[part.triangles]  # (m, 3, 3)
        w = rng.dirichlet(np.ones(3), size=len(corners))
        points = np.einsum("mk,mkd->md", w, corners)
        points = np.vstack([points, part.vertices])
        mine = cover.sphere_link == k
        gaps = np.linalg.norm(points[:, None, :] - cover.sphere_center[mine], axis=-1) - cover.sphere_radius[mine]
        assert np.all(gaps.min(axis=1) <= 1e-12), capsule.link


def test_the_stated_excess_bounds_the_cover_in_every_direction(fitted_ur5):
    """In 4000 directions u, the cover's support max(c.u + r) passes the link vertices' max(v.u)
    by no more than the stated excess, and by nearly that much in some direction."""
    rng = np.random.default_rng(5)
    directions = rng.normal(size=(4000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    parts = link_triangles(fitted_ur5.geometry_model)
    rows = {row.link: row for row in cover_excess(fitted_ur5)}
    cover = fitted_ur5.cover
    for k, capsule in enumerate(cover.capsules):
        mine = cover.sphere_link == k
        cover_support = (cover.sphere_center[mine] @ directions.T + cover.sphere_radius[mine][:, None]).max(axis=0)
        mesh_support = (parts[capsule.joint_id].vertices @ directions.T).max(axis=0)
        gap = float((cover_support - mesh_support).max())
        excess = rows[capsule.link].excess
        assert gap <= excess + 1e-9, capsule.link
        assert excess <= TOLERANCE + 1e-9 and gap >= excess - 2e-3, (capsule.link, gap, excess)


def test_the_capsule_cover_reaches_centimetres_past_the_ur5_and_the_fitted_one_does_not(fitted_ur5):
    capsule = {row.link: row.excess for row in cover_excess(sp.robots.with_capsule_cover(sp.robots.load("ur5")))}
    fitted = {row.link: row.excess for row in cover_excess(fitted_ur5)}
    assert capsule["upper_arm_link"] > 0.05  # the 5.5 cm fatter upper arm
    assert max(fitted.values()) <= TOLERANCE + 1e-9


def test_cover_margins_never_exceed_coal_distances(fitted_ur5):
    """At random configurations, against random half-spaces and boxes: no link's cover margin is
    above coal's exact mesh distance; to a half-space it is below it by at most the excess."""
    configurations = random_configurations(fitted_ur5, 60, seed=1)
    excess = {row.link: row.excess for row in cover_excess(fitted_ur5)}
    for robot in (fitted_ur5, sp.robots.load("ur5"), sp.robots.load("kuka_lwr")):
        rows = compare_with_coal(robot, configurations if robot.nv == 6 else random_configurations(robot, 60), seed=2)
        assert rows and all(row.overclaims == 0 and row.samples == 120 for row in rows), robot.name
    for row in compare_with_coal(fitted_ur5, configurations, seed=2):
        assert row.plane_gap <= excess[row.link] + 1e-6, row.link


def _ur5_on_the_floor(robot: sp.Robot) -> sp.Scenario:
    goal = np.array([0.3, 0.3, 0.6])
    n_steps = 50
    effort = float(np.sum(np.asarray(robot.effort_limit) ** 2))
    tasks = [
        sp.FramePositionTask("tool0", goal, kp=25.0, kd=10.0, name="tool"),
        sp.PostureTask(UR5_READY, kp=25.0, kd=10.0, name="posture"),
    ]
    return sp.Scenario(
        name="ur5-floor", robot=robot, q0=UR5_READY, tasks=tasks, end_effector="tool0",
        fitness=sp.ReachingFitness(goal, eps_max=n_steps * 1.0, u_max=n_steps * effort / 2.0),
        horizon=0.5, dt=0.01, obstacles=[sp.HalfSpace([0.0, 0.0, 1.0], 0.0, "ground")], n_basis=2,
        manual_params=np.full(4, 1.0), joint_damping=2.0,
    )  # fmt: skip


def test_the_ur5_on_a_floor_in_its_ready_posture_has_no_false_contact(fitted_ur5):
    """The issue's case: the capsule cover's upper arm reaches 25.6 mm into the floor the mesh
    clears by 29.4 mm (coal); the fitted cover sees the clearance, within its excess."""
    loose = sp.rollout(_ur5_on_the_floor(sp.robots.with_capsule_cover(sp.robots.load("ur5"))), "uf", "manual")
    assert not loose.feasible and "upper_arm_link penetrates the ground by 25.6 mm" in loose.message
    tight = sp.rollout(_ur5_on_the_floor(fitted_ur5), "uf", "manual")
    assert tight.feasible, tight.message
    import coal

    data, geometry_data = fitted_ur5.model.createData(), fitted_ur5.geometry_model.createData()
    pin.forwardKinematics(fitted_ur5.model, data, UR5_READY)
    pin.updateGeometryPlacements(fitted_ur5.model, data, fitted_ur5.geometry_model, geometry_data)
    index = [o.name for o in fitted_ur5.geometry_model.geometryObjects].index("upper_arm_link_0")
    where = geometry_data.oMg[index]
    floor = coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    exact = coal.distance(
        fitted_ur5.geometry_model.geometryObjects[index].geometry, coal.Transform3s(where.rotation, where.translation),
        floor, coal.Transform3s(), coal.DistanceRequest(), coal.DistanceResult(),
    )  # fmt: skip
    centres, radii = _world_spheres(fitted_ur5, UR5_READY)
    arm = fitted_ur5.cover.sphere_link == fitted_ur5.cover.links.index("upper_arm_link")
    margin = float((centres[arm, 2] - radii[arm]).min())
    assert exact == pytest.approx(0.0294, abs=5e-4) and exact - TOLERANCE <= margin <= exact


@pytest.mark.parametrize(
    "name", ["jaco-wall", "kuka-table", "ur5-via", "panda-shelf", "iiwa-ball", "icub-table", "talos-table"]
)
def test_every_shipped_mission_starts_clear_of_its_obstacles(name):
    """At each mission's start: every cover sphere clear of every obstacle, so no false contact."""
    from softprio_qp.constraints import Limits
    from softprio_qp.obstacles import MovingSphere

    scenario = sp.scenarios.make(name)
    robot = scenario.robot
    obstacles = [o for o in scenario.obstacles if not isinstance(o, MovingSphere)]
    if not obstacles:
        pytest.skip(f"{name} has only moving obstacles")
    limits = Limits(robot, obstacles)
    centres, radii = _world_spheres(robot, np.asarray(scenario.q0, dtype=float))
    margins = np.min([o.signed_distance(centres) for o in obstacles], axis=0) - radii
    checked = ~limits.exempt.all(axis=1) if limits.exempt.size else np.ones(len(radii), dtype=bool)
    assert margins[checked].min() > 0.0, name


def test_check_robot_prints_the_table_and_refuses_bad_input(capsys):
    assert main(["check-robot", "ur5", "--samples", "5"]) == 0
    out = capsys.readouterr().out
    assert "upper_arm_link" in out and "excess [mm]" in out and "overclaims" in out
    assert main(["check-robot", "no-such-robot"]) == 2
    assert "jaco" in capsys.readouterr().err
    assert main(["check-robot", "ur5", "--samples", "-1"]) == 2


def test_a_mirrored_mesh_is_covered_where_it_is():
    """The Talos's right legs and arm are its left meshes under scale="1 -1 1"; the loader has
    applied the scale, so the cover must not apply it again (it did, and covered their mirror
    images: coal found 3207 margins above its distances in 1000 configurations). The capsule
    cover is built the same way on both sides (the fitted one, whose splits follow the meshes'
    triangle order, differs by a ball here and there; coal checks it in the SHIPPED tests)."""
    talos = sp.robots.with_capsule_cover(sp.robots.load("talos"))
    rows = compare_with_coal(talos, random_configurations(talos, 25, seed=4), seed=4)
    assert all(row.overclaims == 0 for row in rows), [row.link for row in rows if row.overclaims]
    covers = {row.link: row for row in cover_excess(talos)}
    for left in [link for link in covers if "_left_" in link]:
        right = covers[left.replace("_left_", "_right_")]
        assert right.spheres == covers[left].spheres and right.excess == pytest.approx(covers[left].excess, abs=1e-3)


SHIPPED = ["jaco", "panda", "ur5", "iiwa", "kuka_lwr", "icub", "icub-standing", "talos"]


def _never_above_coal(name: str, count: int) -> None:
    robot = sp.robots.load(name)
    rows = compare_with_coal(robot, random_configurations(robot, count, seed=11), seed=12)
    assert rows and all(row.samples == 2 * count for row in rows), name
    assert [row.link for row in rows if row.overclaims] == [], name


@pytest.mark.parametrize("name", SHIPPED)
def test_no_shipped_cover_claims_more_clearance_than_coal(name):
    """20 random configurations, a random half-space and a random box each: every link's cover
    margin at most coal's exact distance from its meshes (the slow test takes 10,000)."""
    _never_above_coal(name, 20)


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_no_shipped_cover_claims_more_clearance_than_coal_in_10000_configurations(name):
    _never_above_coal(name, 10_000)


def test_the_replay_reports_the_meshes_exact_distance_beside_the_covers_margin(fitted_ur5):
    """`softprio replay`'s coal row: the Pinocchio run's closest mesh distance to the floor, never
    below the cover's worst margin and within the cover's excess of it (the floor is the only
    obstacle, and the shoulder turning on it is left out of both)."""
    from softprio_qp.replay import replay

    scenario = _ur5_on_the_floor(fitted_ur5)
    report = replay(scenario, "uf", "manual")
    margin, exact = report.reference.margins["collision"], report.coal_distance_m["ground"]
    assert margin <= exact <= margin + TOLERANCE + 1e-9
    assert report.to_dict()["pinocchio"]["coal_distance_m"] == {"ground": exact}
    bare = replay(scenario, "uf", "manual", reference=report.reference, exact_distances=False)  # as the bench asks
    assert bare.coal_distance_m == {} and bare.path_rms_m == report.path_rms_m


def test_a_fit_is_kept_on_disk_and_refit_when_its_file_is_unreadable(tmp_path, monkeypatch):
    """The cache holds three arrays read without pickle; a damaged file is fitted again."""
    from softprio_qp.robots.cover import LinkGeometry
    from softprio_qp.robots.cover_fit import cached_fit

    monkeypatch.setenv("SOFTPRIO_CACHE", str(tmp_path))
    part = LinkGeometry()
    box = np.array([[x, y, z] for x in (0.0, 0.12) for y in (0.0, 0.08) for z in (0.0, 0.08)])
    from scipy.spatial import ConvexHull

    part.add_triangles(box, ConvexHull(box).simplices)
    first = cached_fit(part, 0.02, 0.02)
    [kept] = list((tmp_path / "covers").glob("*.npz"))
    again = cached_fit(part, 0.02, 0.02)
    assert np.array_equal(first.centres, again.centres) and np.array_equal(first.radii, again.radii)
    kept.write_bytes(b"not an npz file")
    refit = cached_fit(part, 0.02, 0.02)
    assert np.allclose(refit.radii, first.radii) and first.largest_excess <= 0.02 + 1e-9
    corners = box[None, :, :]  # every corner of the box in some ball
    assert np.all(
        (np.linalg.norm(corners - first.centres[:, None, :], axis=-1) - first.radii[:, None]).min(axis=0) <= 1e-12
    )


def test_check_robot_on_a_urdf_of_ones_own(tmp_path, capsys):
    """A URDF file with a fitted cover (the UR5's, through --package-dir), and bad options."""
    urdf = str(example_robot_urdf("ur_description/urdf/ur5_robot.urdf"))
    share = str(example_robot_data_dir())
    args = ["check-robot", urdf, "--package-dir", share, "--cover-tolerance", "0.009", "--samples", "3"]
    assert main(args) == 0
    assert "490 spheres" in capsys.readouterr().out
    assert main(["check-robot", urdf, "--package-dir", share, "--cover-tolerance", "-1"]) == 2
    assert "cover_tolerance" in capsys.readouterr().err
    assert main(["check-robot", str(tmp_path / "missing.urdf")]) == 2


def test_the_branch_and_bound_finds_the_exhaustive_minimum():
    """mesh_clearances asks coal only where the cover's bound could beat the best found; the
    iiwa-ball episode (a moving ball, a floor) checked against coal at every step and link."""
    import coal

    from softprio_qp.cover_check import mesh_clearances

    scenario = sp.scenarios.make("iiwa-ball")
    run = sp.rollout(scenario, "uf", "manual")
    fast = mesh_clearances(scenario.robot, scenario.obstacles, run.q, run.t)
    robot = scenario.robot
    model, geometry = robot.model, robot.geometry_model
    data, geometry_data = model.createData(), geometry.createData()
    ball = next(o for o in scenario.obstacles if isinstance(o, sp.MovingSphere))
    slowest = np.inf
    for q, t in zip(run.q, run.t):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geometry, geometry_data)
        where = coal.Transform3s(np.eye(3), ball.centre_at([t])[0])
        for index, obj in enumerate(geometry.geometryObjects):
            if obj.parentJoint == 0:
                continue
            placed = coal.Transform3s(geometry_data.oMg[index].rotation, geometry_data.oMg[index].translation)
            d = coal.distance(
                obj.geometry, placed, coal.Sphere(ball.radius), where, coal.DistanceRequest(), coal.DistanceResult()
            )
            slowest = min(slowest, d)
    assert fast[ball.name] == pytest.approx(slowest, abs=1e-12)


def test_a_flat_link_is_covered_too(tmp_path, monkeypatch):
    """A plate of two triangles spans no volume: its balls still hold it, their excess measured
    from its corners (the conservative reading, no hull facets to be inside of)."""
    from softprio_qp.robots.cover import LinkGeometry
    from softprio_qp.robots.cover_fit import cached_fit

    monkeypatch.setenv("SOFTPRIO_CACHE", str(tmp_path))
    plate = LinkGeometry()
    corners = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.06, 0.0], [0.0, 0.06, 0.0]])
    plate.add_triangles(corners, np.array([[0, 1, 2], [0, 2, 3]]))
    fit = cached_fit(plate, 0.03, 0.02)
    inside = np.linalg.norm(corners[:, None, :] - fit.centres, axis=-1) - fit.radii
    assert np.all(inside.min(axis=1) <= 1e-12) and fit.largest_excess >= fit.radii.min()


def test_the_shipped_robots_read_their_shipped_fits(tmp_path, monkeypatch):
    """Every shipped robot fitted to its meshes loads the fits shipped in the package (the Talos
    would take minutes to fit): with an empty cache, no link is fitted anew."""
    from softprio_qp.robots import REGISTRY, cover_fit

    def refit(*args, **kwargs):
        raise AssertionError("a shipped robot's link was fitted anew: run benchmarks/ship_cover_fits.py")

    monkeypatch.setenv("SOFTPRIO_CACHE", str(tmp_path))
    monkeypatch.setattr(cover_fit, "fit_link", refit)
    for name in sp.robots.names():
        robot = REGISTRY.make(name)  # built afresh, not the process's shared one
        assert robot.cover_segments is None, name  # every shipped robot is covered from its meshes
        assert max(r.excess for r in cover_excess(robot)) < 0.01, name  # every link within 1 cm
    assert not list(tmp_path.rglob("*.npz"))
