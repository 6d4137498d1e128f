"""Scene builders: isolated objects, VGN-style piles and packed scenes, drawn from one RNG.

All positions are world-frame metres; the table top is z = 0 and the workspace is centred
on the origin. A scene is a pure function of (object specs, kind, count, generator state),
so rebuilding it from the same seed gives the same bodies at the same poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet

from graspbench.errors import GraspbenchError
from graspbench.sim.objects import ObjectSpec, find_object, load_object
from graspbench.sim.world import DEFAULT_SETTLE_STEPS, World, vector3

SCENE_KINDS = ("isolated", "pile", "packed")
MAX_SCENE_OBJECTS = 64
"""Most objects a scene may hold (the segmentation observation's label range)."""


class SceneBuildError(GraspbenchError, RuntimeError):
    """A scene could not be built (an object never came to rest in the workspace)."""


ISOLATED_RANGE_M = 0.05
"""An isolated object's drop point is uniform in +-this around the centre (m)."""
ISOLATED_TRIES = 10
"""Redraws allowed when an isolated object rolls out of the workspace while settling."""
DROP_MARGIN_M = 0.005
"""Gap between a dropped object's lowest point and what it falls onto (m)."""
PILE_BOX_INNER_M = 0.16
"""Inner side of the temporary box a pile of up to PILE_BASE_OBJECTS is dropped into (m)."""
PILE_BASE_OBJECTS = 5
PILE_BOX_GROWTH_M = 0.016
"""The box grows by this much per object beyond PILE_BASE_OBJECTS (m), up to
PILE_BOX_MAX_INNER_M, so that a larger pile keeps most of its objects in the workspace when
the box is lifted (docs/benchmark.md, "Pile box")."""
PILE_BOX_MAX_INNER_M = 0.24
PILE_DROP_INSET_M = 0.03
"""Drop points are uniform in a square this much smaller than the box on each side (m):
+-0.05 m in the 0.16 m box, as in VGN."""
PILE_BOX_WALL_HEIGHT_M = 0.12
PILE_BOX_WALL_THICKNESS_M = 0.01
PILE_DROP_GAP_M = 0.02
"""Each pile object is dropped this far above the pile so far (m)."""
PILE_STEPS_PER_OBJECT = 240
"""Settling budget after each dropped object (steps)."""
PACKED_RANGE_M = 0.1
"""Packed objects stand upright, uniform in +-this around the centre (m)."""
PACKED_TRIES_PER_OBJECT = 12
"""Placement draws per requested object before a packed scene settles for fewer."""
PACKED_LIFT_M = 0.002
"""Packed objects are placed this far above the table (m)."""
SPAWN_HEIGHT_M = 1.0
"""Objects are first created this high, clear of everything, to measure their bounding box."""
PILE_WALL_CLEARANCE_M = 0.003
"""Gap kept between a dropped pile object's bounding box and the box walls (m)."""


@dataclass(frozen=True)
class PlacedObject:
    """An object at rest in a built scene.

    Attributes:
        name: Object name.
        index: The object's index in its scene (order of addition, stable through an
            episode; the segmentation observation labels it index + 1).
        position: Centre-of-mass position, world frame (m).
        orientation: Quaternion (x, y, z, w), world frame.
    """

    name: str
    index: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]


def random_quaternion(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A uniformly distributed rotation (x, y, z, w)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x, y, z, w = (float(v) for v in q)
    return x, y, z, w


def quaternion(values) -> tuple[float, float, float, float]:
    """A quaternion (x, y, z, w) as a tuple of Python floats."""
    x, y, z, w = (float(v) for v in values)
    return x, y, z, w


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Rotation (x, y, z, w) about world +z by ``yaw`` (rad)."""
    return quaternion(pybullet.getQuaternionFromEuler((0.0, 0.0, yaw)))


def _drop(world: World, spec: ObjectSpec, xy, orientation, floor_z: float) -> int:
    """Load ``spec`` with its lowest point DROP_MARGIN_M above ``floor_z`` and register it."""
    body = _place_above(world, spec, xy, orientation, floor_z + DROP_MARGIN_M)
    world.add_object(body, spec.name)
    return body


def _place_above(world: World, spec: ObjectSpec, xy, orientation, bottom_z: float) -> int:
    """Load ``spec`` at ``xy`` with the bottom of its bounding box at ``bottom_z`` (m)."""
    p = world.p
    body = load_object(p, spec, (xy[0], xy[1], SPAWN_HEIGHT_M), orientation)
    position, _ = p.getBasePositionAndOrientation(body)
    z = bottom_z + position[2] - p.getAABB(body)[0][2]
    p.resetBasePositionAndOrientation(body, (xy[0], xy[1], z), orientation)
    return body


def _isolated(
    world: World, specs, rng, settle_steps: int, object_name: str | None, scale_range
) -> None:
    spec = _choose(specs, rng, 1, scale_range, object_name)[0]
    for _ in range(ISOLATED_TRIES):
        xy = rng.uniform(-ISOLATED_RANGE_M, ISOLATED_RANGE_M, size=2)
        body = _drop(world, spec, xy, random_quaternion(rng), floor_z=0.0)
        at_rest = world.settle(settle_steps).at_rest
        if body in world.objects and at_rest:
            return
        if body in world.objects:
            world.remove_object(body, "unsettled")
    raise SceneBuildError(f"object '{spec.name}' never came to rest in the workspace")


def pile_box_inner(count: int) -> float:
    """Inner side of the pile box for ``count`` objects (m)."""
    extra = max(0, count - PILE_BASE_OBJECTS) * PILE_BOX_GROWTH_M
    return min(PILE_BOX_INNER_M + extra, PILE_BOX_MAX_INNER_M)


def _pile_box(world: World, inner: float) -> list[int]:
    p = world.p
    half_inner = inner / 2
    t = PILE_BOX_WALL_THICKNESS_M
    h = PILE_BOX_WALL_HEIGHT_M
    walls = []
    for axis in (0, 1):
        for sign in (-1.0, 1.0):
            half = [half_inner + t, half_inner + t, h / 2]
            half[axis] = t / 2
            centre = [0.0, 0.0, h / 2]
            centre[axis] = sign * (half_inner + t / 2)
            shape = p.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            walls.append(p.createMultiBody(0.0, shape, -1, centre))
    return walls


def _pile(world: World, specs, rng, count: int, scale_range) -> None:
    inner = pile_box_inner(count)
    walls = _pile_box(world, inner)
    p = world.p
    for spec in _choose(specs, rng, count, scale_range):
        orientation = random_quaternion(rng)
        floor = world.highest_point() + PILE_DROP_GAP_M if world.objects else 0.0
        body = _place_above(world, spec, (0.0, 0.0), orientation, floor + DROP_MARGIN_M)
        low, high = p.getAABB(body)
        position, _ = p.getBasePositionAndOrientation(body)
        # Keep the whole bounding box inside the walls, so nothing starts inside one.
        half = max(max(high[i] - position[i], position[i] - low[i]) for i in (0, 1))
        reach = min(inner / 2 - PILE_DROP_INSET_M, inner / 2 - half - PILE_WALL_CLEARANCE_M)
        x, y = rng.uniform(-max(reach, 0.0), max(reach, 0.0), size=2)
        p.resetBasePositionAndOrientation(body, (x, y, position[2]), orientation)
        world.add_object(body, spec.name)
        world.settle(PILE_STEPS_PER_OBJECT)
    for wall in walls:
        world.p.removeBody(wall)


def _packed(world: World, specs, rng, count: int, scale_range) -> None:
    p = world.p
    placed = 0
    for _ in range(count * PACKED_TRIES_PER_OBJECT):
        if placed == count:
            break
        spec = _choose(specs, rng, 1, scale_range)[0]
        xy = rng.uniform(-PACKED_RANGE_M, PACKED_RANGE_M, size=2)
        orientation = yaw_quaternion(rng.uniform(-np.pi, np.pi))
        body = _place_above(world, spec, xy, orientation, PACKED_LIFT_M)
        if any(p.getClosestPoints(body, other, 0.0) for other in world.objects):
            p.removeBody(body)
            continue
        world.add_object(body, spec.name)
        placed += 1


def _choose(
    specs, rng, count: int, scale_range: tuple[float, float] | None, name: str | None = None
) -> list[ObjectSpec]:
    if name is not None:
        chosen = [find_object(specs, name)] * count
    else:
        indices = rng.choice(len(specs), size=count, replace=count > len(specs))
        chosen = [specs[int(i)] for i in indices]
    if scale_range is None:
        return chosen
    # Drawn only when asked for, so that scenes without scaling keep their random stream.
    factors = rng.uniform(scale_range[0], scale_range[1], size=count)
    return [spec.scaled(float(f)) for spec, f in zip(chosen, factors, strict=True)]


def build_scene(
    world: World,
    specs: tuple[ObjectSpec, ...],
    kind: str,
    num_objects: int,
    rng: np.random.Generator,
    settle_steps: int = DEFAULT_SETTLE_STEPS,
    object_name: str | None = None,
    scale_range: tuple[float, float] | None = None,
) -> list[PlacedObject]:
    """Populate an empty world with a scene and let it settle.

    Args:
        world: A freshly reset world.
        specs: Objects to draw from.
        kind: ``"isolated"`` (one object at a random pose), ``"pile"`` (objects dropped
            into a box that is then removed) or ``"packed"`` (objects standing upright,
            not touching).
        num_objects: Objects wanted (isolated: ignored, always one). A packed scene may hold
            fewer when there is no free room; objects may also roll out while settling.
        rng: The generator every random choice is drawn from.
        settle_steps: Final settling budget (steps).
        object_name: Isolated scenes only: which object, instead of a random one.
        scale_range: Each object is scaled by a factor uniform in this (low, high) range,
            relative to its set's scale, its mass unchanged (VGN's per-object scaling);
            None: no scaling, and no draw.

    Returns:
        The objects left in the workspace, at rest, in the order they were added.
    """
    if kind not in SCENE_KINDS:
        raise ValueError(f"unknown scene kind '{kind}': valid kinds are {', '.join(SCENE_KINDS)}")
    if kind == "isolated":
        _isolated(world, specs, rng, settle_steps, object_name, scale_range)
    else:
        if kind == "pile":
            _pile(world, specs, rng, num_objects, scale_range)
        else:
            _packed(world, specs, rng, num_objects, scale_range)
        world.settle(settle_steps)
    return scene_contents(world)


def scene_contents(world: World) -> list[PlacedObject]:
    """The poses of the world's objects, in the order they were added."""
    poses = world.object_poses()
    return [
        PlacedObject(
            name=obj.name,
            index=obj.index,
            position=vector3(poses[obj.body_id][0]),
            orientation=quaternion(poses[obj.body_id][1]),
        )
        for obj in sorted(world.objects.values(), key=lambda o: o.index)
    ]
