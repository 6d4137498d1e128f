"""Labelling grasps by executing them: candidate sampling, a fast physical screen, confirmation.

A candidate is an image-space grasp (u, v, phi, w). It is lifted into the world with the
observed depth at its centre pixel exactly as the benchmark lifts a planner's grasp, then
judged in up to three stages, each from the scene's saved state (``restoreState``), so
attempts are independent:

1. **Sweep.** The gripper, open to the candidate's width, is placed along its vertical
   descent every SWEEP_STEP_M, top first, and the engine's collision detection is asked
   for contacts (no simulation steps). A descent whose first touch is another object fails
   (labels never disturb a neighbour: collision-free, as the paper's are). A descent that
   touches nothing goes on to the attempt from the grasp pose; one whose first touch is the
   target or the table goes on from the last clear pose above that touch.
2. **Attempt.** From there the gripper descends to the grasp pose as the benchmark does
   (stopping where contacts push back, touching no other object), closes under the
   benchmark's force and lifts SCREEN_LIFT_M. Fingers that close on nothing stop the
   attempt at once. A success lifts the object under the grasp centre between both
   fingers; it is a label. So a finger may slide down a bowl's wall or stop on the table
   beside a flat object, exactly as in an evaluated trial, where such a grasp counts as a
   success (a table contact is flagged in the trial's ``collision`` column).
3. **Confirm (optional).** Each success is executed again with the benchmark's own
   :func:`~graspbench.sim.execution.execute_grasp` (descent, close, 15 cm lift, hold) and
   kept only if that succeeds on the same object without touching another object, so
   every label is true under the benchmark's execution. It costs about 290 steps per label
   on top of about 110 per attempt.

All positions are world-frame metres unless named ``*_px`` (image pixels).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from graspbench.grasp import MAX_WIDTH_PX, Grasp, WorldGrasp, lift_grasp
from graspbench.sim.camera import Camera
from graspbench.sim.execution import (
    EPSILON_M,
    LIFT_HEIGHT_M,
    SAFE_CLEARANCE_M,
    SUCCESS_LIFT_M,
    TABLE_NAME,
    ExecutionConfig,
    close_fingers,
    descend,
    execute_grasp,
    holds,
)
from graspbench.sim.gripper import (
    FINGER_THICKNESS_M,
    FINGER_WIDTH_M,
    MAX_OPENING_M,
    Gripper,
    top_down_quaternion,
)
from graspbench.sim.scene import Scene
from graspbench.sim.world import TIME_STEP_S, World

LABELLER_VERSION = 2
"""What counts as a label; bumped when that changes, recorded in each dataset's manifest
(the versions are described in docs/datasets.md)."""
FOREGROUND_HEIGHT_M = 0.005
"""A pixel whose surface is this far above the table is on an object (m)."""
PAD_CLEARANCE_M = 0.006
"""Room the depth sampler leaves between each finger pad and the object's edge (m)."""
SWEEP_STEP_M = 0.015
"""Spacing of the gripper poses checked along the descent (m). Below the palm's 2 cm
height, so consecutive poses overlap and together cover the whole swept volume."""
SWEEP_MARGIN_M = 0.001
"""A gripper pose closer than this to anything counts as a collision (m)."""
SCREEN_LIFT_M = 0.06
"""How far the screen lifts before judging (m)."""
SCREEN_MIN_RISE_M = SCREEN_LIFT_M - (LIFT_HEIGHT_M - SUCCESS_LIFT_M)
"""An object must rise this much, between both fingers, to pass the screen (m): it may lag
the gripper as much as the benchmark allows (a bowl held by its rim tilts as it rises)."""
SCREEN_HOLD_STEPS = 10
"""Steps the screen holds after its lift, so a slipping object falls before it is judged."""
EMPTY_OPENING_M = 0.002
"""Fingers that closed to less than this hold nothing (m)."""
FOOTPRINT_LINES = 5
"""Parallel lines across a finger's width on which the depth sampler reads the surface."""
SAMPLER_OVERSAMPLING = 4
"""Depth-sampler draws per wanted candidate; draws with no room for the fingers are dropped."""


@dataclass(frozen=True)
class LabelConfig:
    """How candidates are drawn and how many are tried per image.

    Attributes:
        attempts: Candidates physically tried per image (fewer once ``max_labels`` is
            reached).
        max_labels: Successes kept per image; labelling stops at this many.
        uniform_fraction: Share of candidates drawn uniformly over the image (any centre,
            angle and width) rather than by the depth sampler, so labels are not only the
            sampler's favourites.
        collision_free: Keep only grasps whose gripper touches no object but the target
            before closing (always true of the sweep and the attempt; also demanded of the
            confirmation). The table may be touched, as in the benchmark's trials.
        confirm: Re-execute every success with the benchmark's full execution and keep
            only the confirmed ones.
    """

    attempts: int = 48
    max_labels: int = 32
    uniform_fraction: float = 0.25
    collision_free: bool = True
    confirm: bool = False

    def __post_init__(self) -> None:
        if self.attempts < 1 or self.max_labels < 1:
            raise ValueError("attempts and max_labels must be at least 1")
        if not 0.0 <= self.uniform_fraction <= 1.0:
            raise ValueError(f"uniform_fraction {self.uniform_fraction} is outside [0, 1]")


@dataclass
class LabelStats:
    """What labelling one image cost and found.

    Attributes:
        attempts: Candidates tried.
        no_depth: Candidates whose centre had no depth reading.
        off_object: Candidates whose centre was not on an object (not executed).
        swept_out: Candidates whose descent sweep first touches another object.
        screened: Candidates physically attempted (descend where needed, close, lift).
        passed: Attempts that lifted their target.
        confirmed: Passed attempts executed in full (with ``confirm``).
        labels: Successes kept.
        uniform_attempts: Tried candidates that were drawn uniformly.
        uniform_labels: Labels among them.
        steps: Simulation steps spent (screen and confirmation).
        seconds: Wall time per stage: ``sweep``, ``screen``, ``confirm``, ``sample``.
    """

    attempts: int = 0
    no_depth: int = 0
    off_object: int = 0
    swept_out: int = 0
    screened: int = 0
    passed: int = 0
    confirmed: int = 0
    labels: int = 0
    uniform_attempts: int = 0
    uniform_labels: int = 0
    steps: int = 0
    seconds: dict[str, float] = field(
        default_factory=lambda: {"sample": 0.0, "sweep": 0.0, "screen": 0.0, "confirm": 0.0}
    )


@dataclass(frozen=True)
class Candidate:
    """A grasp to try and where it came from.

    Attributes:
        grasp: Image-space grasp (px, rad).
        uniform: Drawn uniformly rather than by the depth sampler.
    """

    grasp: Grasp
    uniform: bool


def surface_heights(depth: np.ndarray, camera: Camera) -> np.ndarray:
    """World z (m) of the surface seen at every pixel of a depth image (m); NaN without reading."""
    k = camera.intrinsics
    v, u = np.mgrid[0 : k.height, 0 : k.width]
    z = camera.deproject(u, v, depth)[..., 2]
    z[~((depth > 0) & np.vectorize(camera.reads)(depth))] = np.nan
    return z


def max_width_px(camera: Camera, depth_m: float) -> float:
    """The gripper's largest opening seen at ``depth_m`` (px), capped at MAX_WIDTH_PX."""
    return min(MAX_OPENING_M / camera.metres_per_pixel(depth_m), MAX_WIDTH_PX)


def depth_candidates(
    depth: np.ndarray, camera: Camera, rng: np.random.Generator, n: int
) -> list[Grasp]:
    """Up to ``n`` grasps whose fingers fit either side of an object's cross-section.

    A foreground pixel and an angle are drawn. The surface heights under each finger's
    footprint (FINGER_WIDTH_M across the closing axis, FINGER_THICKNESS_M along it) are read
    from the depth image at every pixel step along the axis; each pad is placed
    PAD_CLEARANCE_M beyond the first position on its side where the whole footprint lies
    below the fingertips (EPSILON_M under the centre's surface, or on the table for flat
    objects). The grasp is centred between the pads. Draws with no such room within the
    gripper's reach are dropped.

    Args:
        depth: Observed depth image (H, W), metres.
        camera: The camera of the image.
        rng: Generator of every draw.
        n: Grasps wanted.
    """
    heights = np.nan_to_num(surface_heights(depth, camera), nan=0.0)
    k = camera.intrinsics
    rows, cols = np.nonzero(heights > FOREGROUND_HEIGHT_M)
    if len(rows) == 0 or n <= 0:
        return []
    draws = n * SAMPLER_OVERSAMPLING
    pick = rng.integers(0, len(rows), size=draws)
    rows, cols = rows[pick], cols[pick]
    angles = rng.uniform(-math.pi / 2, math.pi / 2, size=draws)
    centre_depth = depth[rows, cols].astype(float)
    metres_per_px = centre_depth / camera.intrinsics.fx
    px = float(np.median(metres_per_px))
    half = int(math.ceil(MAX_OPENING_M / px / 2)) + 1
    thickness = max(1, int(math.ceil(FINGER_THICKNESS_M / px)))
    across = np.linspace(-FINGER_WIDTH_M / 2, FINGER_WIDTH_M / 2, FOOTPRINT_LINES) / px
    t = np.arange(-half - thickness, half + thickness + 1, dtype=float)
    axis = np.stack([np.cos(angles), -np.sin(angles)], axis=1)
    normal = np.stack([-axis[:, 1], axis[:, 0]], axis=1)
    # Surface heights on FOOTPRINT_LINES parallel lines: (draws, lines, positions).
    u = cols[:, None, None] + axis[:, None, 0:1] * t + normal[:, None, 0:1] * across[:, None]
    v = rows[:, None, None] + axis[:, None, 1:2] * t + normal[:, None, 1:2] * across[:, None]
    iu, iv = np.rint(u).astype(int), np.rint(v).astype(int)
    inside = (iu >= 0) & (iu < k.width) & (iv >= 0) & (iv < k.height)
    profile = np.zeros(u.shape)
    profile[inside] = heights[iv[inside], iu[inside]]
    # Fingertips of a grasp on a flat object stop on the table, above the table's pixels.
    tip_z = np.maximum(heights[rows, cols] - EPSILON_M - SWEEP_MARGIN_M, FOREGROUND_HEIGHT_M)
    blocked = (profile >= tip_z[:, None, None]).any(axis=1).astype(int)
    # A finger whose pad is at position j covers j .. j +- thickness: free if none blocked.
    window = np.cumsum(np.pad(blocked, ((0, 0), (1, 0))), axis=1)
    centre = half + thickness
    grasps: list[Grasp] = []
    for i in range(draws):
        if len(grasps) == n:
            break
        ahead = [
            j
            for j in range(centre + 1, centre + half + 1)
            if window[i, j + thickness + 1] - window[i, j] == 0
        ]
        behind = [
            j
            for j in range(centre - 1, centre - half - 1, -1)
            if window[i, j + 1] - window[i, j - thickness] == 0
        ]
        if not ahead or not behind:
            continue
        clearance_px = PAD_CLEARANCE_M / metres_per_px[i]
        plus, minus = ahead[0] - centre, behind[0] - centre
        width = (plus - minus) + 2 * clearance_px
        if width * metres_per_px[i] > MAX_OPENING_M or width > MAX_WIDTH_PX:
            continue
        offset = (plus + minus) / 2
        cu = cols[i] + axis[i, 0] * offset
        cv = rows[i] + axis[i, 1] * offset
        if not (0 <= cu <= k.width - 1 and 0 <= cv <= k.height - 1):
            continue
        grasps.append(Grasp(float(cu), float(cv), float(angles[i]), float(width)))
    return grasps


def uniform_candidates(
    camera: Camera, rng: np.random.Generator, n: int, table_depth_m: float
) -> list[Grasp]:
    """``n`` grasps with uniform centre (px), angle (rad) and width up to the gripper's reach."""
    k = camera.intrinsics
    u = rng.uniform(0, k.width - 1, size=n)
    v = rng.uniform(0, k.height - 1, size=n)
    angles = rng.uniform(-math.pi / 2, math.pi / 2, size=n)
    widths = rng.uniform(0, max_width_px(camera, table_depth_m), size=n)
    return [
        Grasp(float(a), float(b), float(c), float(d))
        for a, b, c, d in zip(u, v, angles, widths, strict=True)
    ]


def stored_form(grasp: Grasp) -> Grasp:
    """The grasp rounded to float32, as a dataset stores it.

    Candidates are executed in this form, so a stored label is exactly the grasp that
    succeeded: borderline grasps can flip under a change of 1e-7 rad.
    """
    values = np.array([grasp.u, grasp.v, grasp.angle, grasp.width], dtype=np.float32)
    return Grasp(*(float(x) for x in values))


def draw_candidates(
    depth: np.ndarray, camera: Camera, rng: np.random.Generator, config: LabelConfig
) -> list[Candidate]:
    """The image's candidates in the order they are tried: both kinds, shuffled together."""
    n_uniform = int(round(config.attempts * config.uniform_fraction))
    table_depth = float(np.nanmax(np.where(depth > 0, depth, np.nan)))
    sampled = depth_candidates(depth, camera, rng, config.attempts - n_uniform)
    # Where the depth sampler finds too little (tiny or no objects), uniform draws fill in.
    n_uniform = config.attempts - len(sampled)
    uniform = uniform_candidates(camera, rng, n_uniform, table_depth)
    candidates = [Candidate(stored_form(g), False) for g in sampled] + [
        Candidate(stored_form(g), True) for g in uniform
    ]
    order = rng.permutation(len(candidates))
    return [candidates[i] for i in order]


class Labeller:
    """Labels one scene's candidates physically; the world's state is restored between them.

    Args:
        world: The world holding the settled scene (its state is saved on construction).
        gripper: The world's gripper, parked.
        camera: The camera of the observed image.
        depth: The observed depth image (H, W), metres: candidates are lifted with it.
        segmentation: Object index + 1 per pixel of the same frame (0: no object), as the
            environment's ``segmentation`` observation.
        execution: The benchmark's execution settings.
    """

    def __init__(
        self,
        world: World,
        gripper: Gripper,
        camera: Camera,
        depth: np.ndarray,
        segmentation: np.ndarray,
        execution: ExecutionConfig | None = None,
    ) -> None:
        self.world = world
        self.gripper = gripper
        self.camera = camera
        self.depth = depth
        self.segmentation = segmentation
        self.execution = execution or ExecutionConfig()
        self._state = world.p.saveState()
        self._bodies = [world.table_id, *world.objects]
        self._body_of_index = {obj.index + 1: body for body, obj in world.objects.items()}
        self._positions = {
            body: np.array(world.p.getBasePositionAndOrientation(body)[0]) for body in world.objects
        }
        self.last_disturbance_m = 0.0
        """How far the last fully executed attempt moved another object at most (m)."""

    @classmethod
    def for_scene(cls, scene: Scene, observation: dict) -> Labeller:
        """A labeller of the scene that has just been observed.

        Args:
            scene: The built and observed scene (``PlanarGraspEnv.scene``).
            observation: Its observation (depth and segmentation, as the environment's);
                its depth (m) is what candidates are lifted with.
        """
        return cls(
            scene.world,
            scene.gripper,
            scene.camera,
            observation["depth"],
            observation["segmentation"],
            scene.execution,
        )

    def release(self) -> None:
        """Free the saved state (the labeller cannot restore afterwards)."""
        if self._state is not None:
            self.world.p.removeState(self._state)
            self._state = None

    def restore(self) -> None:
        """Put the scene back exactly as it was saved."""
        self.world.p.restoreState(stateId=self._state)

    def disturbance(self, target: int) -> float:
        """Largest distance (m) any object but ``target`` has moved since the state was saved."""
        p = self.world.p
        moved = [
            float(np.linalg.norm(np.array(p.getBasePositionAndOrientation(body)[0]) - start))
            for body, start in self._positions.items()
            if body != target
        ]
        return max(moved, default=0.0)

    def target_of(self, grasp: Grasp) -> int | None:
        """Body id of the object under the grasp centre, else None."""
        row, col = self.camera.pixel_index(grasp.u, grasp.v)
        return self._body_of_index.get(int(self.segmentation[row, col]))

    def sweep(self, world_grasp: WorldGrasp, target: int) -> tuple[bool, float | None]:
        """Where the open gripper can come down towards the grasp pose without stepping.

        Places the gripper at poses SWEEP_STEP_M apart from the execution's start height
        down to the grasp pose, top first, and asks for contacts within SWEEP_MARGIN_M.

        Args:
            world_grasp: The lifted candidate (world frame, m, rad).
            target: Body id of the object under the grasp centre.

        Returns:
            Whether the descent may be tried (its first touch is not another object), and
            the TCP height (m, world z) of the last clear pose above the first touch of the
            target or the table, from which the attempt descends physically; None when the
            whole descent is clear.
        """
        p = self.world.p
        orientation = top_down_quaternion(world_grasp.yaw)
        bottom = self._grasp_pose(world_grasp)
        top_z = max(self.world.highest_point(), bottom[2]) + SAFE_CLEARANCE_M
        n = max(1, math.ceil((top_z - bottom[2]) / SWEEP_STEP_M))
        body = self.gripper.body_id
        allowed = {target, self.world.table_id}
        clear_z = None
        for z in np.linspace(top_z, bottom[2], n + 1):
            self.gripper.teleport((bottom[0], bottom[1], z), orientation, world_grasp.opening)
            touched = [b for b in self._bodies if p.getClosestPoints(body, b, SWEEP_MARGIN_M)]
            if touched:
                if not allowed.issuperset(touched):
                    return False, None
                return True, z if clear_z is None else clear_z
            clear_z = float(z)
        return True, None

    def _grasp_pose(self, world_grasp: WorldGrasp) -> np.ndarray:
        """The TCP position at the end of the descent: EPSILON_M past the grasp point (m)."""
        bottom = np.asarray(world_grasp.position, dtype=float)
        return bottom + EPSILON_M * self.camera.optical_axis

    def screen(
        self, world_grasp: WorldGrasp, target: int, start_z: float | None = None
    ) -> tuple[bool, int]:
        """Reach the grasp pose, close and lift SCREEN_LIFT_M; True if the target came along.

        Args:
            world_grasp: The lifted candidate (world frame, m, rad).
            target: Body id of the object under the grasp centre.
            start_z: None: start at the grasp pose (a clear descent). Else the TCP height (m)
                to descend from, as the benchmark does: stopping where contacts push back,
                and failing if the gripper touches anything but the target and the table.

        Returns:
            Whether the target rose SCREEN_MIN_RISE_M between both fingers, and the steps.
        """
        world, gripper, config = self.world, self.gripper, self.execution
        p = world.p
        orientation = top_down_quaternion(world_grasp.yaw)
        bottom = self._grasp_pose(world_grasp)
        start_step = world.step_count
        z0 = p.getBasePositionAndOrientation(target)[0][2]
        if start_z is None:
            gripper.teleport(bottom, orientation, world_grasp.opening)
        else:
            start = np.array([bottom[0], bottom[1], start_z])
            gripper.teleport(start, orientation, world_grasp.opening)
            touched, _ = descend(gripper, world, start, bottom, orientation, config)
            if not touched <= {target, world.table_id}:
                return False, world.step_count - start_step
        close_fingers(world, gripper, config)
        if gripper.opening() < EMPTY_OPENING_M or not gripper.held_between_fingers(target):
            return False, world.step_count - start_step
        lift_steps = max(1, math.ceil(SCREEN_LIFT_M / (config.lift_speed * TIME_STEP_S)))
        start = gripper.tcp_position()
        for i in range(1, lift_steps + 1):
            gripper.move_to(
                start + np.array([0.0, 0.0, SCREEN_LIFT_M * i / lift_steps]), orientation
            )
            world.step()
        world.step(SCREEN_HOLD_STEPS)
        rise = p.getBasePositionAndOrientation(target)[0][2] - z0
        held = holds(gripper, target, rise, SCREEN_MIN_RISE_M)
        return held, world.step_count - start_step

    def confirm(
        self, world_grasp: WorldGrasp, target: int, collision_free: bool
    ) -> tuple[bool, int]:
        """Execute in full as the benchmark does; True for a clean success on ``target``."""
        attempt = execute_grasp(
            self.world,
            self.gripper,
            world_grasp,
            approach_axis=self.camera.optical_axis,
            target_body=target,
            config=self.execution,
            remove=False,
        )
        ok = (
            attempt.success
            and attempt.object == self.world.objects[target].name
            and not attempt.blowup
            and not (collision_free and set(attempt.collided_with) - {TABLE_NAME})
        )
        return ok, attempt.steps

    def attempt(
        self, grasp: Grasp, config: LabelConfig | None = None, stats: LabelStats | None = None
    ) -> bool:
        """Try one grasp from the saved state exactly as labelling does; True if it is a label.

        The grasp must be centred on an object, come down to it touching no other object
        (the descent sweep, then the attempt's descent), and lift it in the screen (and, with
        ``config.confirm``, in the full execution). The scene is restored afterwards;
        ``last_disturbance_m`` holds how far the full execution moved the other objects (0
        when it did not run).

        Args:
            grasp: The image-space grasp.
            config: Labelling settings (defaults: ``LabelConfig()``).
            stats: Counts and timings to add this attempt to.
        """
        config = config or LabelConfig()
        stats = stats if stats is not None else LabelStats()
        clock = time.perf_counter
        self.last_disturbance_m = 0.0
        world_grasp = lift_grasp(grasp, self.depth, self.camera)
        target = self.target_of(grasp)
        if world_grasp is None:
            stats.no_depth += 1
            return False
        if target is None:
            # The label's centre must lie on the object it lifts (the paper's labels do).
            stats.off_object += 1
            return False
        start = clock()
        allowed, start_z = self.sweep(world_grasp, target)
        stats.seconds["sweep"] += clock() - start
        if not allowed:
            stats.swept_out += 1
            self.gripper.park()
            return False
        start = clock()
        stats.screened += 1
        held, steps = self.screen(world_grasp, target, start_z)
        stats.steps += steps
        self.restore()
        stats.seconds["screen"] += clock() - start
        if not held:
            return False
        stats.passed += 1
        if not config.confirm:
            return True
        start = clock()
        stats.confirmed += 1
        ok, steps = self.confirm(world_grasp, target, config.collision_free)
        stats.steps += steps
        self.last_disturbance_m = self.disturbance(target)
        self.restore()
        stats.seconds["confirm"] += clock() - start
        return ok

    def label(
        self, candidates: list[Candidate], config: LabelConfig
    ) -> tuple[list[Grasp], LabelStats]:
        """Try candidates in order until ``config.max_labels`` successes; the labels and costs."""
        stats = LabelStats()
        labels: list[Grasp] = []
        for candidate in candidates:
            if len(labels) >= config.max_labels:
                break
            stats.attempts += 1
            stats.uniform_attempts += candidate.uniform
            if self.attempt(candidate.grasp, config, stats):
                labels.append(candidate.grasp)
                stats.labels += 1
                stats.uniform_labels += candidate.uniform
        self.gripper.park()
        return labels, stats
