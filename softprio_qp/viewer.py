"""An interactive 3D replay in one self-contained HTML file (MeshCat's WebGL viewer).

:func:`write_html` draws the robot's meshes (its URDF's visual geometry, else its collision
geometry), the scenario's obstacles, the goal and the end-effector trail, and animates the
rollout: MeshCat's own controls (the *Animations* folder of its panel) play it, pause it and
scrub it with a time slider; the mouse turns, pans and zooms. The file holds MeshCat's viewer
(three.js, from the ``meshcat`` package) and the scene as MessagePack commands — the same
static export as ``meshcat.Visualizer.static_html()`` — built here without starting MeshCat's
server, so it works offline, in CI and on a machine without a display. Open it in any browser.
"""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigurationError
from .obstacles import Box, MovingSphere
from .records import Rollout, write_atomically
from .robots.collada import upright_geometry
from .scenarios import Scenario
from .viewer_contacts import ContactMarks

#: Frames per second of the animation (MeshCat interpolates between them).
FPS = 25
#: Where the camera looks at a robot standing on the floor from: its direction from the hips, and
#: how far [m] (front right, a little above).
STANDING_VIEW, STANDING_DISTANCE = (0.6, -1.0, 0.8), 2.0
#: How opaque a standing robot's links are drawn (the contact marks under it show through).
STANDING_OPACITY = 0.6
#: Colours [r, g, b] in 0-1.
OBSTACLE_RGB = (0.55, 0.55, 0.6)
GOAL_RGB = (0.9, 0.1, 0.1)
TRAIL_RGB = (0.1, 0.4, 0.9)


def _meshcat() -> Any:
    try:
        import meshcat
        import meshcat.animation
        import meshcat.geometry
    except ImportError:  # pragma: no cover - meshcat is a dependency
        raise ConfigurationError("the HTML replay needs the 'meshcat' package (pip install meshcat)") from None
    return meshcat


def _colour(rgb: Any) -> int:
    r, g, b = (int(round(255 * float(c))) for c in rgb[:3])
    return (r << 16) + (g << 8) + b


def _geometry(mc: Any, obj: Any) -> tuple[Any, np.ndarray]:
    """MeshCat geometry of a Pinocchio geometry object, and the fixed transform from the
    object's frame to the geometry's (scale, MeshCat's y-axis cylinders)."""
    import hppfcl

    g = mc.geometry
    shape = obj.geometry
    local = np.eye(4)
    mesh_path = str(getattr(obj, "meshPath", "") or "")
    if isinstance(shape, hppfcl.Box):
        return g.Box(list(2.0 * np.asarray(shape.halfSide))), local
    if isinstance(shape, hppfcl.Sphere):
        return g.Sphere(float(shape.radius)), local
    if isinstance(shape, (hppfcl.Cylinder, hppfcl.Capsule)):
        local[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # MeshCat's cylinder axis is y, URDF's z
        return g.Cylinder(2.0 * float(shape.halfLength), float(shape.radius)), local
    suffix = Path(mesh_path).suffix.lower()
    loaders = {".dae": g.DaeMeshGeometry, ".stl": g.StlMeshGeometry, ".obj": g.ObjMeshGeometry}
    if suffix in loaders and Path(mesh_path).is_file():
        local[:3, :3] = np.diag(np.asarray(obj.meshScale, dtype=float))
        return loaders[suffix].from_file(mesh_path), local
    what = f"{type(shape).__name__}, {mesh_path or 'no mesh'}"
    raise ConfigurationError(f"the HTML replay cannot draw {obj.name!r} ({what})")


class _Scene:
    """MeshCat commands, MessagePack-encoded, in the order the viewer replays them."""

    def __init__(self, mc: Any) -> None:
        import umsgpack

        self.mc, self.pack = mc, umsgpack.packb
        self.commands: list[bytes] = []
        self.root = mc.path.Path(("meshcat",))

    def send(self, command: Any) -> None:
        self.commands.append(self.pack(command.lower()))

    def add(self, name: str, geometry: Any, material: Any = None, transform: np.ndarray | None = None) -> Any:
        from meshcat.commands import SetObject, SetTransform

        path = self.root.append(name)  # "a/b" appends both parts
        self.send(SetObject(geometry, material, path))
        if transform is not None:
            self.send(SetTransform(transform, path))
        return path

    def html(self) -> str:
        viewer_js = Path(self.mc.__file__).parent / "viewer" / "dist" / "main.min.js"
        calls = "".join(
            'fetch("data:application/octet-binary;base64,' + base64.b64encode(c).decode("ascii") + '")'
            ".then(r => r.arrayBuffer()).then(b => viewer.handle_command_bytearray(new Uint8Array(b)));\n"
            for c in self.commands
        )
        return (
            "<!DOCTYPE html>\n<html><head><meta charset=utf-8><title>softprio_qp replay</title>"
            "<style>body{margin:0} #meshcat-pane{width:100vw;height:100vh;overflow:hidden}</style></head>"
            '<body><div id="meshcat-pane"></div><script>\n'
            + viewer_js.read_text()
            + '\n</script><script>\nvar viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));\n'
            + calls
            + "</script></body></html>\n"
        )


def _add_moving_obstacles(scene: Any, g: Any, scenario: Scenario) -> list[tuple[Any, MovingSphere]]:
    """A sphere per moving obstacle, where it starts; its path and the obstacle, for the animation."""
    balls = []
    for k, ball in enumerate(o for o in scenario.obstacles if isinstance(o, MovingSphere)):
        material = g.MeshLambertMaterial(color=_colour(OBSTACLE_RGB), opacity=0.8, transparent=True)
        at_start = np.eye(4)
        at_start[:3, 3] = ball.start
        balls.append((scene.add(f"obstacles/moving{k}_{ball.name}", g.Sphere(ball.radius), material, at_start), ball))
    return balls


def write_html(
    scenario: Scenario, rollout: Rollout, path: str | Path, title: str = "", sole_forces: np.ndarray | None = None
) -> Path:
    """Write the animated replay of ``rollout`` (a run of ``scenario``) to ``path`` (``.html``).

    On a mission with contacts it also draws the floor, the support polygon, the centre of mass's
    ground projection and, given ``sole_forces`` (states, soles, 6: each sole's force and centre
    of pressure, world frame), the forces as arrows (:mod:`softprio_qp.viewer_contacts`).

    Raises:
        ConfigurationError: On another suffix, or a geometry the viewer cannot draw.
    """
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ConfigurationError(f"--html takes a .html file, got {path}")
    mc = _meshcat()
    g = mc.geometry
    geometry = _drawn_geometry(scenario.robot)
    scene = _Scene(mc)
    links = []
    for k, obj in enumerate(geometry.geometryObjects):
        shape, local = _geometry(mc, obj)
        colour = np.asarray(getattr(obj, "meshColor", (0.8, 0.8, 0.8, 1.0)), dtype=float)
        if np.max(colour[:3]) < 0.15:  # a black material (the iCub's) would vanish in the shadows
            colour[:3] = 0.4
        opacity = float(colour[3]) if len(colour) > 3 else 1.0
        if scenario.contacts:  # see-through, so the centre of mass's mark under the body shows
            opacity = min(opacity, STANDING_OPACITY)
        material = g.MeshLambertMaterial(color=_colour(colour), opacity=opacity, transparent=opacity < 1.0)
        links.append((scene.add(f"robot/{k:02d}_{obj.name}", shape, material), local))
    for k, obstacle in enumerate(o for o in scenario.obstacles if isinstance(o, Box)):
        transform = np.eye(4)
        transform[:3, :3], transform[:3, 3] = obstacle.rotation, obstacle.center
        material = g.MeshLambertMaterial(color=_colour(OBSTACLE_RGB), opacity=0.8, transparent=True)
        scene.add(f"obstacles/{k}_{obstacle.name}", g.Box(list(2.0 * obstacle.half_extents)), material, transform)
    balls = _add_moving_obstacles(scene, g, scenario)  # animated with the robot
    goals = scenario.goal_points
    for k, point in enumerate([] if goals is None else goals):  # the end effector's, then the others'
        marker = np.eye(4)
        marker[:3, 3] = point
        scene.add(
            "goal" if k == 0 else f"goal{k}", g.Sphere(0.02), g.MeshLambertMaterial(color=_colour(GOAL_RGB)), marker
        )
    trail = np.asarray(rollout.end_effector, dtype=float)
    if len(trail) > 1:
        points = g.PointsGeometry(trail.T.astype(np.float32))
        scene.add("trail", g.Line(points, g.LineBasicMaterial(color=_colour(TRAIL_RGB), linewidth=2)))
    marks = ContactMarks(scene, scenario, rollout, sole_forces, _colour) if scenario.contacts else None
    _animate(mc, scene, scenario.robot, geometry, links, balls, rollout, marks)
    _place_camera(mc, scene, goals, standing=bool(scenario.contacts))
    write_atomically(path, scene.html().encode())
    return path


def _drawn_geometry(robot: Any) -> Any:
    """The robot's visual geometry (its collision geometry when it has none)."""
    import pinocchio as pin

    dirs = [*robot.package_dirs, str(Path(robot.urdf).resolve().parent)]
    geometry = pin.buildGeomFromUrdf(robot.model, robot.urdf, pin.VISUAL, package_dirs=dirs)
    upright_geometry(geometry)  # a Y_UP COLLADA mesh turned as its URDF means it (robots.collada)
    if not len(geometry.geometryObjects):
        geometry = robot.geometry_model
    if geometry is None or not len(geometry.geometryObjects):
        raise ConfigurationError(f"robot {robot.name!r} has neither visual nor collision geometry to draw")
    return geometry


def _animate(
    mc: Any,
    scene: _Scene,
    robot: Any,
    geometry: Any,
    links: list[Any],
    balls: list[Any],
    rollout: Rollout,
    marks: ContactMarks | None = None,
) -> None:
    """Every link's world placement (and every moving ball's, and the contact marks') at ``FPS``
    frames per second of the rollout, the robot placed at its start pose before the animation plays."""
    import pinocchio as pin
    from meshcat.commands import SetAnimation, SetTransform

    model, data = robot.model, robot.model.createData()
    geom_data = geometry.createData()
    animation = mc.animation.Animation(default_framerate=FPS)
    duration = float(rollout.t[-1]) if len(rollout.t) else 0.0
    times = np.arange(0.0, duration + 1e-9, 1.0 / FPS)
    for frame, t in enumerate(times):
        step = min(int(np.searchsorted(rollout.t, t)), len(rollout.q) - 1)
        pin.forwardKinematics(model, data, rollout.q[step])
        pin.updateGeometryPlacements(model, data, geometry, geom_data)
        for k, (link_path, local) in enumerate(links):
            at = mc.animation.AnimationFrameVisualizer(animation, link_path, frame)
            at.set_transform(geom_data.oMg[k].homogeneous @ local)
        for ball_path, ball in balls:
            placed = np.eye(4)
            placed[:3, 3] = ball.centre_at(np.array([t]))[0]
            mc.animation.AnimationFrameVisualizer(animation, ball_path, frame).set_transform(placed)
        if marks is not None:
            marks.frame(mc, animation, frame, rollout.q[step], step)
    pin.forwardKinematics(model, data, rollout.q[0])
    pin.updateGeometryPlacements(model, data, geometry, geom_data)
    for k, (link_path, local) in enumerate(links):
        scene.send(SetTransform(geom_data.oMg[k].homogeneous @ local, link_path))
    scene.send(SetAnimation(animation, play=True, repetitions=1))


def _place_camera(mc: Any, scene: _Scene, goals: np.ndarray | None, standing: bool = False) -> None:
    """The camera across the base-to-goal line, a little above (three.js frame: y up, z = -y_world).
    A robot standing on the floor is seen whole: the view turns about a point at its hips, 2 m off
    to its front right, from above."""
    from meshcat.commands import SetProperty, SetTransform

    target = goals[0] if goals is not None else np.array([0.0, 0.5, 0.5])
    if standing:
        centre = np.eye(4)
        centre[:3, 3] = [0.5 * target[0], 0.5 * target[1], 0.7]
        scene.send(SetTransform(centre, mc.path.Path(("Cameras", "default"))))
        eye = STANDING_DISTANCE * np.array(STANDING_VIEW) / np.linalg.norm(STANDING_VIEW)
    else:
        side = np.array([-target[1], target[0], 0.0])
        side = side / (np.linalg.norm(side) or 1.0)
        eye = 0.5 * target + 1.8 * side + np.array([0.0, 0.0, 0.9])
    camera = mc.path.Path(("Cameras", "default", "rotated", "<object>"))
    scene.send(SetProperty("position", [float(eye[0]), float(eye[2]), float(-eye[1])], camera))
