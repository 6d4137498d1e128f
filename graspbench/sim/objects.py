"""Graspable objects: specifications, loading into PyBullet, and named object sets.

Sizes are in metres, masses in kilograms, positions in the world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import pybullet
from pybullet_utils.bullet_client import BulletClient

from graspbench.errors import GraspbenchError

DEFAULT_DENSITY_KG_M3 = 500.0
"""Density for primitives without an explicit mass: light wood or packed cardboard."""
DEFAULT_FRICTION = 0.6
"""Lateral friction of objects that state none (plastic or cardboard on rubber pads)."""
SPINNING_FRICTION = 0.001
"""Torsional friction of every object: small, so a one-contact-patch grasp can still pivot."""
ROLLING_FRICTION = 0.001
"""Rolling resistance. At 1e-4 a dropped 12 cm rod rolled off the 0.3 m workspace in 10 of 20
seeded drops; at 1e-3 it rolls at most 5 cm, like a dowel on a wooden table."""


class ObjectLoadError(GraspbenchError, RuntimeError):
    """An object's files could not be loaded; the message names the file and why."""


@dataclass(frozen=True)
class ObjectSpec:
    """How to build one object.

    Attributes:
        name: Unique name within its set.
        shape: ``"box"``, ``"cylinder"``, ``"mesh"`` or ``"urdf"``.
        size: ``box``: full extents (x, y, z); ``cylinder``: (radius, height); metres.
            Unused for ``mesh`` and ``urdf``.
        mass: Mass (kg); None derives it from the volume at DEFAULT_DENSITY_KG_M3
            (primitives only; a URDF keeps its own mass).
        friction: Lateral (Coulomb) friction coefficient against the fingers and table.
        path: Visual mesh (``mesh``) or URDF file (``urdf``).
        collision_path: Collision mesh for ``mesh``, e.g. a convex decomposition whose
            parts are separate ``o`` groups; defaults to ``path``.
        scale: Uniform scale applied to ``mesh`` and ``urdf`` files.
        rgba: Colour for primitives and meshes.
        extents: Axis-aligned extents of the object in its own frame (m), if known.
        min_width: Its narrowest width over all directions (m), if known.
        convex_parts: Convex parts of its collision shape.
        antipodal_fraction: Share of its surface points with an antipodal partner at
            friction 0.5 within the gripper's opening (see ``meshes.antipodal_fraction``).
        source: Where it comes from (generator recipe and seed, or a pybullet_data path).
        licence: Licence of its geometry.
    """

    name: str
    shape: str
    size: tuple[float, ...] = ()
    mass: float | None = None
    friction: float = DEFAULT_FRICTION
    path: str | None = None
    collision_path: str | None = None
    scale: float = 1.0
    rgba: tuple[float, float, float, float] = (0.2, 0.45, 0.8, 1.0)
    extents: tuple[float, float, float] | None = None
    min_width: float | None = None
    convex_parts: int = 1
    antipodal_fraction: float | None = None
    source: str = "graspbench"
    licence: str = "MIT"

    def volume(self) -> float:
        """Volume of a primitive (m^3)."""
        if self.shape == "box":
            x, y, z = self.size
            return x * y * z
        if self.shape == "cylinder":
            radius, height = self.size
            return math.pi * radius**2 * height
        raise ValueError(f"object '{self.name}': no analytic volume for shape '{self.shape}'")

    def narrowest(self) -> float | None:
        """Narrowest width (m) over all directions, if known: what the gripper must span."""
        if self.min_width is not None:
            return self.min_width
        if self.shape == "box":
            return min(self.size)
        if self.shape == "cylinder":
            radius, height = self.size
            return min(2 * radius, height)
        return min(self.extents) if self.extents else None

    def scaled(self, factor: float) -> ObjectSpec:
        """The same object scaled uniformly by ``factor``, its mass unchanged.

        The mass is kept, as PyBullet's ``globalScaling`` keeps a URDF's: VGN's scenes scale
        their objects that way. Primitives scale their sizes; files their ``scale``.
        """
        if factor == 1.0:
            return self
        return replace(
            self,
            size=tuple(s * factor for s in self.size),
            mass=self.resolved_mass() if self.shape in ("box", "cylinder") else self.mass,
            scale=self.scale * factor if self.shape in ("mesh", "urdf") else self.scale,
            extents=vector_scaled(self.extents, factor),
            min_width=None if self.min_width is None else self.min_width * factor,
        )

    def resolved_mass(self) -> float:
        """Mass (kg): the given one, or the volume times DEFAULT_DENSITY_KG_M3."""
        return self.mass if self.mass is not None else self.volume() * DEFAULT_DENSITY_KG_M3


def vector_scaled(
    vector: tuple[float, float, float] | None, factor: float
) -> tuple[float, float, float] | None:
    """A 3-vector times ``factor`` (None stays None)."""
    if vector is None:
        return None
    x, y, z = vector
    return x * factor, y * factor, z * factor


def _shape_kwargs(spec: ObjectSpec) -> tuple[dict, dict]:
    if spec.shape == "box":
        half = [s / 2 for s in spec.size]
        return (
            {"shapeType": pybullet.GEOM_BOX, "halfExtents": half},
            {"shapeType": pybullet.GEOM_BOX, "halfExtents": half},
        )
    if spec.shape == "cylinder":
        radius, height = spec.size
        return (
            {"shapeType": pybullet.GEOM_CYLINDER, "radius": radius, "height": height},
            {"shapeType": pybullet.GEOM_CYLINDER, "radius": radius, "length": height},
        )
    scale = [spec.scale] * 3
    collision = spec.collision_path or spec.path
    return (
        {"shapeType": pybullet.GEOM_MESH, "fileName": str(collision), "meshScale": scale},
        {"shapeType": pybullet.GEOM_MESH, "fileName": str(spec.path), "meshScale": scale},
    )


def load_object(
    client: BulletClient,
    spec: ObjectSpec,
    position,
    orientation=(0.0, 0.0, 0.0, 1.0),
) -> int:
    """Create a dynamic body for ``spec`` at a world pose and set its friction.

    Args:
        client: Physics client.
        spec: Object specification.
        position: Base position (m, world frame).
        orientation: Base quaternion (x, y, z, w).

    Returns:
        The PyBullet body id.

    Raises:
        ObjectLoadError: If a file is missing or PyBullet cannot parse it.
    """
    if spec.shape == "mesh" and spec.mass is None:
        raise ObjectLoadError(f"object '{spec.name}': a mesh object needs a mass")
    if spec.shape in ("mesh", "urdf"):
        for path in {spec.path, spec.collision_path}:
            if path is not None and not Path(path).is_file():
                raise ObjectLoadError(f"object '{spec.name}': file not found: {path}")
    try:
        if spec.shape == "urdf":
            body = client.loadURDF(str(spec.path), position, orientation, globalScaling=spec.scale)
        elif spec.shape in ("box", "cylinder", "mesh"):
            collision_kwargs, visual_kwargs = _shape_kwargs(spec)
            collision = client.createCollisionShape(**collision_kwargs)
            visual = client.createVisualShape(**visual_kwargs, rgbaColor=list(spec.rgba))
            body = client.createMultiBody(
                baseMass=spec.resolved_mass(),
                baseCollisionShapeIndex=collision,
                baseVisualShapeIndex=visual,
                basePosition=position,
                baseOrientation=orientation,
            )
        else:
            raise ObjectLoadError(f"object '{spec.name}': unknown shape '{spec.shape}'")
    except pybullet.error as exc:
        where = spec.collision_path or spec.path or spec.shape
        raise ObjectLoadError(f"object '{spec.name}': PyBullet cannot load {where}: {exc}") from exc
    if body < 0:
        raise ObjectLoadError(f"object '{spec.name}': PyBullet cannot load {spec.path}")
    client.changeDynamics(
        body,
        -1,
        lateralFriction=spec.friction,
        spinningFriction=SPINNING_FRICTION,
        rollingFriction=ROLLING_FRICTION,
    )
    return body


def _box(name: str, x: float, y: float, z: float, friction: float, rgba) -> ObjectSpec:
    return ObjectSpec(name, "box", (x, y, z), friction=friction, rgba=rgba)


def _cylinder(name: str, radius: float, height: float, friction: float, rgba) -> ObjectSpec:
    return ObjectSpec(name, "cylinder", (radius, height), friction=friction, rgba=rgba)


PRIMITIVES: tuple[ObjectSpec, ...] = (
    _box("box_small", 0.05, 0.03, 0.04, 0.6, (0.85, 0.3, 0.25, 1.0)),
    _box("box_long", 0.12, 0.04, 0.03, 0.6, (0.25, 0.6, 0.3, 1.0)),
    _box("cube", 0.045, 0.045, 0.045, 0.7, (0.9, 0.75, 0.2, 1.0)),
    _box("box_flat", 0.10, 0.06, 0.02, 0.5, (0.3, 0.4, 0.85, 1.0)),
    _cylinder("can", 0.03, 0.09, 0.6, (0.7, 0.7, 0.72, 1.0)),
    _cylinder("rod", 0.012, 0.12, 0.7, (0.6, 0.35, 0.15, 1.0)),
    _cylinder("puck", 0.035, 0.025, 0.6, (0.15, 0.15, 0.2, 1.0)),
)
"""Primitives made in code, 2-12 cm, 10-130 g: enough to exercise the simulator."""


def find_object(specs: tuple[ObjectSpec, ...], name: str) -> ObjectSpec:
    """The spec called ``name`` in ``specs``; raises KeyError listing the names if absent."""
    for spec in specs:
        if spec.name == name:
            return spec
    raise KeyError(f"no object '{name}'; known: {', '.join(s.name for s in specs)}")
