"""What the HTML replay draws for a robot on contacts: the floor, the support polygon, the centre
of mass's ground projection and each sole's floor force as an arrow.

The support polygon is the convex hull of the soles' rectangles where they stand at the start
(orange, on the floor); the centre of mass's projection on the floor is a yellow disc, animated; a
sole's force is a green arrow from its centre of pressure along the force, :data:`ARROW_M_PER_N`
long per newton, animated (from the replay's simulator: MuJoCo's contact forces on each sole's
box, :attr:`~softprio_qp.simulators.mujoco_sim.MujocoSimulator.sole_forces`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from .contacts import SoleContact

#: An arrow's length per newton of force [m/N]: the Talos' weight on one foot (443 N) is 0.44 m.
ARROW_M_PER_N = 1e-3
#: Colours [r, g, b] in 0-1.
FLOOR_RGB = (0.85, 0.85, 0.82)
POLYGON_RGB = (1.0, 0.5, 0.0)
COM_RGB = (1.0, 0.85, 0.0)
FORCE_RGB = (0.0, 0.75, 0.2)


class ContactMarks:
    """The contact scene's objects, added to a replay's scene, and their animation frames."""

    def __init__(self, scene: Any, scenario: Any, rollout: Any, sole_forces: np.ndarray | None, colour: Any) -> None:
        g = scene.mc.geometry
        robot = scenario.robot
        self.model, self.data = robot.model, robot.model.createData()
        soles = [c.resolved(robot) for c in scenario.contacts if isinstance(c, SoleContact)]
        corners = _sole_corners(robot, self.model, self.data, soles, np.asarray(rollout.q[0]))
        self.floor = float(corners[:, 2].min()) if len(corners) else 0.0
        floor = np.eye(4)
        floor[:3, 3] = [float(corners[:, 0].mean()) if len(corners) else 0.0, 0.0, self.floor - 0.005]
        scene.add("floor", g.Box([3.0, 3.0, 0.01]), g.MeshLambertMaterial(color=colour(FLOOR_RGB)), floor)
        if len(corners) >= 3:
            hull = _convex_hull(corners[:, :2])
            loop = np.column_stack([hull, np.full(len(hull), self.floor + 0.002)]).T.astype(np.float32)
            material = g.LineBasicMaterial(color=colour(POLYGON_RGB), linewidth=3)
            scene.add("support polygon", g.LineLoop(g.PointsGeometry(loop), material))
        disc = g.Cylinder(0.004, 0.05)  # MeshCat's cylinder axis is y: turned up below
        self.com = scene.add("centre of mass", disc, g.MeshLambertMaterial(color=colour(COM_RGB)))
        self.forces = np.asarray(sole_forces, dtype=float) if sole_forces is not None else None
        count = 0 if self.forces is None else self.forces.shape[1]
        for k in range(count):
            shaft = np.eye(4)
            shaft[1, 3] = 0.5  # the unit shaft from its node's origin up the node's y axis
            material = g.MeshLambertMaterial(color=colour(FORCE_RGB))
            scene.add(f"forces/sole{k}/shaft", g.Cylinder(1.0, 0.012), material, shaft)
        #: the arrows' nodes: placed at the centre of pressure, turned along the force, scaled
        self._paths = [scene.root.append(f"forces/sole{k}") for k in range(count)]

    def frame(self, mc: Any, animation: Any, frame: int, q: np.ndarray, step: int) -> None:
        """Animation frame ``frame``: the centre of mass's projection in configuration ``q``, and
        each sole's force of state ``step``."""
        com = pin.centerOfMass(self.model, self.data, q)
        disc = np.eye(4)
        disc[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
        disc[:3, 3] = [com[0], com[1], self.floor + 0.004]
        mc.animation.AnimationFrameVisualizer(animation, self.com, frame).set_transform(disc)
        if self.forces is None:
            return
        row = self.forces[min(step, len(self.forces) - 1)]
        for k, path in enumerate(self._paths):
            force, at = row[k, :3], row[k, 3:6]
            length = float(np.linalg.norm(force)) * ARROW_M_PER_N
            placed = np.eye(4)
            if length > 1e-6 and np.all(np.isfinite(at)):
                up = np.array([0.0, 1.0, 0.0])
                placed[:3, :3] = pin.Quaternion.FromTwoVectors(up, force / np.linalg.norm(force)).matrix()
                placed[:3, 3] = at
            visual = mc.animation.AnimationFrameVisualizer(animation, path, frame)
            visual.set_transform(placed)
            visual.set_property("scale", "vector3", [1.0, max(length, 1e-6), 1.0])


def _sole_corners(robot: Any, model: Any, data: Any, soles: list[SoleContact], q: np.ndarray) -> np.ndarray:
    """The world positions (4 per sole, stacked) of the soles' rectangles' corners in ``q``."""
    pin.framesForwardKinematics(model, data, q)
    points = []
    for sole in soles:
        placement = data.oMf[robot.frame_id(sole.frame)]
        points += [placement.act(corner) for corner in sole.corners()]
    return np.array(points).reshape(-1, 3)


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """The convex hull of 2-D ``points`` (k, 2), counter-clockwise (Andrew's monotone chain)."""
    ordered = sorted(map(tuple, np.round(points, 12)))

    def half(sequence: list[tuple[float, float]]) -> list[tuple[float, float]]:
        chain: list[tuple[float, float]] = []
        for p in sequence:
            while len(chain) >= 2 and _cross(chain[-2], chain[-1], p) <= 0.0:
                chain.pop()
            chain.append(p)
        return chain

    lower, upper = half(ordered), half(ordered[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
