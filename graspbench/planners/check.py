"""``check_planner``: does a planner keep the contract a protocol run relies on?

In the spirit of Gymnasium's ``check_env``: a planner must return at least one
:class:`~graspbench.grasp.Grasp`, every grasp inside the image, draw its randomness only
from the generator it is given (so that a trial replays from its seed), return the same
grasps for the same seed, and leave the observation as it found it.
"""

from __future__ import annotations

import math
import random
import sys

import numpy as np

from graspbench.grasp import Grasp
from graspbench.planners import Observation, Planner, PlannerError
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX, CameraIntrinsics

CHECK_SEED = 12345
"""Seed of the generator the checked calls receive."""
TABLE_DEPTH_M = 0.5
"""Depth of the table top in the synthetic observation (the default camera height, m)."""
BLOCK_HEIGHT_M = 0.04
"""Height of the block on the table in the synthetic observation (m)."""


def synthetic_observation(image_size: int = DEFAULT_IMAGE_SIZE_PX) -> Observation:
    """A table seen from above with one block in the middle: a scene without physics.

    Args:
        image_size: Square image side (px), with the default camera's intrinsics.
    """
    intrinsics = CameraIntrinsics.for_view(image_size)
    depth = np.full((image_size, image_size), TABLE_DEPTH_M, dtype=np.float32)
    quarter = image_size // 4
    depth[quarter + quarter // 2 : 3 * quarter - quarter // 2, quarter : 3 * quarter] -= (
        BLOCK_HEIGHT_M
    )
    return Observation(depth=depth, intrinsics=intrinsics.as_dict())


def _global_states() -> tuple:
    # Read, never used: a change shows the planner drew from the legacy global generator.
    states: list = [repr(np.random.get_state()), random.getstate()]  # noqa: NPY002
    torch = sys.modules.get("torch")
    if torch is not None:
        states.append(torch.random.get_rng_state().numpy().tobytes())
    return tuple(states)


def _call(planner: Planner, observation: Observation, name: str) -> list[Grasp]:
    try:
        return list(planner.plan(observation, np.random.default_rng(CHECK_SEED)))
    except Exception as exc:
        raise PlannerError(
            f"planner '{name}' failed on a test observation: {type(exc).__name__}: {exc}"
        ) from None


def check_planner(
    planner: Planner, observation: Observation | None = None, name: str | None = None
) -> None:
    """Check that ``planner`` keeps the planner contract; raise if it does not.

    Args:
        planner: A built planner (anything with ``plan(observation, rng)``).
        observation: What to plan on (default: :func:`synthetic_observation`).
        name: The planner's name in messages (default: its ``name`` attribute or class).

    Raises:
        PlannerError: Naming the first broken rule: no grasp or not a ``Grasp``; a grasp
            outside the image; randomness drawn from NumPy's, Python's or PyTorch's global
            generator; other grasps for the same seed; the observation modified.
    """
    name = name or getattr(planner, "name", None) or type(planner).__name__
    observation = observation or synthetic_observation()
    height, width = observation.depth.shape
    depth_before = observation.depth.copy()
    global_before = _global_states()
    first = _call(planner, observation, name)
    if _global_states() != global_before:
        raise PlannerError(
            f"planner '{name}' draws from a global random generator (numpy.random, random or "
            "torch); use only the rng argument, so that trials replay from their seeds"
        )
    if not np.array_equal(observation.depth, depth_before, equal_nan=True):
        raise PlannerError(f"planner '{name}' modified the observation's depth image")
    if not first:
        raise PlannerError(f"planner '{name}' returned no grasp")
    for grasp in first:
        if not isinstance(grasp, Grasp):
            raise PlannerError(f"planner '{name}' returned a {type(grasp).__name__}, not a Grasp")
        inside = 0 <= grasp.u <= width - 1 and 0 <= grasp.v <= height - 1
        if not (inside and math.isfinite(grasp.u) and math.isfinite(grasp.v)):
            raise PlannerError(
                f"planner '{name}' returned a grasp outside the {width} x {height} px image: "
                f"u {grasp.u}, v {grasp.v}"
            )
    if _call(planner, observation, name) != first:
        raise PlannerError(
            f"planner '{name}' returned other grasps for the same seed: it must be "
            "deterministic given the rng it is passed"
        )
