"""Executing a world-frame grasp with the parallel-jaw gripper, the way the paper does.

The gripper starts above every object at the grasp's yaw and opening, descends along the
camera's optical axis to EPSILON_M past the grasp point (stopping on contact), closes under
a bounded force, lifts by LIFT_HEIGHT_M and holds. Every phase has a step budget.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from graspbench.grasp import WorldGrasp
from graspbench.sim.gripper import (
    DESCENT_STOP_FORCE_N,
    MAX_OPENING_M,
    Gripper,
    top_down_quaternion,
)
from graspbench.sim.world import TIME_STEP_S, World, body_state_is_bad

EPSILON_M = 0.01
"""How far past the grasp point, along the optical axis, the fingertips go (the paper's 1 cm)."""
SAFE_CLEARANCE_M = 0.02
"""The descent starts this far above the highest object (m)."""
LIFT_HEIGHT_M = 0.15
"""How far the gripper lifts after closing (m)."""
TABLE_NAME = "table"
"""How an attempt's ``collided_with`` names the table."""
SUCCESS_LIFT_M = 0.10
"""An object counts as grasped if it rose at least this much (m) and is between the fingers."""


@dataclass(frozen=True)
class ExecutionConfig:
    """Speeds and step budgets of a grasp execution.

    Attributes:
        approach_speed: Descent speed of the TCP target (m/s).
        lift_speed: Lift speed of the TCP target (m/s).
        converge_steps: Steps allowed for the gripper to reach the end of the descent.
        close_steps: Step budget for closing the fingers.
        close_still_m_s: Fingers slower than this (m/s) have stopped closing.
        hold_steps: Steps the gripper holds still after lifting, before success is judged.
    """

    approach_speed: float = 0.25
    lift_speed: float = 0.3
    converge_steps: int = 12
    close_steps: int = 120
    close_still_m_s: float = 0.002
    hold_steps: int = 60


@dataclass
class GraspAttempt:
    """The record of one physically executed grasp.

    Attributes:
        success: An object rose SUCCESS_LIFT_M or more and ends between both fingers.
        object: Name of the grasped object, else None.
        target: Name of the object under the grasp centre when planned, else None.
        collision: The gripper touched the table or an object other than ``target``
            before closing.
        collided_with: Names of what it touched that way (TABLE_NAME for the table).
        contact_stop: The descent stopped early on a contact.
        close_z: Height of the TCP (fingertips) when the fingers started closing (m).
        final_opening: Finger opening at the end of the hold (m).
        lift_height: Rise of the grasped (or else the most-lifted) object (m).
        steps: Simulation steps the attempt used.
        x: Grasp point, world frame (m).
        y: Grasp point, world frame (m).
        z: Grasp point, world frame (m).
        yaw: Closing-axis angle about world +z (rad).
        opening: Commanded opening after clipping to MAX_OPENING_M (m).
        blowup: The solver blew up during the attempt (the gripper's or an object's state
            became non-finite or impossibly fast); such objects are removed and recorded.
        no_depth: The grasp centre had no depth reading, so nothing was executed.
    """

    success: bool
    object: str | None
    target: str | None
    collision: bool
    collided_with: tuple[str, ...]
    contact_stop: bool
    close_z: float
    final_opening: float
    lift_height: float
    steps: int
    x: float
    y: float
    z: float
    yaw: float
    opening: float
    blowup: bool = False
    no_depth: bool = False

    @classmethod
    def without_depth(cls, target: str | None) -> GraspAttempt:
        """The failed, unexecuted attempt at a pixel without a depth reading."""
        nan = float("nan")
        return cls(
            success=False,
            object=None,
            target=target,
            collision=False,
            collided_with=(),
            contact_stop=False,
            close_z=nan,
            final_opening=0.0,
            lift_height=0.0,
            steps=0,
            x=nan,
            y=nan,
            z=nan,
            yaw=nan,
            opening=0.0,
            no_depth=True,
        )

    def as_dict(self) -> dict:
        """Plain-value form, e.g. for an environment's ``info``."""
        return asdict(self)


def straight_line(
    gripper: Gripper, world: World, start, end, orientation, speed: float, stop_on_contact: bool
) -> tuple[set[int], bool]:
    """Move the TCP target from ``start`` to ``end`` at ``speed``; optionally stop on contact.

    Args:
        gripper: The world's gripper.
        world: The world, stepped once per motion step.
        start: TCP start position, world frame (m).
        end: TCP end position, world frame (m).
        orientation: Gripper orientation quaternion (x, y, z, w), held throughout.
        speed: TCP target speed (m/s).
        stop_on_contact: Stop once contacts push back against the motion with more than
            DESCENT_STOP_FORCE_N.

    Returns:
        The bodies touched on the way, and whether the motion stopped early on a contact.
    """
    start, end = np.asarray(start, float), np.asarray(end, float)
    distance = float(np.linalg.norm(end - start))
    n_steps = max(1, math.ceil(distance / (speed * TIME_STEP_S)))
    direction = (end - start) / max(distance, 1e-12)
    touched: set[int] = set()
    for i in range(1, n_steps + 1):
        gripper.move_to(start + (end - start) * (i / n_steps), orientation)
        world.step()
        contacts = gripper.contacts()
        touched |= {contact[2] for contact in contacts}
        if stop_on_contact and gripper.resisting_force(direction, contacts) > DESCENT_STOP_FORCE_N:
            gripper.move_to(gripper.tcp_position(), orientation)
            return touched, True
    return touched, False


def descend(
    gripper: Gripper, world: World, start, end, orientation, config: ExecutionConfig
) -> tuple[set[int], bool]:
    """The approach of an execution: down from ``start`` to ``end``, stopping on push-back.

    Without an early stop the gripper gets ``config.converge_steps`` to settle at ``end``.

    Args:
        gripper: The world's gripper, already at ``start`` with its opening set.
        world: The world.
        start: TCP start position, world frame (m).
        end: TCP end of the descent, world frame (m).
        orientation: Gripper orientation quaternion (x, y, z, w).
        config: Speeds and budgets.

    Returns:
        The bodies touched on the way, and whether the descent stopped on a contact.
    """
    touched, contact_stop = straight_line(
        gripper, world, start, end, orientation, config.approach_speed, stop_on_contact=True
    )
    if not contact_stop:
        for _ in range(config.converge_steps):
            world.step()
            touched |= gripper.touching()
    return touched, contact_stop


def close_fingers(world: World, gripper: Gripper, config: ExecutionConfig) -> None:
    """Close the fingers until they stop (``close_still_m_s``) or ``close_steps`` pass."""
    gripper.start_closing()
    for _ in range(config.close_steps):
        world.step()
        if gripper.finger_speed() < config.close_still_m_s:
            break


def holds(gripper: Gripper, body: int, rise: float, min_rise: float) -> bool:
    """The success judge: ``body`` rose at least ``min_rise`` (m) and is between the fingers.

    The benchmark's attempts apply it with ``SUCCESS_LIFT_M`` after their lift, and the
    labeller's screen with the same allowed lag below its shorter lift, so trials and labels
    share one judge.
    """
    return rise >= min_rise and gripper.held_between_fingers(body)


def execute_grasp(
    world: World,
    gripper: Gripper,
    grasp: WorldGrasp,
    approach_axis=(0.0, 0.0, -1.0),
    target_body: int | None = None,
    config: ExecutionConfig | None = None,
    remove: bool = True,
) -> GraspAttempt:
    """Execute one top-down grasp and judge it; a grasped object is removed from the world.

    Args:
        world: The world holding the scene.
        gripper: The world's gripper (parked; it is parked again afterwards).
        grasp: World-frame grasp (position in m, yaw in rad, opening in m).
        approach_axis: Unit descent direction (world frame), the camera's optical axis.
            Only vertical approaches are supported: the gripper is a planar top-down one.
        target_body: Body id of the object the planner aimed at, if known.
        config: Speeds and budgets; defaults to ``ExecutionConfig()``.
        remove: Remove the grasped object, and objects that fell or left the workspace,
            from the world. A labeller that restores a saved state afterwards passes False.

    Returns:
        The attempt record.
    """
    config = config or ExecutionConfig()
    axis = np.asarray(approach_axis, dtype=float)
    if not np.allclose(axis, (0.0, 0.0, -1.0), atol=1e-6):
        raise ValueError(f"only a vertical top-down approach is supported, got axis {axis}")
    start_step = world.step_count
    p = world.p
    names = {body: obj.name for body, obj in world.objects.items()}
    names[world.table_id] = TABLE_NAME
    heights_before = {body: pose[0][2] for body, pose in world.object_poses().items()}

    orientation = top_down_quaternion(grasp.yaw)
    opening = float(np.clip(grasp.opening, 0.0, MAX_OPENING_M))
    bottom = np.asarray(grasp.position, dtype=float) + EPSILON_M * axis
    top_z = max(world.highest_point(), bottom[2]) + SAFE_CLEARANCE_M
    start = np.array([bottom[0], bottom[1], top_z])

    gripper.teleport(start, orientation, opening)
    touched, contact_stop = descend(gripper, world, start, bottom, orientation, config)
    collided = sorted(names.get(body, str(body)) for body in touched if body != target_body)
    blowup = world.prune(remove)[1]

    close_z = float(gripper.tcp_position()[2])
    close_fingers(world, gripper, config)
    blowup |= world.prune(remove)[1]

    lift_from = gripper.tcp_position()
    straight_line(
        gripper,
        world,
        lift_from,
        lift_from - axis * LIFT_HEIGHT_M,
        orientation,
        config.lift_speed,
        stop_on_contact=False,
    )
    world.step(config.hold_steps)
    blowup |= world.prune(remove)[1]

    lifted = {
        body: p.getBasePositionAndOrientation(body)[0][2] - z0
        for body, z0 in heights_before.items()
        if body in world.objects
    }
    held = [body for body, rise in lifted.items() if holds(gripper, body, rise, SUCCESS_LIFT_M)]
    grasped = max(held, key=lambda body: lifted[body]) if held else None
    final_opening = gripper.opening()
    best_rise = lifted[grasped] if grasped is not None else max(lifted.values(), default=0.0)
    gripper_blowup = body_state_is_bad(
        *p.getBasePositionAndOrientation(gripper.body_id), *p.getBaseVelocity(gripper.body_id)
    )

    if grasped is not None and remove:
        world.remove_object(grasped, "grasped")
    gripper.park()
    blowup |= world.prune(remove)[1] or gripper_blowup
    return GraspAttempt(
        success=grasped is not None,
        object=names[grasped] if grasped is not None else None,
        target=names.get(target_body) if target_body is not None else None,
        collision=bool(collided),
        collided_with=tuple(collided),
        contact_stop=contact_stop,
        close_z=close_z,
        final_opening=max(final_opening, 0.0),
        lift_height=float(best_rise),
        steps=world.step_count - start_step,
        x=float(grasp.position[0]),
        y=float(grasp.position[1]),
        z=float(grasp.position[2]),
        yaw=float(grasp.yaw),
        opening=opening,
        blowup=blowup,
    )
