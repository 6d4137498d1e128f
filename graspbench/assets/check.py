"""Checking that objects can serve in the benchmark.

Each object must load, come to rest in the workspace, fit the gripper, and let a sampling
oracle find a successful grasp.

The oracle samples antipodal candidates on the object's surface in its resting pose
(horizontal squeeze directions, friction cone at ``ANTIPODAL_FRICTION``) and executes
them one by one in simulation, each from the same freshly rebuilt scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import pybullet
import trimesh

from graspbench.assets.meshes import (
    RAY_OFFSET_M,
    antipodal_fraction,
    first_hits,
    load_mesh,
    min_width,
    sample_surface,
)
from graspbench.grasp import WorldGrasp
from graspbench.sim.execution import EPSILON_M, execute_grasp
from graspbench.sim.gripper import (
    FINGER_FRICTION,
    FINGER_THICKNESS_M,
    FINGER_WIDTH_M,
    MAX_OPENING_M,
    Gripper,
)
from graspbench.sim.objects import ObjectSpec
from graspbench.sim.objectsets import urdf_collision_mesh
from graspbench.sim.scenes import SceneBuildError, build_scene
from graspbench.sim.world import World, vector3

ORACLE_CANDIDATES = 24
"""Grasps the oracle executes at most per object."""
ORACLE_SAMPLES = 600
"""Surface points sampled to find antipodal candidates."""
OPENING_MARGIN_M = 0.02
"""The oracle opens up to this much wider than the contact pair (m), within the maximum."""
MIN_CLEARANCE_M = 0.005
"""Contact pairs need at least this much room (m) inside the maximum opening."""
PAD_SAMPLE_INSET_M = 0.001
"""Pad footprints are probed this far inside their edges (m)."""
PAD_CLEARANCE_TOLERANCE_M = 0.002
"""Surface this little above the fingertips (m) still lets a finger down (it slides off)."""
VERTICAL_NORMAL_TOLERANCE = 1e-6
"""Normals with less horizontal component than this offer no horizontal squeeze."""

ORACLE_CONE_SLACK_RAD = math.radians(10.0)
"""The oracle also tries pairs up to this far outside the friction cone."""
MIN_FINGERTIP_Z_M = 0.003
"""The oracle never aims the fingertips lower than this above the table (m)."""


@dataclass(frozen=True)
class CheckResult:
    """The outcome of checking one object.

    Attributes:
        name: Object name.
        extents: Axis-aligned extents in the object frame (m).
        mass: Mass (kg), as simulated.
        convex_parts: Convex parts of the collision shape.
        rests: It came to rest inside the workspace when dropped.
        fits: In some direction it is no wider than the gripper opening.
        grasp_found: The oracle lifted it.
        attempts: Oracle grasps executed.
        antipodal_fraction: See ``meshes.antipodal_fraction``.
    """

    name: str
    extents: tuple[float, float, float]
    mass: float
    convex_parts: int
    rests: bool
    fits: bool
    grasp_found: bool
    attempts: int
    antipodal_fraction: float

    @property
    def passed(self) -> bool:
        """True if the object can serve in the benchmark."""
        return self.rests and self.fits and self.grasp_found

    def failure(self) -> str:
        """Why the object cannot serve, in words ('' if it passed)."""
        if not self.rests:
            return "it never came to rest inside the workspace when dropped"
        if not self.fits:
            return "it is wider than the gripper's opening in every direction"
        if not self.grasp_found:
            if self.attempts == 0:
                return (
                    "no top-down antipodal grasp fits the opening with its margin at the pose it "
                    "rests in"
                )
            return f"none of the oracle's {self.attempts} grasps lifted it"
        return ""


def spec_mesh(spec: ObjectSpec) -> trimesh.Trimesh:
    """The object's surface as a triangle mesh in its body frame (m)."""
    if spec.shape == "box":
        return trimesh.creation.box(spec.size)
    if spec.shape == "cylinder":
        radius, height = spec.size
        return trimesh.creation.cylinder(radius, height, sections=32)
    path = cast(str, spec.path)  # mesh and URDF specs always name their file
    if spec.shape == "mesh":
        return load_mesh(path, spec.scale)
    return urdf_collision_mesh(Path(path), scale=spec.scale)


def oracle_candidates(
    mesh_world: trimesh.Trimesh, rng: np.random.Generator, count: int, friction: float
) -> list[WorldGrasp]:
    """Reachable horizontal antipodal grasps on a mesh in its world pose, in random order.

    A candidate squeezes a surface point p and a point q where the ray from p along the
    squeeze direction d leaves the object: where it first leaves (a pinch across a wall)
    or where it last leaves within the opening (the jaws closing on the outer surfaces).
    Both normals lie inside the friction cone of ``friction`` (plus ORACLE_CONE_SLACK_RAD,
    since execution decides), and both finger pads must reach the contact height from
    above without passing through the object.
    """
    cos_cone = math.cos(math.atan(friction) + ORACLE_CONE_SLACK_RAD)
    points, normals = sample_surface(mesh_world, ORACLE_SAMPLES, rng)
    squeeze = -normals.copy()
    squeeze[:, 2] = 0.0
    length = np.linalg.norm(squeeze, axis=1)
    keep = length > VERTICAL_NORMAL_TOLERANCE
    squeeze[keep] /= length[keep, None]
    keep &= np.einsum("rk,rk->r", squeeze, -normals) >= cos_cone
    points, squeeze = points[keep], squeeze[keep]
    reach = MAX_OPENING_M - MIN_CLEARANCE_M
    first = first_hits(mesh_world, points + squeeze * RAY_OFFSET_M, squeeze)
    last = first_hits(mesh_world, points + squeeze * RAY_OFFSET_M, squeeze, last_within=reach)
    points, squeeze = np.concatenate([points, points]), np.concatenate([squeeze, squeeze])
    distance, face = np.concatenate([first[0], last[0]]), np.concatenate([first[1], last[1]])
    exit_normals = mesh_world.face_normals[np.maximum(face, 0)]
    alignment = np.einsum("rk,rk->r", exit_normals, squeeze)
    ok = (face >= 0) & (distance <= reach) & (alignment >= cos_cone)
    points, squeeze, distance = points[ok], squeeze[ok], distance[ok]
    if len(points) == 0:
        return []
    centres = points + squeeze * distance[:, None] / 2
    fingertip_z = np.maximum(centres[:, 2], MIN_FINGERTIP_Z_M)
    opening = np.minimum(distance + OPENING_MARGIN_M, MAX_OPENING_M)
    gap = (opening - distance) / 2  # from each contact out to its finger's inner face
    # Every finger pad's footprint must see nothing above fingertip height on the way down.
    across = np.column_stack([-squeeze[:, 1], squeeze[:, 0], np.zeros(len(squeeze))])
    pads = [
        contact + outward * (gap + depth)[:, None] + across * side
        for outward, contact in (
            (-squeeze, points),
            (squeeze, points + squeeze * distance[:, None]),
        )
        for depth in (PAD_SAMPLE_INSET_M, FINGER_THICKNESS_M - PAD_SAMPLE_INSET_M)
        for side in (-FINGER_WIDTH_M / 2, 0.0, FINGER_WIDTH_M / 2)
    ]
    pad_points = np.concatenate(pads)
    above = mesh_world.bounds[1][2] + FINGER_THICKNESS_M
    origins = np.column_stack([pad_points[:, :2], np.full(len(pad_points), above)])
    down = np.tile([0.0, 0.0, -1.0], (len(pad_points), 1))
    drop, _ = first_hits(mesh_world, origins, down)
    surface_z = (above - drop).reshape(-1, len(points))
    reachable = np.flatnonzero((surface_z <= fingertip_z + PAD_CLEARANCE_TOLERANCE_M).all(axis=0))
    grasps = []
    for i in rng.permutation(reachable)[:count]:
        d = squeeze[i]
        grasps.append(
            WorldGrasp(
                position=np.array([centres[i, 0], centres[i, 1], fingertip_z[i] + EPSILON_M]),
                yaw=math.atan2(d[1], d[0]),
                opening=float(opening[i]),
            )
        )
    return grasps


def _mesh_in_pose(mesh: trimesh.Trimesh, position, orientation) -> trimesh.Trimesh:
    rotation = np.asarray(pybullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = rotation, position
    return mesh.copy().apply_transform(transform)


def check_object(spec: ObjectSpec, seed: int = 0) -> CheckResult:
    """Drop one object, then try the oracle's grasps until one lifts it.

    Args:
        spec: The object (already validated by ``objectsets.object_set``).
        seed: Seeds the drop pose and the candidate sampling.
    """
    mesh = spec_mesh(spec)
    extents = vector3(spec.extents or mesh.extents)
    fraction = spec.antipodal_fraction
    if fraction is None:
        fraction = antipodal_fraction(mesh, np.random.default_rng(seed))
    fits = (spec.narrowest() or min_width(mesh)) <= MAX_OPENING_M
    world = World()
    try:
        rests, mass, pose, _ = _drop(world, spec, seed)
        found, attempts = False, 0
        if rests and fits:
            world_mesh = _mesh_in_pose(mesh, *pose)
            candidates = oracle_candidates(
                world_mesh,
                np.random.default_rng(seed),
                ORACLE_CANDIDATES,
                friction=spec.friction * FINGER_FRICTION,
            )
            for grasp in candidates:
                attempts += 1
                gripper = _drop(world, spec, seed)[3]
                body = next(iter(world.objects))
                if execute_grasp(world, gripper, grasp, target_body=body).success:
                    found = True
                    break
    finally:
        world.close()
    return CheckResult(
        name=spec.name,
        extents=extents,
        mass=mass,
        convex_parts=spec.convex_parts,
        rests=rests,
        fits=fits,
        grasp_found=found,
        attempts=attempts,
        antipodal_fraction=fraction,
    )


def _drop(world: World, spec: ObjectSpec, seed: int):
    """Rebuild the isolated scene of ``spec`` from ``seed``.

    Returns:
        Whether it came to rest, its mass (kg), its pose, and the world's gripper.
    """
    world.reset()
    gripper = Gripper(world.p)
    try:
        placed = build_scene(world, (spec,), "isolated", 1, np.random.default_rng(seed))
    except SceneBuildError:
        return False, float("nan"), None, gripper
    body = next(iter(world.objects))
    mass = float(world.p.getDynamicsInfo(body, -1)[0])
    return True, mass, (placed[0].position, placed[0].orientation), gripper
