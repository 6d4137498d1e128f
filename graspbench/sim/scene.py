"""One simulated grasping scene: the world, the gripper, the camera, the objects and noise.

``Scene`` is what the Gymnasium environment, the labeller, the ceiling, the benchmarks and
the dataset generator share: ``build`` a scene from a generator, ``observe`` it through the
depth camera, ``execute`` an image-space grasp and let the rest settle. The environment
adds only Gymnasium's interface (spaces, rewards, episode ends) on top.

Positions are world-frame metres (z up, table top at z = 0); images follow the camera's
OpenCV conventions (``graspbench.sim.camera``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspbench.grasp import Grasp, lift_grasp
from graspbench.sim.camera import FAR_M, Camera, CameraIntrinsics, DepthNoise, RenderedImage
from graspbench.sim.execution import ExecutionConfig, GraspAttempt, execute_grasp
from graspbench.sim.gripper import Gripper
from graspbench.sim.objects import ObjectSpec
from graspbench.sim.scenes import PlacedObject, build_scene
from graspbench.sim.world import DEFAULT_SETTLE_STEPS, SOLVER_RESIDUAL_M_S, RemovedObject, World

AFTER_GRASP_SETTLE_STEPS = 480
"""Budget for the remaining objects to settle after an attempt (2 s)."""


@dataclass(frozen=True)
class Execution:
    """What one executed grasp did to the scene.

    Attributes:
        attempt: The attempt record (success, object, collision, steps, ...).
        removed: Objects removed during the attempt and the settling after it (grasped,
            fallen, out of the workspace).
        blowup: A physics blow-up was detected.
    """

    attempt: GraspAttempt
    removed: list[RemovedObject]
    blowup: bool


class Scene:
    """A table with objects, a free-floating parallel-jaw gripper and a top-down depth camera.

    Args:
        specs: The objects scenes are drawn from.
        kind: ``isolated``, ``pile`` or ``packed`` (``graspbench.sim.scenes``).
        camera: The depth camera.
        noise: Depth noise applied to every observation, or None for clean depth.
        execution: Speeds and step budgets of grasp execution.
        settle_steps: Settling budget when a scene is built (steps of 1/240 s).
        object_scale: (low, high) per-object scale range, or None (see ``build_scene``).
        gui: Show the PyBullet GUI (needs a display).
        solver_residual: The physics solver's early-stopping threshold (m/s, see ``World``).
    """

    def __init__(
        self,
        specs: tuple[ObjectSpec, ...],
        kind: str,
        camera: Camera,
        noise: DepthNoise | None = None,
        execution: ExecutionConfig | None = None,
        settle_steps: int = DEFAULT_SETTLE_STEPS,
        object_scale: tuple[float, float] | None = None,
        gui: bool = False,
        solver_residual: float = SOLVER_RESIDUAL_M_S,
    ) -> None:
        self.specs = specs
        self.kind = kind
        self.camera = camera
        self.noise = noise
        self.execution = execution or ExecutionConfig()
        self.settle_steps = settle_steps
        self.object_scale = object_scale
        self._world: World | None = World(gui=gui, solver_residual=solver_residual)
        self._gripper: Gripper | None = None
        self.image: RenderedImage | None = None
        """The last rendered frame (clean depth, colour, PyBullet body segmentation)."""
        self.depth: np.ndarray | None = None
        """The last observed depth (H, W) float32 metres, noise included."""

    @classmethod
    def with_image_size(
        cls, specs: tuple[ObjectSpec, ...], kind: str, width: int, height: int, **options
    ) -> Scene:
        """A scene whose camera sees the standard view at ``width`` x ``height`` px."""
        return cls(specs, kind, Camera(CameraIntrinsics.for_view(width, height)), **options)

    @property
    def world(self) -> World:
        """The simulation; raises once the scene is closed."""
        if self._world is None:
            raise RuntimeError("the scene has been closed")
        return self._world

    @property
    def gripper(self) -> Gripper:
        """The scene's gripper; raises before the first build."""
        if self._gripper is None:
            raise RuntimeError("build() the scene before using the gripper")
        return self._gripper

    def build(
        self, rng: np.random.Generator, num_objects: int, object_name: str | None = None
    ) -> list[PlacedObject]:
        """Empty the world, add the gripper and build a scene from ``rng``; let it settle.

        Args:
            rng: Every random choice of the scene is drawn from it.
            num_objects: Objects of a pile or packed scene (isolated scenes hold one).
            object_name: Isolated scenes: which object, instead of a random one.

        Returns:
            The objects at rest, in the order they were added.
        """
        world = self.world
        world.reset()
        self._gripper = Gripper(world.p)
        return build_scene(
            world,
            self.specs,
            self.kind,
            num_objects,
            rng,
            settle_steps=self.settle_steps,
            object_name=object_name,
            scale_range=self.object_scale,
        )

    def observe(self, rng: np.random.Generator) -> np.ndarray:
        """Render the camera; the depth (H, W) float32 metres, noise drawn from ``rng``."""
        self.image = self.camera.render(self.world.p)
        depth = self.image.depth
        if self.noise is not None:
            depth = self.noise.apply(depth, rng)
        self.depth = np.clip(depth, 0.0, FAR_M).astype(np.float32)
        return self.depth

    def execute(self, grasp: Grasp) -> Execution:
        """Execute an image-space grasp on the last observation, then let the rest settle.

        The grasp is lifted into the world with the depth that was observed (noise
        included), as a real robot would; a pixel without depth fails unexecuted.
        """
        if self.image is None or self.depth is None:
            raise RuntimeError("observe() the scene before execute()")
        world = self.world
        row, col = self.camera.pixel_index(grasp.u, grasp.v)
        body = int(self.image.segmentation[row, col])
        target = body if body in world.objects else None
        already_removed = len(world.removed)
        world_grasp = lift_grasp(grasp, self.depth, self.camera)
        if world_grasp is None:
            # A real sensor's dropout: no point to aim at, so the attempt fails unexecuted.
            attempt = GraspAttempt.without_depth(world.objects[target].name if target else None)
            return Execution(attempt, [], False)
        attempt = execute_grasp(
            world,
            self.gripper,
            world_grasp,
            approach_axis=self.camera.optical_axis,
            target_body=target,
            config=self.execution,
        )
        settled = world.settle(AFTER_GRASP_SETTLE_STEPS)
        return Execution(attempt, world.removed[already_removed:], attempt.blowup or settled.blowup)

    def object_indices(self, segmentation: np.ndarray) -> np.ndarray:
        """PyBullet body ids per pixel -> scene object index + 1 (0: table or nothing)."""
        world = self.world
        lookup = np.zeros(max(segmentation.max(), max(world.objects, default=0)) + 2, int)
        for body, obj in world.objects.items():
            lookup[body + 1] = obj.index + 1
        return lookup[segmentation + 1].astype(np.int32)

    def close(self) -> None:
        """Release the physics client. Safe to call more than once."""
        if self._world is not None:
            self._world.close()
            self._world = None
        self._gripper = None
