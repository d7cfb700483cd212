"""Did the robot stay up? A replay's feet, base and centre of mass against the Pinocchio run.

A controller that stands on rigid contacts in Pinocchio (:class:`~softprio_qp.simulators.
ContactSimulator`) meets MuJoCo's soft floor in the replay (:mod:`~softprio_qp.simulators.
mujoco_floor`). :func:`standing_report` measures what the mission asks of it there: each sole's
largest slip along the floor and lift off it from where it started, the base's largest height
difference from the Pinocchio run's (its planned height), and the centre of mass's path RMS
against Pinocchio's. The robot stayed up when every sole moved at most :data:`FOOT_TOLERANCE`
each way and the base stayed within :data:`BASE_TOLERANCE` of its planned height.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

#: How far a sole may slip or lift in a replay that stayed up [m].
FOOT_TOLERANCE = 0.01
#: How far the base may be from its planned height in a replay that stayed up [m].
BASE_TOLERANCE = 0.05


@dataclass(frozen=True)
class StandingReport:
    """How a replay stood, against the Pinocchio run of the same profile.

    Attributes:
        sole_slip_m: Per sole, its largest distance along the floor from its start [m].
        sole_lift_m: Per sole, its largest height above (or depth below) its start [m].
        base_height_gap_m: The base's largest height difference from the Pinocchio run [m].
        com_path_rms_m: RMS distance between the two centre-of-mass paths [m].
        stayed_up: Every sole within :data:`FOOT_TOLERANCE` each way, the base within
            :data:`BASE_TOLERANCE` of its planned height, over the whole replay.
    """

    sole_slip_m: dict[str, float]
    sole_lift_m: dict[str, float]
    base_height_gap_m: float
    com_path_rms_m: float
    stayed_up: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            "sole_slip_m": self.sole_slip_m,
            "sole_lift_m": self.sole_lift_m,
            "base_height_gap_m": self.base_height_gap_m,
            "com_path_rms_m": self.com_path_rms_m,
            "stayed_up": self.stayed_up,
        }


def standing_report(robot: Any, contacts: Any, reference: np.ndarray, replayed: np.ndarray) -> StandingReport:
    """The :class:`StandingReport` of configurations ``replayed`` (k, nq) of a floating ``robot``
    on ``contacts`` against the Pinocchio run's ``reference`` (m, nq); a replay that ended early
    (fewer states than the reference) did not stay up."""
    soles = {c.name: robot.frame_id(c.frame) for c in contacts}
    placements, com = _paths(robot, soles, replayed)
    planned, planned_com = _paths(robot, soles, reference)
    slip = {name: float(np.linalg.norm(p[:, :2] - p[0, :2], axis=1).max()) for name, p in placements.items()}
    lift = {name: float(np.abs(p[:, 2] - p[0, 2]).max()) for name, p in placements.items()}
    n = min(len(replayed), len(reference))
    base_gap = float(np.abs(replayed[:n, 2] - reference[:n, 2]).max())
    com_rms = float(np.sqrt(np.mean(np.sum((com[:n] - planned_com[:n]) ** 2, axis=1))))
    whole = len(replayed) >= len(reference)
    feet = all(v <= FOOT_TOLERANCE for v in [*slip.values(), *lift.values()])
    return StandingReport(slip, lift, base_gap, com_rms, bool(whole and feet and base_gap <= BASE_TOLERANCE))


def _paths(robot: Any, frames: dict[str, int], q: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Each frame's position and the centre of mass along configurations ``q`` (k, nq)."""
    model, data = robot.model, robot.model.createData()
    positions = {name: np.empty((len(q), 3)) for name in frames}
    com = np.empty((len(q), 3))
    for k, configuration in enumerate(np.asarray(q, dtype=float)):
        com[k] = pin.centerOfMass(model, data, configuration)
        pin.updateFramePlacements(model, data)
        for name, fid in frames.items():
            positions[name][k] = data.oMf[fid].translation
    return positions, com
