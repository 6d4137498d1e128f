"""Grasp planners behind one small interface, looked up by name.

A planner is built once (per worker) with no arguments and then called once per grasp:
``planner.plan(observation, rng)`` returns image-space grasps, best first. Two optional
methods let a planner use what a real robot may know (see :func:`reset_planner` and
:func:`tell_outcome`): ``reset()`` before each trial or round, and ``observe(grasp,
outcome)`` after each attempt with its :class:`Outcome`. A privileged planner (the
``oracle``, ``privileged = True``) may also define ``attach(env, seeds)``, through which
the runner hands it the simulator (:func:`attach_simulation`). Built-in names
live in ``BUILTIN_PLANNERS``; ``package.module:ClassName`` loads any importable class, and
installed packages can add names through the ``graspbench.planners`` entry-point group.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Protocol

import numpy as np

from graspbench.errors import GraspbenchError
from graspbench.grasp import Grasp

ENTRY_POINT_GROUP = "graspbench.planners"


class PlannerError(GraspbenchError, ValueError):
    """An unknown or unloadable planner; the message lists the valid names."""


@dataclass(frozen=True)
class Observation:
    """What a planner sees of one scene.

    Attributes:
        depth: Depth along the optical axis, (H, W) float32, metres.
        intrinsics: Pixel intrinsics ``width, height, fx, fy, cx, cy`` (px).
        rgb: Colour image (H, W, 3) uint8, if the protocol provides it.
        segmentation: Object index + 1 per pixel (H, W) int32, if provided (oracles only).
    """

    depth: np.ndarray
    intrinsics: dict[str, float]
    rgb: np.ndarray | None = None
    segmentation: np.ndarray | None = None


@dataclass(frozen=True)
class Outcome:
    """What a robot can measure of an executed grasp, told to ``planner.observe``.

    Attributes:
        success: The object was lifted and held.
        collision: The gripper touched something before it began to close.
        lift_height_m: How far the grasped object rose (m; about 0 when nothing was lifted).
    """

    success: bool
    collision: bool
    lift_height_m: float


class Planner(Protocol):
    """The planner interface (``reset`` and ``observe`` are optional, see the module)."""

    name: str

    def plan(self, observation: Observation, rng: np.random.Generator) -> list[Grasp]:
        """Image-space grasps for one observation, best first (at least one).

        Args:
            observation: The current depth image and intrinsics.
            rng: The only source of randomness a planner may use.
        """
        ...


def reset_planner(planner: object) -> None:
    """Call the planner's optional ``reset()``: a new trial or round begins."""
    reset = getattr(planner, "reset", None)
    if callable(reset):
        reset()


def tell_outcome(planner: object, grasp: Grasp, outcome: Outcome) -> None:
    """Call the planner's optional ``observe(grasp, outcome)`` after an attempt."""
    observe = getattr(planner, "observe", None)
    if callable(observe):
        observe(grasp, outcome)


def attach_simulation(planner: object, env, seeds: np.random.SeedSequence) -> None:
    """Hand a privileged planner the environment of the unit that begins (others: nothing).

    Only planners that declare ``privileged = True`` and define ``attach(env, seeds)`` get
    it: the simulator is what an ordinary planner must never see.

    Args:
        planner: The planner.
        env: The protocol's environment, just reset to the unit's scene.
        seeds: The unit's candidate seeds (those ``graspbench ceiling`` draws from).
    """
    attach = getattr(planner, "attach", None)
    if getattr(planner, "privileged", False) is True and callable(attach):
        attach(env, seeds)


def is_privileged(planner: object) -> bool:
    """Whether a planner uses the simulator (an oracle, not a baseline on equal terms)."""
    return getattr(planner, "privileged", False) is True


BUILTIN_PLANNERS = {
    "random": "graspbench.planners.random_planner:RandomPlanner",
    "mlgsl": "graspbench.planners.learned:MLGSLPlanner",
    "ggcnn2": "graspbench.planners.learned:GGCNN2Planner",
    "learned": "graspbench.planners.learned:LearnedPlanner",
    "oracle": "graspbench.planners.oracle:OraclePlanner",
}
"""The registry's planners by name, as ``module:Class``, imported only when asked for."""


def _builtin(name: str) -> Callable[[], Planner]:
    # Imported on demand: the learned planners pull in SciPy and torch, which a process
    # that only lists the names, or runs another planner, never needs.
    module_name, _, class_name = BUILTIN_PLANNERS[name].partition(":")
    return getattr(importlib.import_module(module_name), class_name)


def planner_names() -> list[str]:
    """Every name ``load_planner`` accepts besides ``module:Class`` paths."""
    names = set(BUILTIN_PLANNERS)
    names |= {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)}
    return sorted(names)


def planner_factory(name: str) -> Callable[[], Planner]:
    """The callable that builds a planner, resolved by name without building it.

    Accepts a registry name, an entry-point name or ``package.module:ClassName`` (importable,
    or found from the current folder).

    Raises:
        PlannerError: If the name is unknown or cannot be imported.
    """
    if name in BUILTIN_PLANNERS:
        return _builtin(name)
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        if entry.name == name:
            return _import(entry.load, name)
    if ":" in name:
        module_name, _, class_name = name.partition(":")
        # As ``python -m`` would: a module in the current folder is found too (behind the
        # installed packages, so it never shadows one).
        if os.getcwd() not in sys.path:
            sys.path.append(os.getcwd())
        return _import(lambda: getattr(importlib.import_module(module_name), class_name), name)
    raise PlannerError(
        f"unknown planner '{name}': valid planners are {', '.join(planner_names())}, "
        "or package.module:ClassName"
    )


def _import(find: Callable[[], object], name: str) -> Callable[[], Planner]:
    try:
        factory = find()
    except (ImportError, AttributeError) as exc:
        raise PlannerError(f"cannot import planner '{name}': {exc}") from None
    if not callable(factory):
        raise PlannerError(f"planner '{name}' is not a class or factory")
    return factory


def load_planner(name: str, options: dict | None = None) -> Planner:
    """Build a planner by name (see :func:`planner_factory`).

    Args:
        name: Registry name, entry-point name or ``package.module:ClassName``.
        options: Keyword arguments of the planner's constructor (e.g. ``model`` for the
            learned planners).

    Raises:
        PlannerError: If the name is unknown, or the planner cannot be imported or built.
    """
    factory = planner_factory(name)
    try:
        planner = factory(**(options or {}))
    except TypeError as exc:
        if options and "argument" in str(exc):
            raise PlannerError(
                f"planner '{name}' does not take the options {', '.join(sorted(options))}"
            ) from None
        raise PlannerError(f"planner '{name}' could not be built: TypeError: {exc}") from None
    except Exception as exc:
        raise PlannerError(
            f"planner '{name}' could not be built: {type(exc).__name__}: {exc}"
        ) from None
    if not callable(getattr(planner, "plan", None)):
        raise PlannerError(f"planner '{name}' has no plan(observation, rng) method")
    return planner
