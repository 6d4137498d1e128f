"""A free-floating parallel-jaw gripper, moved by a fixed constraint.

The tool centre point (TCP) is midway between the fingertips at their lowest point; the
gripper's +z points from the fingertips to the palm and +x is the closing axis. Poses are
world-frame, metres and radians.
"""

from __future__ import annotations

from importlib import resources

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

MAX_OPENING_M = 0.085
"""Largest distance between the finger pads (m)."""
FINGER_LENGTH_M = 0.05
"""Finger length along the approach axis (m): how deep the gripper can reach past a rim."""
FINGER_WIDTH_M = 0.02
FINGER_THICKNESS_M = 0.01
"""Finger pad footprint (m): width across the closing axis, thickness along it."""
FINGER_FRICTION = 1.0
"""Lateral friction of the finger pads (rubber-like; PyBullet combines coefficients by
multiplying, so a 0.6 object gives 0.6 at the contact)."""
FINGER_SPINNING_FRICTION = 0.003
"""Torsional friction of the pads, so a held object does not swing freely about the axis."""
CLOSING_FORCE_N = 40.0
"""Force limit of each finger while closing and holding (N): a gentle parallel gripper."""
CLOSING_SPEED_M_S = 0.1
"""Speed of each finger while closing (m/s)."""
OPENING_HOLD_FORCE_N = 100.0
"""Force that holds the fingers at a commanded opening before closing (N)."""
CONSTRAINT_FORCE_N = 500.0
"""Force limit of the constraint that carries the gripper (N): enough to lift 0.5 kg fast,
small enough that a collision cannot drive the solver into a blow-up."""
CONTACT_FORCE_N = 0.1
"""A contact counts once it carries more than this normal force (N) or penetrates. Bullet
reports load-carrying contacts at small positive distances, so distance alone misses them."""
DESCENT_STOP_FORCE_N = 2.0
"""The descent stops once contacts push back against the approach with this force (N);
a finger brushing a side wall pushes sideways and does not stop it."""
PARK_POSITION_M = (1.5, 1.5, 1.0)
"""Where the gripper waits between grasps: off the table and outside the camera's view."""

_URDF = "parallel_jaw.urdf"
_FINGER_JOINTS = ("left_finger_joint", "right_finger_joint")


def top_down_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Orientation (x, y, z, w) of a gripper pointing down with its closing axis at ``yaw``.

    With the TCP frame's +z up, a vertical top-down grasp is a pure rotation about z.
    """
    return tuple(pybullet.getQuaternionFromEuler((0.0, 0.0, yaw)))


class Gripper:
    """The parallel-jaw gripper in one world.

    Args:
        client: The world's physics client (one gripper per client).
    """

    def __init__(self, client: BulletClient) -> None:
        self._p = client
        self.closing = False
        """True from ``start_closing`` until the fingers are next held open."""
        path = resources.files("graspbench.sim") / "assets" / _URDF
        self.body_id = client.loadURDF(
            str(path), PARK_POSITION_M, (0.0, 0.0, 0.0, 1.0), useFixedBase=False
        )
        names = {
            client.getJointInfo(self.body_id, j)[1].decode(): j
            for j in range(client.getNumJoints(self.body_id))
        }
        self.finger_joints = tuple(names[name] for name in _FINGER_JOINTS)
        for link in self.finger_joints:
            # Friction anchors keep a held object from creeping out of the pads.
            client.changeDynamics(
                self.body_id,
                link,
                lateralFriction=FINGER_FRICTION,
                spinningFriction=FINGER_SPINNING_FRICTION,
                frictionAnchor=1,
            )
        # PyBullet places a body's base at its centre of mass; the constraint pivots at the
        # TCP, which sits -inertial_offset from it in the base frame.
        dynamics = client.getDynamicsInfo(self.body_id, -1)
        self._inertial_offset = np.asarray(dynamics[3])
        if not np.allclose(dynamics[4], (0.0, 0.0, 0.0, 1.0)):
            raise RuntimeError(f"{_URDF}: the palm's inertial frame must not be rotated")
        self.constraint_id = client.createConstraint(
            parentBodyUniqueId=self.body_id,
            parentLinkIndex=-1,
            childBodyUniqueId=-1,
            childLinkIndex=-1,
            jointType=pybullet.JOINT_FIXED,
            jointAxis=(0.0, 0.0, 0.0),
            parentFramePosition=(-self._inertial_offset).tolist(),
            childFramePosition=PARK_POSITION_M,
        )
        self.park()

    def _com_pose(self, position, orientation) -> tuple[list[float], tuple]:
        rotation = np.asarray(pybullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        com = np.asarray(position, dtype=float) + rotation @ self._inertial_offset
        return com.tolist(), tuple(orientation)

    def teleport(self, position, orientation, opening: float) -> None:
        """Place the TCP at a world pose, at rest, with the fingers ``opening`` (m) apart.

        Only valid where the gripper is free of collisions (the approach pose).
        """
        com, orientation = self._com_pose(position, orientation)
        self._p.resetBasePositionAndOrientation(self.body_id, com, orientation)
        self._p.resetBaseVelocity(self.body_id, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        half = float(np.clip(opening, 0.0, MAX_OPENING_M)) / 2
        for joint in self.finger_joints:
            self._p.resetJointState(self.body_id, joint, half, 0.0)
        self.hold_opening(2 * half)
        self.move_to(position, orientation)

    def park(self) -> None:
        """Open fully and move out of the scene and the camera's view."""
        self.teleport(PARK_POSITION_M, (0.0, 0.0, 0.0, 1.0), MAX_OPENING_M)

    def move_to(self, position, orientation) -> None:
        """Set the constraint's target TCP pose (world frame); the solver drives there."""
        self._p.changeConstraint(
            self.constraint_id,
            jointChildPivot=list(position),
            jointChildFrameOrientation=list(orientation),
            maxForce=CONSTRAINT_FORCE_N,
        )

    def hold_opening(self, opening: float) -> None:
        """Servo both fingers to a total opening (m), clipped to [0, MAX_OPENING_M]."""
        self.closing = False
        half = float(np.clip(opening, 0.0, MAX_OPENING_M)) / 2
        self._p.setJointMotorControlArray(
            self.body_id,
            self.finger_joints,
            pybullet.POSITION_CONTROL,
            targetPositions=[half, half],
            forces=[OPENING_HOLD_FORCE_N] * 2,
        )

    def start_closing(self) -> None:
        """Drive both fingers inwards at CLOSING_SPEED_M_S, each under CLOSING_FORCE_N."""
        self.closing = True
        self._p.setJointMotorControlArray(
            self.body_id,
            self.finger_joints,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=[-CLOSING_SPEED_M_S] * 2,
            forces=[CLOSING_FORCE_N] * 2,
        )

    def tcp_position(self) -> np.ndarray:
        """Current TCP position in the world frame (m)."""
        com, orientation = self._p.getBasePositionAndOrientation(self.body_id)
        rotation = np.asarray(pybullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        return np.asarray(com) - rotation @ self._inertial_offset

    def opening(self) -> float:
        """Current distance between the finger pads (m)."""
        states = self._p.getJointStates(self.body_id, self.finger_joints)
        return float(sum(state[0] for state in states))

    def finger_speed(self) -> float:
        """Largest finger joint speed (m/s)."""
        states = self._p.getJointStates(self.body_id, self.finger_joints)
        return max(abs(state[1]) for state in states)

    def contacts(self, body_id: int | None = None, link: int | None = None) -> list[tuple]:
        """The gripper's load-carrying contacts, as PyBullet contact tuples.

        Args:
            body_id: Only contacts with this body.
            link: Only contacts on this gripper link.
        """
        kwargs = {"bodyA": self.body_id}
        if body_id is not None:
            kwargs["bodyB"] = body_id
        if link is not None:
            kwargs["linkIndexA"] = link
        return [
            c for c in self._p.getContactPoints(**kwargs) if c[9] > CONTACT_FORCE_N or c[8] < 0.0
        ]

    def touching(self) -> set[int]:
        """Ids of the bodies the gripper is in load-carrying contact with."""
        return {contact[2] for contact in self.contacts()}

    def resisting_force(self, direction, contacts: list[tuple] | None = None) -> float:
        """Summed contact force (N) pushing the gripper back against unit ``direction``.

        Args:
            direction: Unit motion direction, world frame.
            contacts: The gripper's contacts this step, if already queried.
        """
        direction = np.asarray(direction, dtype=float)
        contacts = self.contacts() if contacts is None else contacts
        # contact[7] is the normal on the other body, pointing towards the gripper.
        return float(sum(c[9] * max(0.0, -float(np.dot(c[7], direction))) for c in contacts))

    def held_between_fingers(self, body_id: int) -> bool:
        """True if ``body_id`` has a load-carrying contact with both finger links."""
        return all(self.contacts(body_id, link) for link in self.finger_joints)
