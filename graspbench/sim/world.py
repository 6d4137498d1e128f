"""The PyBullet world: one physics client, a table, a workspace, settling and bookkeeping.

World frame: metres, z up, the table's top surface at z = 0, the workspace a square
centred on the origin. Every motion in graspbench is bounded by a number of simulation
steps (never by wall-clock time), so a trial replays identically from its seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from graspbench.sim._quiet import c_output_silenced

TIME_STEP_S = 1.0 / 240.0
"""Fixed physics time step (s)."""
SOLVER_ITERATIONS = 100
SOLVER_RESIDUAL_M_S = 1e-7
"""PyBullet's default: the solver stops iterating early once every constraint's
velocity-level error is below this (m/s)."""
"""Constraint-solver iterations per step: fewer let grasped objects slip out of the fingers,
more only cost time (the measurements are in docs/benchmark.md, "Solver iterations")."""
GRAVITY_M_S2 = 9.81

TABLE_HALF_EXTENT_M = 0.5
"""Half side of the square table top (m); it covers the whole camera view."""
TABLE_THICKNESS_M = 0.05
TABLE_FRICTION = 0.6
"""Lateral friction of the table top (varnished wood against plastic or cardboard)."""

WORKSPACE_SIZE_M = 0.30
"""Side of the square workspace on the table (m). An object whose centre leaves it is removed."""
FALL_BELOW_M = -0.05
"""An object whose centre is this far below the table top (m) has fallen off the table."""

AT_REST_LINEAR_M_S = 0.005
"""An object moving slower than this (m/s) and AT_REST_ANGULAR_RAD_S counts as at rest."""
AT_REST_ANGULAR_RAD_S = 0.05
SETTLE_CHECK_EVERY_STEPS = 12
"""Velocities are checked every this many steps (0.05 s) while settling."""
DEFAULT_SETTLE_STEPS = 1200
"""Default settling budget: 5 s of simulated time."""

BLOWUP_LINEAR_M_S = 20.0
"""Speeds above these (m/s, rad/s) or non-finite states mean the solver has blown up."""
BLOWUP_ANGULAR_RAD_S = 300.0


@dataclass(frozen=True)
class RemovedObject:
    """An object taken out of the scene, and why.

    Attributes:
        name: Object name.
        reason: ``"grasped"``, ``"left_workspace"``, ``"fell_off_table"``, ``"blowup"``, or
            ``"unsettled"`` (still moving when a scene's settling budget ran out; redrawn).
        position: Its last centre-of-mass position in the world frame (m).
        step: The world's step counter when it was removed.
    """

    name: str
    reason: str
    position: tuple[float, float, float]
    step: int


@dataclass
class SettleResult:
    """What happened while the world settled.

    Attributes:
        steps: Simulation steps taken.
        at_rest: True if every object came to rest within the budget.
        removed: Objects removed because they left the workspace, fell or blew up.
        blowup: True if a physics blow-up was detected (those bodies are in ``removed``).
    """

    steps: int = 0
    at_rest: bool = True
    removed: list[RemovedObject] = field(default_factory=list)
    blowup: bool = False


@dataclass(frozen=True)
class SceneObject:
    """A body in the world that graspbench tracks as a graspable object.

    Attributes:
        body_id: PyBullet body unique id.
        name: Object name (from its spec).
        index: Position in the order objects were added to the scene (0-based, stable).
    """

    body_id: int
    name: str
    index: int


def vector3(values) -> tuple[float, float, float]:
    """A 3-vector as a tuple of Python floats."""
    x, y, z = (float(v) for v in values)
    return x, y, z


def body_state_is_bad(position, orientation, linear, angular) -> bool:
    """True if a body's state is non-finite or moving impossibly fast (a solver blow-up)."""
    values = (*position, *orientation, *linear, *angular)
    if not all(math.isfinite(x) for x in values):
        return True
    return (
        math.sqrt(sum(x * x for x in linear)) > BLOWUP_LINEAR_M_S
        or math.sqrt(sum(x * x for x in angular)) > BLOWUP_ANGULAR_RAD_S
    )


class World:
    """One PyBullet physics client with a table and the objects on it.

    Args:
        gui: Open the PyBullet GUI instead of a headless DIRECT client.
        solver_residual: The solver's early-stopping threshold (m/s, velocity error per
            constraint); larger values stop the 100 iterations sooner, which changes the
            outcome of individual attempts (docs/performance.md).
    """

    def __init__(self, gui: bool = False, solver_residual: float = SOLVER_RESIDUAL_M_S) -> None:
        if not solver_residual > 0:
            raise ValueError(f"solver_residual must be positive, got {solver_residual}")
        self._gui = gui
        self.solver_residual = float(solver_residual)
        mode = pybullet.GUI if gui else pybullet.DIRECT
        with c_output_silenced():  # connecting prints "argv[0]="
            self.client: BulletClient | None = BulletClient(connection_mode=mode)
        self.objects: dict[int, SceneObject] = {}
        self.removed: list[RemovedObject] = []
        self.step_count = 0
        self.table_id = -1
        self._next_index = 0
        self.observers: list[Callable[[int], None]] = []
        """Called with the step count after every simulation step (a replay renders
        frames with them; they must not change the simulation)."""
        self.reset()

    @property
    def p(self) -> BulletClient:
        """The live physics client; raises if the world was closed."""
        if self.client is None:
            raise RuntimeError("the world has been closed")
        return self.client

    def reset(self) -> None:
        """Empty the simulation and rebuild the table, with deterministic solver settings."""
        p = self.p
        p.resetSimulation()
        p.setPhysicsEngineParameter(
            fixedTimeStep=TIME_STEP_S,
            numSolverIterations=SOLVER_ITERATIONS,
            solverResidualThreshold=self.solver_residual,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
        )
        p.setGravity(0.0, 0.0, -GRAVITY_M_S2)
        half = [TABLE_HALF_EXTENT_M, TABLE_HALF_EXTENT_M, TABLE_THICKNESS_M / 2]
        collision = p.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        visual = p.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[0.82, 0.72, 0.58, 1.0]
        )
        self.table_id = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=[0.0, 0.0, -TABLE_THICKNESS_M / 2],
        )
        p.changeDynamics(self.table_id, -1, lateralFriction=TABLE_FRICTION)
        self.objects = {}
        self.removed = []
        self.step_count = 0
        self._next_index = 0

    def add_object(self, body_id: int, name: str) -> SceneObject:
        """Register a loaded body as a graspable scene object."""
        obj = SceneObject(body_id=body_id, name=name, index=self._next_index)
        self._next_index += 1
        self.objects[body_id] = obj
        return obj

    def remove_object(self, body_id: int, reason: str) -> RemovedObject:
        """Remove a scene object from the simulation and record why."""
        obj = self.objects.pop(body_id)
        position, _ = self.p.getBasePositionAndOrientation(body_id)
        record = RemovedObject(
            name=obj.name,
            reason=reason,
            position=vector3(position),
            step=self.step_count,
        )
        self.p.removeBody(body_id)
        self.removed.append(record)
        return record

    def step(self, n: int = 1) -> None:
        """Advance the simulation by ``n`` fixed time steps."""
        p = self.p
        if not self.observers:
            for _ in range(n):
                p.stepSimulation()
            self.step_count += n
            return
        for _ in range(n):
            p.stepSimulation()
            self.step_count += 1
            for observer in self.observers:
                observer(self.step_count)

    def in_workspace(self, position) -> bool:
        """True if a world-frame point's x and y lie inside the workspace square."""
        half = WORKSPACE_SIZE_M / 2
        return abs(position[0]) <= half and abs(position[1]) <= half

    def prune(self, remove: bool = True) -> tuple[list[RemovedObject], bool]:
        """Remove objects that blew up, fell off the table or left the workspace.

        Args:
            remove: If False, only report them and leave every body in place (a labeller
                that restores a saved state needs the same bodies to exist).

        Returns:
            The records of the (would-be) removed objects, and whether any of them blew up.
        """
        p = self.p
        removed: list[RemovedObject] = []
        blowup = False
        for body_id in list(self.objects):
            position, orientation = p.getBasePositionAndOrientation(body_id)
            linear, angular = p.getBaseVelocity(body_id)
            reason = None
            if body_state_is_bad(position, orientation, linear, angular):
                blowup, reason = True, "blowup"
            elif position[2] < FALL_BELOW_M:
                reason = "fell_off_table"
            elif not self.in_workspace(position):
                reason = "left_workspace"
            if reason is None:
                continue
            if remove:
                removed.append(self.remove_object(body_id, reason))
            else:
                removed.append(
                    RemovedObject(
                        name=self.objects[body_id].name,
                        reason=reason,
                        position=vector3(position),
                        step=self.step_count,
                    )
                )
        return removed, blowup

    def objects_at_rest(self) -> bool:
        """True if every scene object moves slower than the at-rest thresholds."""
        p = self.p
        for body_id in self.objects:
            linear, angular = p.getBaseVelocity(body_id)
            if (
                math.sqrt(sum(x * x for x in linear)) > AT_REST_LINEAR_M_S
                or math.sqrt(sum(x * x for x in angular)) > AT_REST_ANGULAR_RAD_S
            ):
                return False
        return True

    def settle(self, max_steps: int = DEFAULT_SETTLE_STEPS) -> SettleResult:
        """Step until every object is at rest or ``max_steps`` steps are spent.

        Objects that leave the workspace, fall off the table or blow up on the way are
        removed and recorded (also in ``self.removed``).

        Args:
            max_steps: Step budget (steps); 0 only reports whether everything is at rest.

        Returns:
            The steps taken, whether everything came to rest, and what was removed.
        """
        result = SettleResult(at_rest=max_steps <= 0 and self.objects_at_rest())
        while result.steps < max_steps:
            n = min(SETTLE_CHECK_EVERY_STEPS, max_steps - result.steps)
            self.step(n)
            result.steps += n
            removed, blowup = self.prune()
            result.removed.extend(removed)
            result.blowup |= blowup
            if self.objects_at_rest():
                result.at_rest = True
                break
        return result

    def object_poses(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """World-frame (position (m), quaternion xyzw) of every scene object, by body id."""
        p = self.p
        poses = {}
        for body_id in self.objects:
            position, orientation = p.getBasePositionAndOrientation(body_id)
            poses[body_id] = (np.asarray(position), np.asarray(orientation))
        return poses

    def highest_point(self) -> float:
        """Top of the tallest object's axis-aligned bounding box (m); 0 with no objects."""
        tops = [self.p.getAABB(body_id)[1][2] for body_id in self.objects]
        return max(tops, default=0.0)

    def close(self) -> None:
        """Disconnect the physics client. Safe to call more than once."""
        if self.client is not None:
            try:
                self.client.disconnect()
            except pybullet.error:
                pass
            self.client = None

    def __del__(self) -> None:
        self.close()
