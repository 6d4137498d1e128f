"""Seeded recipes for graspbench's procedural objects (household and adversarial).

Each recipe draws its dimensions from the generator it is given, so one recipe and one
seed always make the same mesh, and other seeds make variants for the training pool.
Meshes are in metres, watertight, and centred on their centre of mass.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

SECTIONS = 32
"""Segments around the axis of revolved shapes."""


@dataclass(frozen=True)
class Recipe:
    """How to make one kind of object.

    Attributes:
        name: Object name in the set.
        make: Draws dimensions from a generator and returns the mesh (m).
        density: Effective density (kg/m^3) of the solid mesh; hollow real objects get
            a lower one so the mass stays plausible.
        friction: Lateral friction coefficient of its surface.
        rgba: Display colour.
    """

    name: str
    make: Callable[[np.random.Generator], trimesh.Trimesh]
    density: float
    friction: float
    rgba: tuple[float, float, float, float]


def _j(rng: np.random.Generator, value: float, spread: float = 0.1) -> float:
    """``value`` scaled by a uniform factor in [1 - spread, 1 + spread]."""
    return value * float(rng.uniform(1.0 - spread, 1.0 + spread))


def _box(x: float, y: float, z: float, at=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return trimesh.creation.box((x, y, z), trimesh.transformations.translation_matrix(at))


def _cylinder(radius: float, height: float, at=(0.0, 0.0, 0.0), axis: str = "z"):
    mesh = trimesh.creation.cylinder(radius, height, sections=SECTIONS)
    if axis == "x":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (0, 1, 0)))
    elif axis == "y":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (1, 0, 0)))
    mesh.apply_translation(at)
    return mesh


def _revolve(profile) -> trimesh.Trimesh:
    """A solid of revolution about z from a (radius, z) profile ending on the axis."""
    return trimesh.creation.revolve(np.asarray(profile, dtype=float), sections=SECTIONS)


def _shell(bottom_r: float, top_r: float, height: float, wall: float, base: float):
    """An open-topped thin-walled vessel (cup, bowl) as a solid of revolution."""
    return _revolve(
        [
            (0.0, 0.0),
            (bottom_r, 0.0),
            (top_r, height),
            (top_r - wall, height),
            (bottom_r - wall, base),
            (0.0, base),
        ]
    )


def _union(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.boolean.union(list(meshes), engine="manifold")


def _rotated(mesh: trimesh.Trimesh, angle: float, axis, at=(0.0, 0.0, 0.0)):
    mesh = mesh.copy()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, axis))
    mesh.apply_translation(at)
    return mesh


# --- household: modelled on the MLGSL paper's real-robot set, plus five everyday items ---


def stapler(rng):
    """Base plate, slightly tilted arm and hinge block; about 14 x 3.5 x 4 cm."""
    length, width = _j(rng, 0.14), _j(rng, 0.035)
    base = _box(length, width, 0.012, (0, 0, 0.006))
    arm = _box(length * 0.92, width * 0.85, 0.016, (-length * 0.04, 0, 0.03))
    arm = _rotated(arm, math.radians(-3), (0, 1, 0))
    back = _box(0.03, width, 0.03, (length / 2 - 0.015, 0, 0.02))
    return _union(base, arm, back)


def tape_roll(rng):
    """A roll of tape: an annulus about 10 cm across with a 1.2 cm wall."""
    outer = _j(rng, 0.048)
    return trimesh.creation.annulus(outer - _j(rng, 0.012), outer, _j(rng, 0.025), sections=48)


def cube(rng):
    """A 5 cm cube."""
    side = _j(rng, 0.05)
    return _box(side, side, side)


def toy_robot(rng):
    """A blocky toy robot figure (legs, torso, arms, head), about 10 cm tall."""
    w, d = _j(rng, 0.04), _j(rng, 0.025)
    leg_h, torso_h, head_h = _j(rng, 0.035), _j(rng, 0.045), _j(rng, 0.025)
    legs = [_box(0.015, d * 0.8, leg_h, (s * w * 0.28, 0, leg_h / 2)) for s in (-1, 1)]
    torso = _box(w, d, torso_h, (0, 0, leg_h + torso_h / 2 - 0.002))
    head = _box(w * 0.7, d, head_h, (0, 0, leg_h + torso_h + head_h / 2 - 0.004))
    arms = [
        _box(0.012, 0.015, torso_h * 0.9, (s * (w / 2 + 0.005), 0, leg_h + torso_h / 2))
        for s in (-1, 1)
    ]
    return _union(*legs, torso, head, *arms)


def spray_bottle_round(rng):
    """Round spray bottle: body, shoulder, neck and trigger head; ~14 cm."""
    r, h = _j(rng, 0.03), _j(rng, 0.1)
    body = _revolve(
        [(0, 0), (r, 0), (r, h), (0.012, h + 0.015), (0.012, h + 0.025), (0, h + 0.025)]
    )
    head = _box(0.05, 0.022, 0.025, (0.012, 0, h + 0.035))
    return _union(body, head)


def spray_bottle_flat(rng):
    """Flat spray bottle: box body, neck and trigger head; ~13 cm."""
    w, d, h = _j(rng, 0.06), _j(rng, 0.035), _j(rng, 0.095)
    body = _box(w, d, h, (0, 0, h / 2))
    neck = _cylinder(0.011, 0.02, (0, 0, h + 0.009))
    head = _box(0.045, 0.02, 0.024, (0.01, 0, h + 0.029))
    return _union(body, neck, head)


def glue_stick(rng):
    """Glue stick with a slightly wider cap; 2.4 cm across, ~9.5 cm long."""
    r, h = _j(rng, 0.012), _j(rng, 0.095)
    cap = 0.035
    return _revolve([(0, 0), (r, 0), (r, h - cap), (r + 0.001, h - cap), (r + 0.001, h), (0, h)])


def cable_coil(rng):
    """A coiled cable as a stiff ring (torus), ~8.5 cm across."""
    return trimesh.creation.torus(
        _j(rng, 0.035), _j(rng, 0.007), major_sections=48, minor_sections=12
    )


def cup(rng):
    """Thin-rimmed tapered cup (3 mm wall), ~7 cm across, 9 cm tall."""
    top = _j(rng, 0.036)
    return _shell(top * 0.82, top, _j(rng, 0.09), 0.003, 0.005)


def helmet(rng):
    """A hemispherical shell (6 mm), ~14 cm across, rim down."""
    r = _j(rng, 0.07, 0.05)
    return _revolve(_helmet_profile(r, 0.006, np.linspace(0.0, math.pi / 2, 16)))


def _helmet_profile(r: float, wall: float, arc) -> list[tuple[float, float]]:
    """(radius, z) profile of a hemispherical shell, rim down.

    From the inner crown on the axis down the inside to the rim, then up the outside to
    the outer crown.
    """
    inside = [((r - wall) * math.sin(a), (r - wall) * math.cos(a)) for a in arc]
    outside = [(r * math.sin(a), r * math.cos(a)) for a in arc[::-1]]
    return inside + outside


def board_eraser(rng):
    """Felt block with a handle on top; ~12 x 5 x 4 cm."""
    length, width = _j(rng, 0.12), _j(rng, 0.05)
    felt = _box(length, width, 0.02, (0, 0, 0.01))
    handle = _box(length * 0.9, width * 0.75, 0.022, (0, 0, 0.03))
    return _union(felt, handle)


def scissors(rng):
    """Two flat blades and two finger rings, ~12 cm long and 7 mm thick."""
    blade = _j(rng, 0.09)
    blades = [
        _rotated(_box(blade, 0.012, 0.004), s * math.radians(4), (0, 0, 1), (blade / 2, 0, 0))
        for s in (-1, 1)
    ]
    rings = [
        trimesh.creation.torus(
            0.014, 0.0035, major_sections=24, minor_sections=8
        ).apply_translation((-0.015, s * 0.016, 0))
        for s in (-1, 1)
    ]
    shanks = [_box(0.03, 0.006, 0.004, (0.0, s * 0.008, 0)) for s in (-1, 1)]
    return _union(*blades, *rings, *shanks)


def zinc_can(rng):
    """A zinc can with rolled lips at both ends, ~7.8 cm across."""
    r, h = _j(rng, 0.037, 0.05), _j(rng, 0.1)
    lip = 0.002
    return _revolve(
        [
            (0, 0),
            (r + lip, 0),
            (r + lip, 0.004),
            (r, 0.004),
            (r, h - 0.004),
            (r + lip, h - 0.004),
            (r + lip, h),
            (0, h),
        ]
    )


def bottle(rng):
    """A bottle: cylindrical body, shoulder and neck; ~14 cm tall."""
    r, h = _j(rng, 0.032), _j(rng, 0.095)
    neck_r = 0.012
    return _revolve([(0, 0), (r, 0), (r, h), (neck_r, h + 0.03), (neck_r, h + 0.05), (0, h + 0.05)])


def bowl(rng):
    """A thin-walled bowl, ~13 cm across and 5 cm deep."""
    top = _j(rng, 0.065, 0.05)
    return _shell(top * 0.7, top, _j(rng, 0.05), 0.004, 0.005)


def mug(rng):
    """A mug with a handle (4 mm wall), ~8 cm across."""
    r, h, wall = _j(rng, 0.04, 0.05), _j(rng, 0.09), 0.004
    body = _revolve([(0, 0), (r, 0), (r, h), (r - wall, h), (r - wall, 0.006), (0, 0.006)])
    handle = trimesh.creation.torus(0.025, 0.006, major_sections=32, minor_sections=10)
    handle = _rotated(handle, math.pi / 2, (1, 0, 0), (r + 0.005, 0, h / 2))
    hollow = _cylinder(r - wall, h, (0, 0, h / 2 + 0.006))
    return trimesh.boolean.difference([_union(body, handle), hollow], engine="manifold")


def banana(rng):
    """A curved, tapering banana, ~15 cm long."""
    bend, length = _j(rng, 0.09), _j(rng, 0.15)
    radius = _j(rng, 0.017)
    n = 9
    angles = np.linspace(-length / (2 * bend), length / (2 * bend), n)
    centres = [(bend * math.sin(a), bend * (1 - math.cos(a)), 0.0) for a in angles]
    radii = [radius * (0.45 + 0.55 * math.sin(math.pi * (i + 0.5) / n)) for i in range(n)]
    spheres = [
        trimesh.creation.icosphere(subdivisions=2, radius=rad).apply_translation(c)
        for c, rad in zip(centres, radii, strict=True)
    ]
    segments = [
        trimesh.util.concatenate([a, b]).convex_hull
        for a, b in zip(spheres[:-1], spheres[1:], strict=True)
    ]
    return _union(*segments)


def screwdriver(rng):
    """Handle, collar and thin shaft lying along x; ~14 cm long."""
    handle_len, shaft_len = _j(rng, 0.08), _j(rng, 0.06)
    handle = _cylinder(_j(rng, 0.015), handle_len, (handle_len / 2, 0, 0), axis="x")
    collar = _cylinder(0.009, 0.012, (-0.004, 0, 0), axis="x")
    shaft = _cylinder(0.003, shaft_len, (-shaft_len / 2, 0, 0), axis="x")
    return _union(handle, collar, shaft)


HOUSEHOLD: tuple[Recipe, ...] = (
    Recipe("stapler", stapler, 900.0, 0.5, (0.15, 0.15, 0.18, 1)),
    Recipe("tape_roll", tape_roll, 700.0, 0.7, (0.85, 0.8, 0.6, 1)),
    Recipe("cube", cube, 400.0, 0.6, (0.9, 0.75, 0.2, 1)),
    Recipe("toy_robot", toy_robot, 350.0, 0.6, (0.3, 0.5, 0.85, 1)),
    Recipe("spray_bottle_round", spray_bottle_round, 250.0, 0.5, (0.2, 0.7, 0.4, 1)),
    Recipe("spray_bottle_flat", spray_bottle_flat, 200.0, 0.5, (0.85, 0.35, 0.5, 1)),
    Recipe("glue_stick", glue_stick, 800.0, 0.6, (0.95, 0.85, 0.2, 1)),
    Recipe("cable_coil", cable_coil, 1200.0, 0.8, (0.1, 0.1, 0.1, 1)),
    Recipe("cup", cup, 900.0, 0.5, (0.95, 0.95, 0.92, 1)),
    Recipe("helmet", helmet, 900.0, 0.5, (0.9, 0.4, 0.1, 1)),
    Recipe("board_eraser", board_eraser, 450.0, 0.7, (0.25, 0.3, 0.6, 1)),
    Recipe("scissors", scissors, 1400.0, 0.4, (0.8, 0.1, 0.15, 1)),
    Recipe("zinc_can", zinc_can, 250.0, 0.45, (0.72, 0.74, 0.76, 1)),
    Recipe("bottle", bottle, 200.0, 0.5, (0.3, 0.6, 0.8, 1)),
    Recipe("bowl", bowl, 1100.0, 0.5, (0.95, 0.9, 0.8, 1)),
    Recipe("mug", mug, 1400.0, 0.55, (0.8, 0.25, 0.2, 1)),
    Recipe("banana", banana, 700.0, 0.6, (0.95, 0.85, 0.25, 1)),
    Recipe("screwdriver", screwdriver, 700.0, 0.6, (0.85, 0.2, 0.1, 1)),
)


# --- adversarial: Dex-Net / EGAD-style shapes with few antipodal pairs ---


def _smooth_bumps(rng, points: np.ndarray, n_waves: int, amplitude: float) -> np.ndarray:
    """A smooth random field on unit directions: a sum of random plane waves."""
    directions = rng.normal(size=(n_waves, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    frequencies = rng.uniform(1.5, 4.0, size=n_waves)
    phases = rng.uniform(0, 2 * math.pi, size=n_waves)
    field = np.sin(points @ (directions * frequencies[:, None]).T + phases).sum(axis=1)
    return 1.0 + amplitude * field / math.sqrt(n_waves)


def _bumpy_blob(rng, amplitude: float):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    radius = _j(rng, 0.032)
    stretch = rng.uniform(0.75, 1.25, size=3)
    scale = _smooth_bumps(rng, sphere.vertices, 10, amplitude)
    return trimesh.Trimesh(sphere.vertices * scale[:, None] * stretch * radius, sphere.faces)


def bumpy_blob_a(rng):
    """A sphere with smooth random bumps (35 % amplitude), stretched."""
    return _bumpy_blob(rng, 0.35)


def bumpy_blob_b(rng):
    """A sphere with larger smooth random bumps (50 % amplitude), stretched."""
    return _bumpy_blob(rng, 0.5)


def _polytope(rng, n_points: int):
    points = rng.normal(size=(n_points, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    return trimesh.Trimesh(points * _j(rng, 0.04)).convex_hull


def polytope_a(rng):
    """Convex hull of 6 random points on a sphere: few faces, none parallel."""
    return _polytope(rng, 6)


def polytope_b(rng):
    """Convex hull of 8 random points on a sphere."""
    return _polytope(rng, 8)


def polytope_c(rng):
    """Convex hull of 7 random points on a sphere."""
    return _polytope(rng, 7)


def _prism(section: np.ndarray, length: float) -> trimesh.Trimesh:
    """A straight prism along +x over a convex (y, z) cross-section polygon (CCW)."""
    n = len(section)
    ends = [np.column_stack([np.full(n, x), section]) for x in (0.0, length)]
    faces = []
    for i in range(n):
        k = (i + 1) % n
        faces += [[i, n + k, k], [i, n + i, n + k]]
    faces += [[0, i + 1, i] for i in range(1, n - 1)]
    faces += [[n, n + i, n + i + 1] for i in range(1, n - 1)]
    mesh = trimesh.Trimesh(np.vstack(ends), np.asarray(faces))
    mesh.fix_normals()
    return mesh


def _triangle(side: float) -> np.ndarray:
    """An equilateral triangle (y, z) with one side on z = 0, centred on y = 0."""
    return np.array([[-side / 2, 0.0], [side / 2, 0.0], [0.0, side * math.sqrt(3) / 2]])


def _star_bipyramid(rng, n_tips: int):
    outer, inner, half_height = _j(rng, 0.042), _j(rng, 0.02), _j(rng, 0.03)
    angles = np.arange(2 * n_tips) * math.pi / n_tips
    radii = np.where(np.arange(2 * n_tips) % 2 == 0, outer, inner)
    ring = np.column_stack([radii * np.cos(angles), radii * np.sin(angles), np.zeros(len(radii))])
    n = len(ring)
    vertices = np.vstack([ring, [[0, 0, -half_height], [0, 0, half_height]]])
    faces = []
    for i in range(n):
        k = (i + 1) % n
        faces += [[n, k, i], [n + 1, i, k]]
    # Every face slopes, so no two faces are parallel; pairs remain across the thin tips.
    return trimesh.Trimesh(vertices, np.asarray(faces))


def star_bipyramid_5(rng):
    """A five-pointed star bipyramid: every face slopes."""
    return _star_bipyramid(rng, 5)


def star_bipyramid_7(rng):
    """A seven-pointed star bipyramid."""
    return _star_bipyramid(rng, 7)


def bent_triangular_bar(rng):
    """An L of two thin triangular bars: no parallel faces across them."""
    side = _j(rng, 0.014)
    a, b = _j(rng, 0.09), _j(rng, 0.07)
    first = _prism(_triangle(side), a)
    second = _rotated(_prism(_triangle(side), b), math.pi / 2, (0, 0, 1), (a - side / 2, 0, 0))
    return _union(first, second)


def spiky_ball(rng):
    """A ball with twelve blunt spikes."""
    core = _j(rng, 0.024)
    spikes = []
    for vertex in trimesh.creation.icosahedron().vertices:
        direction = vertex / np.linalg.norm(vertex)
        length = _j(rng, 0.022, 0.2)
        # Blunt cones (half-angle above atan(0.5)): no antipodal pairs across a spike.
        cone = trimesh.creation.cone(length * 0.9, length + core * 0.8, sections=12)
        cone.apply_transform(trimesh.geometry.align_vectors((0, 0, 1), direction))
        spikes.append(cone)
    return _union(trimesh.creation.icosphere(subdivisions=2, radius=core), *spikes)


def twisted_triangular_prism(rng):
    """A triangular prism twisted by about 80 degrees along its height."""
    side, height = _j(rng, 0.05), _j(rng, 0.095, 0.05)
    twist = math.radians(_j(rng, 80.0, 0.2))
    levels = 12
    triangle = (
        np.array(
            [[math.cos(a), math.sin(a)] for a in (math.pi / 2, math.pi * 7 / 6, math.pi * 11 / 6)]
        )
        * side
        / math.sqrt(3)
    )
    rings = []
    for level in range(levels + 1):
        t = level / levels
        c, s = math.cos(twist * t), math.sin(twist * t)
        xy = triangle @ np.array([[c, s], [-s, c]])
        rings.append(np.column_stack([xy, np.full(3, height * t)]))
    faces = []
    for level in range(levels):
        for i in range(3):
            a, b = level * 3 + i, level * 3 + (i + 1) % 3
            faces += [[a, b, b + 3], [a, b + 3, a + 3]]
    top = levels * 3
    faces += [[0, 2, 1], [top, top + 1, top + 2]]
    # Triangular sections have no parallel sides, and the ends are beyond the opening.
    return trimesh.Trimesh(np.vstack(rings), np.asarray(faces))


def jack(rng):
    """Three orthogonal triangular bars (a toy jack)."""
    arm, side = _j(rng, 0.075), _j(rng, 0.018)
    bars = []
    for axis, angle in (((0, 0, 1), 0.0), ((0, 0, 1), math.pi / 2), ((0, 1, 0), -math.pi / 2)):
        bar = _prism(_triangle(side) - [0, side / (2 * math.sqrt(3))], arm)
        bars.append(_rotated(bar.apply_translation((-arm / 2, 0, 0)), angle, axis))
    return _union(*bars)


ADVERSARIAL: tuple[Recipe, ...] = (
    Recipe("bumpy_blob_a", bumpy_blob_a, 500.0, 0.5, (0.55, 0.4, 0.75, 1)),
    Recipe("bumpy_blob_b", bumpy_blob_b, 500.0, 0.5, (0.4, 0.55, 0.75, 1)),
    Recipe("polytope_a", polytope_a, 900.0, 0.5, (0.75, 0.55, 0.4, 1)),
    Recipe("polytope_b", polytope_b, 700.0, 0.5, (0.6, 0.7, 0.35, 1)),
    Recipe("polytope_c", polytope_c, 700.0, 0.5, (0.45, 0.6, 0.55, 1)),
    Recipe("star_bipyramid_5", star_bipyramid_5, 600.0, 0.5, (0.85, 0.3, 0.3, 1)),
    Recipe("star_bipyramid_7", star_bipyramid_7, 600.0, 0.5, (0.3, 0.3, 0.85, 1)),
    Recipe("bent_triangular_bar", bent_triangular_bar, 1500.0, 0.6, (0.5, 0.5, 0.5, 1)),
    Recipe("spiky_ball", spiky_ball, 600.0, 0.5, (0.9, 0.6, 0.1, 1)),
    Recipe("twisted_triangular_prism", twisted_triangular_prism, 500.0, 0.5, (0.2, 0.7, 0.7, 1)),
    Recipe("jack", jack, 900.0, 0.8, (0.7, 0.2, 0.6, 1)),
)

RECIPE_SETS: dict[str, tuple[Recipe, ...]] = {"household": HOUSEHOLD, "adversarial": ADVERSARIAL}
