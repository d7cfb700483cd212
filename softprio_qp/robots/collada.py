"""COLLADA meshes whose up axis is not ``Z``: turned upright where a URDF places them.

A COLLADA file declares its coordinate system in ``<asset><up_axis>``: ``Z_UP``, ``Y_UP`` (the
format's default) or ``X_UP``. A URDF's ``<origin>`` of a mesh is written for the mesh in the
robot's Z-up convention, so a loader that honours the tag first turns a ``Y_UP`` mesh by
``+90 deg`` about ``x`` (``y`` becomes ``z``). The loaders this package reads meshes with do
not: coal (Pinocchio's geometry, through assimp), pybullet and MeshCat's viewer take the raw
coordinates. That is why the iCub of example-robot-data (all 56 of its meshes ``Y_UP``) showed
its meshes away from its links: measured at its neutral posture, an upper arm's collision mesh
had points 17 cm from the segment between its shoulder and elbow joints, an upper leg's 26 cm;
turned upright, 7 cm at most, about the links' radius (``tests/test_robots.py``). The shipped
arms' meshes are ``Z_UP`` and unchanged.

:func:`upright` is the rotation of one file, :func:`upright_geometry` applies it to a Pinocchio
geometry model, :func:`upright_urdf` to the ``<origin>`` of every mesh in a URDF's text (the
copy pybullet loads).
"""

from __future__ import annotations

import functools
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..errors import ConfigurationError

#: The rotation taking each declared up axis to ``Z`` (applied to the mesh's raw coordinates).
_TURN = {
    "Z_UP": np.eye(3),
    "Y_UP": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),  # +90 deg about x
    "X_UP": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),  # -90 deg about y
}
_UP_AXIS = re.compile(rb"<up_axis>\s*([XYZ]_UP)\s*</up_axis>")


@functools.lru_cache(maxsize=1024)
def up_axis(path: str) -> str:
    """The ``<up_axis>`` a COLLADA file declares (``Y_UP`` when it declares none, the format's
    default); ``Z_UP`` for a file that is not COLLADA or cannot be read (nothing to turn)."""
    file = Path(path)
    if file.suffix.lower() != ".dae":
        return "Z_UP"
    try:
        with file.open("rb") as stream:
            head = stream.read(65536)  # the asset block comes first
    except OSError:
        return "Z_UP"
    if b"<COLLADA" not in head:
        return "Z_UP"
    found = _UP_AXIS.search(head)
    return found.group(1).decode() if found else "Y_UP"


def upright(path: str) -> np.ndarray:
    """The rotation (3, 3) that stands the mesh at ``path`` up: identity unless it is a COLLADA
    file with another up axis than ``Z``."""
    return _TURN[up_axis(str(path))]


def upright_geometry(geometry_model: Any) -> int:
    """Turn every ``Y_UP`` / ``X_UP`` COLLADA mesh of a Pinocchio ``geometry_model`` upright in
    place (its placement composed with :func:`upright` on the mesh's side); the count turned."""
    turned = 0
    for obj in geometry_model.geometryObjects:
        path = str(getattr(obj, "meshPath", "") or "")
        if path and up_axis(path) != "Z_UP":
            obj.placement = obj.placement * pin.SE3(upright(path), np.zeros(3))
            turned += 1
    return turned


def upright_urdf(text: str) -> str:
    """``text`` (a URDF whose mesh filenames are paths on disk) with the ``<origin>`` of every
    visual and collision of a ``Y_UP`` / ``X_UP`` COLLADA mesh composed with :func:`upright`."""
    element = re.compile(r"<(visual|collision)\b[^>]*>.*?</\1>", re.DOTALL)

    def turn(match: re.Match[str]) -> str:
        block = match.group(0)
        mesh = re.search(r"<mesh\b[^>]*filename=\"([^\"]+)\"", block)
        if mesh is None or up_axis(mesh.group(1)) == "Z_UP":
            return block
        rotation = _TURN[up_axis(mesh.group(1))]
        origin = re.search(r"<origin\b[^>]*/>", block)
        xyz, rpy = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        if origin is not None:
            xyz = _triple(origin.group(0), "xyz")
            rpy = _triple(origin.group(0), "rpy")
        composed = pin.rpy.rpyToMatrix(*rpy) @ rotation
        angles = [repr(float(a)) for a in pin.rpy.matrixToRpy(composed)]
        new = '<origin xyz="{} {} {}" rpy="{} {} {}" />'.format(*(repr(float(v)) for v in xyz), *angles)
        if origin is None:
            return re.sub(r"(<(?:visual|collision)\b[^>]*>)", lambda m: m.group(1) + new, block, count=1)
        return block.replace(origin.group(0), new, 1)

    return element.sub(turn, text)


def _triple(tag: str, name: str) -> tuple[float, float, float]:
    """The three numbers of attribute ``name`` of an ``<origin>`` tag (zeros when absent).

    Raises:
        ConfigurationError: On an attribute that is not three finite numbers.
    """
    found = re.search(rf"\b{name}=\"([^\"]*)\"", tag)
    if found is None:
        return (0.0, 0.0, 0.0)
    try:
        values = [float(v) for v in found.group(1).split()]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ConfigurationError(f"a mesh's <origin {name}=...> must be three finite numbers, got {found.group(1)!r}")
    return (values[0], values[1], values[2])
