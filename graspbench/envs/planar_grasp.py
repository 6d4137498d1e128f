"""``graspbench/PlanarGrasp-v0``: one step is one top-down grasp planned in a depth image.

Observations come from a top-down pinhole depth camera (metres along the optical axis);
actions are the paper's image-space grasps (u, v, phi, w) in pixels and radians.
"""

from __future__ import annotations

from typing import Any, cast

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from graspbench.grasp import MAX_WIDTH_PX, Grasp
from graspbench.sim.camera import (
    DEFAULT_IMAGE_SIZE_PX,
    FAR_M,
    Camera,
    DepthNoise,
    RenderedImage,
)
from graspbench.sim.execution import ExecutionConfig, GraspAttempt
from graspbench.sim.gripper import Gripper
from graspbench.sim.objectsets import object_set
from graspbench.sim.scene import Scene
from graspbench.sim.scenes import MAX_SCENE_OBJECTS, SCENE_KINDS, scene_contents
from graspbench.sim.world import DEFAULT_SETTLE_STEPS, SOLVER_RESIDUAL_M_S, World

OBSERVATION_KEYS = ("depth", "rgb", "segmentation")
DEFAULT_MAX_CONSECUTIVE_FAILURES = 5
"""The paper's clutter-removal rule: a round ends after 5 failed grasps in a row."""
RENDER_FPS = 2
"""Playback rate for recorded episodes: one grasp attempt per frame."""
SUCCESS_BGR = (40, 200, 40)
FAILURE_BGR = (40, 40, 220)


class PlanarGraspEnv(gym.Env):
    """A table with objects, a free-floating parallel-jaw gripper and a top-down depth camera.

    ## Description

    One step is one planar grasp attempt, the paper's setting: the agent sees a top-down
    depth image and names a grasp in the image; the gripper descends along the optical axis
    to 1 cm past the depth at the grasp centre, closes, lifts 15 cm and holds. A grasped
    object is removed, so a clutter episode is the paper's clutter removal. The simulation
    itself (world, gripper, camera, objects, noise) is ``self.scene``, a
    ``graspbench.sim.scene.Scene``; the environment adds Gymnasium's interface to it.

    ## Action Space

    ``Box(4,)`` float32 over (u, v, phi, w): the grasp centre's column and row (px, inside
    the image), the closing axis's angle (rad in [-pi/2, pi/2], anticlockwise in the image,
    which is anticlockwise about world +z) and the opening width (px in [0, 150]). Actions
    outside the box are clipped to it.

    ## Observation Space

    ``Dict`` with ``observation_keys``: ``depth`` ``Box(0, 1, (H, W), float32)``, metres
    along the optical axis (0 where a pixel has no reading); ``rgb`` ``(H, W, 3)`` uint8;
    ``segmentation`` ``(H, W)`` int32, 0 for the background and i + 1 for the i-th object
    added to the scene.

    ## Rewards

    1.0 when an object rose at least 10 cm and is held between both fingers, else 0.0.

    ## Starting State

    ``reset(seed=...)`` builds the scene from that seed alone: one object at a random pose
    (``isolated``), objects dropped into a box that is then removed (``pile``) or standing
    upright, not touching (``packed``); ``options={"object": name}`` picks an isolated
    scene's object.

    ## Episode End

    Terminated when no object is left in the workspace; truncated after
    ``max_consecutive_failures`` failed attempts in a row.

    ## Arguments

    Args:
        objects: An object set: ``household``, ``adversarial``, ``train``, ``primitives``,
            or a folder of .obj/.stl/.urdf files (see ``graspbench.sim.objectsets``).
        scene: ``"isolated"``, ``"pile"`` or ``"packed"``.
        num_objects: Objects per scene (isolated scenes always hold one).
        image_size: Square side, or (height, width), of the camera image (px).
        noise: Depth noise: False for clean depth, True for ``DepthNoise()``, or a
            ``DepthNoise``.
        max_consecutive_failures: The episode is truncated after this many failed attempts
            in a row.
        render_mode: None or ``"rgb_array"``.
        observation_keys: Which of ``"depth"``, ``"rgb"`` and ``"segmentation"`` to observe.
        gui: Show the PyBullet GUI (needs a display).
        execution: Speeds and step budgets of grasp execution.
        settle_steps: Settling budget when a scene is built (steps of 1/240 s).
        object_scale: (low, high): each object of a scene is scaled by a factor uniform
            in this range, relative to its set's scale, its mass unchanged (VGN's
            per-object scaling); None: no scaling.
        solver_residual: The physics solver's early-stopping threshold (m/s; see
            ``graspbench.sim.world.World``).

    ## Info

    ``intrinsics`` (fx, fy, cx, cy, width, height in px), ``camera_pose`` (4x4
    camera-to-world, OpenCV axes), ``objects`` (the scene's objects and poses),
    ``removed`` (objects removed during this call, and why); after a step also the
    attempt record of ``graspbench.sim.execution.GraspAttempt`` and ``blowup``.

    ## Version History

    - v0: the first version (``graspbench/PlanarGrasp-v0``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(
        self,
        objects: str = "household",
        scene: str = "isolated",
        num_objects: int = 1,
        image_size: int | tuple[int, int] = DEFAULT_IMAGE_SIZE_PX,
        noise: bool | DepthNoise = False,
        max_consecutive_failures: int = DEFAULT_MAX_CONSECUTIVE_FAILURES,
        render_mode: str | None = None,
        observation_keys: tuple[str, ...] = ("depth",),
        gui: bool = False,
        execution: ExecutionConfig | None = None,
        settle_steps: int = DEFAULT_SETTLE_STEPS,
        object_scale: tuple[float, float] | None = None,
        solver_residual: float = SOLVER_RESIDUAL_M_S,
    ) -> None:
        if scene not in SCENE_KINDS:
            raise ValueError(f"unknown scene '{scene}': valid scenes are {', '.join(SCENE_KINDS)}")
        if not 1 <= num_objects <= MAX_SCENE_OBJECTS:
            raise ValueError(f"num_objects must be in [1, {MAX_SCENE_OBJECTS}], got {num_objects}")
        if max_consecutive_failures < 1:
            raise ValueError("max_consecutive_failures must be at least 1")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode '{render_mode}': use None or 'rgb_array'")
        unknown = set(observation_keys) - set(OBSERVATION_KEYS)
        if unknown or not observation_keys:
            raise ValueError(
                f"observation_keys must be a non-empty subset of {OBSERVATION_KEYS}, "
                f"got {observation_keys}"
            )
        self.num_objects = 1 if scene == "isolated" else num_objects
        height, width = cast(
            tuple[int, int], (image_size, image_size) if np.isscalar(image_size) else image_size
        )
        if object_scale is not None and not 0 < object_scale[0] <= object_scale[1]:
            raise ValueError(f"object_scale must be (low, high), 0 < low <= high: {object_scale}")
        self.scene = Scene.with_image_size(
            object_set(objects),
            scene,
            int(width),
            int(height),
            noise=DepthNoise() if noise is True else (noise or None),
            execution=execution,
            settle_steps=settle_steps,
            object_scale=object_scale,
            gui=gui,
            solver_residual=solver_residual,
        )
        self.max_consecutive_failures = max_consecutive_failures
        self.render_mode = render_mode
        self.observation_keys = tuple(observation_keys)

        h, w = self.camera.intrinsics.height, self.camera.intrinsics.width
        all_spaces: dict[str, spaces.Space] = {
            "depth": spaces.Box(0.0, FAR_M, shape=(h, w), dtype=np.float32),
            "rgb": spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8),
            "segmentation": spaces.Box(0, MAX_SCENE_OBJECTS, shape=(h, w), dtype=np.int32),
        }
        self.observation_space = spaces.Dict({k: all_spaces[k] for k in self.observation_keys})
        self.action_space: spaces.Box = spaces.Box(
            low=np.array([0.0, 0.0, -np.pi / 2, 0.0], dtype=np.float32),
            high=np.array([w - 1, h - 1, np.pi / 2, MAX_WIDTH_PX], dtype=np.float32),
            dtype=np.float32,
        )

        self._last_grasp: Grasp | None = None
        self._last_success = False
        self._consecutive_failures = 0
        self._closed = False

    @property
    def camera(self) -> Camera:
        """The scene's depth camera."""
        return self.scene.camera

    @property
    def specs(self) -> tuple:
        """The objects scenes are drawn from."""
        return self.scene.specs

    @property
    def world(self) -> World:
        """The simulation; raises once the environment is closed."""
        if self._closed:
            raise RuntimeError("the environment has been closed")
        return self.scene.world

    @property
    def gripper(self) -> Gripper:
        """The episode's gripper; raises before the first reset."""
        try:
            return self.scene.gripper
        except RuntimeError:
            raise RuntimeError("call reset() before using the gripper") from None

    @property
    def depth(self) -> np.ndarray:
        """The depth image of the last observation (metres, noise included)."""
        if self.scene.depth is None:
            raise RuntimeError("call reset() first")
        return self.scene.depth

    @property
    def segmentation(self) -> np.ndarray:
        """Object index + 1 per pixel of the last observation (0: table or nothing)."""
        if self.scene.image is None:
            raise RuntimeError("call reset() first")
        return self.scene.object_indices(self.scene.image.segmentation)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Build a new scene from the episode's generator and observe it.

        Args:
            seed: Seeds the episode generator; the scene is a function of it alone.
            options: ``{"object": name}`` picks the object of an isolated scene;
                ``{"num_objects": n}`` overrides the object count of a pile or packed scene
                for this episode.
        """
        super().reset(seed=seed)
        options = options or {}
        num_objects = int(options.get("num_objects", self.num_objects))
        if self.scene.kind != "isolated" and not 1 <= num_objects <= MAX_SCENE_OBJECTS:
            raise ValueError(f"num_objects must be in [1, {MAX_SCENE_OBJECTS}], got {num_objects}")
        self.scene.build(self.np_random, num_objects, object_name=options.get("object"))
        self._last_grasp = None
        self._consecutive_failures = 0
        observation = self._observe()
        info = self._info(removed=list(self.world.removed))
        return observation, info

    def step(self, action) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Execute one grasp (u, v, phi, w); actions outside the space are clipped to it."""
        if self.scene.depth is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (4,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 4 finite numbers (u, v, phi, w), got {action}")
        u, v, phi, width = np.clip(action, self.action_space.low, self.action_space.high)
        grasp = Grasp(float(u), float(v), float(phi), float(width))
        attempt, removed, blowup = self.execute(grasp)

        self._last_grasp, self._last_success = grasp, attempt.success
        self._consecutive_failures = 0 if attempt.success else self._consecutive_failures + 1
        terminated = not self.world.objects
        truncated = (not terminated) and (
            self._consecutive_failures >= self.max_consecutive_failures
        )
        observation = self._observe()
        info = self._info(removed=removed)
        info.update(attempt.as_dict())
        info["blowup"] = blowup
        info["consecutive_failures"] = self._consecutive_failures
        return observation, float(attempt.success), terminated, truncated, info

    def execute(self, grasp: Grasp) -> tuple[GraspAttempt, list, bool]:
        """Execute an image-space grasp on the current scene and let the rest settle.

        The grasp is lifted into the world with the depth the agent observed (noise
        included), as a real robot would (``Scene.execute``).

        Returns:
            The attempt record, the objects removed (grasped, fallen, out of the workspace),
            and whether a physics blow-up was detected.
        """
        if self.scene.depth is None:
            raise RuntimeError("call reset() before execute()")
        done = self.scene.execute(grasp)
        return done.attempt, done.removed, done.blowup

    def _observe(self) -> dict[str, np.ndarray]:
        depth = self.scene.observe(self.np_random)
        observation = {"depth": depth}
        image = cast(RenderedImage, self.scene.image)
        if "rgb" in self.observation_keys:
            observation["rgb"] = image.rgb.copy()
        if "segmentation" in self.observation_keys:
            observation["segmentation"] = self.scene.object_indices(image.segmentation)
        return {key: observation[key] for key in self.observation_keys}

    def _info(self, removed: list) -> dict[str, Any]:
        return {
            "intrinsics": self.camera.intrinsics.as_dict(),
            "camera_pose": self.camera.pose.copy(),
            "objects": [vars(obj) for obj in scene_contents(self.world)],
            "removed": [vars(record) for record in removed],
        }

    def render(self) -> np.ndarray | None:
        """The camera's colour image with the last attempted grasp drawn on it."""
        if self.render_mode != "rgb_array":
            return None
        if self.scene.image is None:
            raise RuntimeError("call reset() before render()")
        bgr = cv2.cvtColor(self.scene.image.rgb, cv2.COLOR_RGB2BGR)
        if self._last_grasp is not None:
            corners = np.round(self._last_grasp.rectangle()).astype(np.int32)
            colour = SUCCESS_BGR if self._last_success else FAILURE_BGR
            cv2.polylines(bgr, [corners], isClosed=True, color=colour, thickness=1)
            cv2.circle(bgr, self._last_grasp.pixel, 1, colour, -1)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        """Release the physics client. Safe to call more than once."""
        self.scene.close()
        self._closed = True
