"""Mesh files and geometry for graspbench's objects.

Validated loading, deterministic OBJ writing, convex decomposition with an on-disk cache,
surface sampling, ray casting and antipodal analysis.

Meshes are in metres in their own object frame.
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from graspbench.sim.gripper import MAX_OPENING_M
from graspbench.sim.objects import ObjectLoadError

if TYPE_CHECKING:
    import trimesh

MESH_SUFFIXES = (".obj", ".stl")
ANTIPODAL_FRICTION = 0.5
"""Friction coefficient of the antipodal analysis (the Dex-Net convention)."""
ANTIPODAL_POINTS = 400
"""Surface points sampled per object for its antipodal fraction."""
ANTIPODAL_DIRECTIONS = 8
"""Ray directions tried per point inside its friction cone (the first one along -normal)."""
DECOMPOSITION_THRESHOLD = 0.04
"""CoACD concavity threshold: lower splits into more, tighter convex parts."""
DECOMPOSITION_MAX_PARTS = 16
"""Upper bound on convex parts per object, so contact handling stays fast."""
PARALLEL_TOLERANCE = 1e-12
"""Rays this close to parallel with a triangle's plane miss it."""
MIN_HIT_DISTANCE_M = 1e-7
"""Hits closer than this to a ray's origin (m) are its own starting surface."""
RAY_OFFSET_M = 1e-6
"""Rays start this far along their direction (m), off the surface they start on."""
CACHE_ENV = "GRASPBENCH_CACHE"
"""Environment variable overriding the cache folder (default ~/.cache/graspbench)."""


def load_mesh(path: str | Path, scale: float = 1.0) -> trimesh.Trimesh:
    """Load and validate a mesh file as one triangle mesh (all groups merged), in metres.

    Raises:
        ObjectLoadError: For a missing, empty, unreadable or garbage file, a mesh without faces,
            or non-finite vertices.
    """
    import trimesh  # here, not above: importing it costs a process about a second

    path = Path(path)
    if path.is_dir():
        raise ObjectLoadError(f"{path}: is a folder, not a mesh file")
    if not path.is_file():
        raise ObjectLoadError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise ObjectLoadError(f"{path}: empty file")
    try:
        if path.suffix.lower() == ".obj":
            # Parsed here: only geometry matters, and trimesh's OBJ textures need Pillow.
            loaded: trimesh.Geometry = trimesh.Trimesh(*read_obj(path), process=False)
        else:
            _check_stl(path)
            loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for garbage input
        raise ObjectLoadError(
            f"{path}: not a readable mesh ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ObjectLoadError(f"{path}: the mesh has no faces")
    if not np.all(np.isfinite(loaded.vertices)):
        raise ObjectLoadError(f"{path}: the mesh has non-finite vertex coordinates")
    if scale != 1.0:
        loaded.apply_scale(scale)
    return loaded


STL_HEADER_BYTES = 80
STL_TRIANGLE_BYTES = 50


def _check_stl(path: Path) -> None:
    """Reject STL files that are neither ASCII (``solid``) nor a well-sized binary STL."""
    data = path.read_bytes()
    if data.lstrip()[:5].lower() == b"solid" and b"facet" in data:
        return
    if len(data) >= STL_HEADER_BYTES + 4:
        count = int.from_bytes(data[STL_HEADER_BYTES : STL_HEADER_BYTES + 4], "little")
        if len(data) == STL_HEADER_BYTES + 4 + count * STL_TRIANGLE_BYTES:
            return
    raise ValueError("neither an ASCII STL nor a binary STL of consistent size")


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of an OBJ file, all groups merged, materials ignored.

    Polygons are split into triangle fans; ``f`` entries may be ``v``, ``v/vt``, ``v//vn``
    or ``v/vt/vn`` and negative (relative) indices.
    """
    vertices: list[list[float]] = []
    faces: list[list[int]] = []
    with open(path, encoding="utf-8", errors="replace") as handle:
        for line in handle:
            fields = line.split()
            if not fields:
                continue
            if fields[0] == "v":
                vertices.append([float(x) for x in fields[1:4]])
            elif fields[0] == "f":
                corners = []
                for item in fields[1:]:
                    index = int(item.split("/")[0])
                    corners.append(index - 1 if index > 0 else len(vertices) + index)
                faces.extend(
                    [corners[0], b, c] for b, c in zip(corners[1:-1], corners[2:], strict=True)
                )
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError("a face refers to a vertex that does not exist")
    return v, f


def write_obj(path: str | Path, parts: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Write meshes as one OBJ file, each part an ``o`` group, with fixed formatting.

    Fixed 6-decimal (micrometre) coordinates make the bytes a pure function of the
    geometry, so a seeded generator writes byte-identical files.
    """
    Path(path).write_text(obj_text(parts))


def obj_text(parts: list[tuple[np.ndarray, np.ndarray]]) -> str:
    """The OBJ text :func:`write_obj` writes."""
    lines = []
    offset = 1
    for index, (vertices, faces) in enumerate(parts):
        if len(parts) > 1:
            lines.append(f"o part_{index}")
        lines.extend(f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.asarray(vertices))
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in np.asarray(faces))
        offset += len(vertices)
    return "\n".join(lines) + "\n"


def count_obj_parts(path: str | Path) -> int:
    """Number of ``o`` groups in an OBJ file (1 when it has none, or for other formats)."""
    if Path(path).suffix.lower() != ".obj":
        return 1
    with open(path, encoding="utf-8", errors="replace") as handle:
        return max(1, sum(1 for line in handle if line.startswith("o ")))


def decompose_to(
    mesh: trimesh.Trimesh, target: str | Path, seed: int = 0, source: str | Path = "mesh"
) -> int:
    """Approximate convex decomposition with CoACD, written to ``target`` as one OBJ.

    PyBullet collides a one-part mesh as its convex hull (a bowl becomes a lid), so concave
    dynamic bodies need one convex part per ``o`` group of their collision OBJ. CoACD runs
    in a child process (it aborts on some degenerate meshes) and takes seconds to a minute.
    ``target`` is replaced atomically, so concurrent callers never see a partial file.

    Returns:
        The number of convex parts.

    Raises:
        ObjectLoadError: If CoACD fails or finds no parts (named by ``source``).
    """
    import trimesh

    from graspbench.assets.decompose_worker import NO_PARTS_EXIT

    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    merged = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    handle, scratch = tempfile.mkstemp(suffix=".obj", dir=target.parent)
    os.close(handle)
    try:
        Path(scratch).with_suffix(".in.obj").write_text(obj_text([(merged.vertices, merged.faces)]))
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "graspbench.assets.decompose_worker",
                str(Path(scratch).with_suffix(".in.obj")),
                scratch,
                str(seed),
            ],
            capture_output=True,
            text=True,
        )
        if done.returncode == NO_PARTS_EXIT:
            raise ObjectLoadError(f"{source}: convex decomposition found no parts")
        if done.returncode != 0:
            why = (done.stderr.strip().splitlines() or ["it crashed"])[-1]
            raise ObjectLoadError(f"{source}: convex decomposition (CoACD) failed: {why}")
        os.replace(scratch, target)
    finally:
        for leftover in (Path(scratch), Path(scratch).with_suffix(".in.obj")):
            leftover.unlink(missing_ok=True)
    return count_obj_parts(target)


def cache_dir() -> Path:
    """Folder for cached decompositions (``$GRASPBENCH_CACHE`` or ~/.cache/graspbench)."""
    return Path(os.environ.get(CACHE_ENV, Path.home() / ".cache" / "graspbench"))


def cached_decomposition(path: str | Path) -> Path:
    """The collision OBJ of a mesh file, decomposed once and cached by the file's hash.

    The key also covers CoACD's version and parameters. The decomposition keeps the file's
    own units (CoACD's thresholds are relative to the mesh size), so the object's scale
    applies to it as to the visual mesh.
    """
    from importlib.metadata import version

    settings = f"coacd {version('coacd')} {DECOMPOSITION_THRESHOLD} {DECOMPOSITION_MAX_PARTS}"
    digest = hashlib.sha256(Path(path).read_bytes() + settings.encode())
    target = cache_dir() / "decompositions" / f"{digest.hexdigest()[:24]}.obj"
    if not target.is_file():
        print(f"graspbench: decomposing {path} into convex parts (cached once)", file=sys.stderr)
        decompose_to(load_mesh(path), target, source=path)
    return target


WIDTH_DIRECTIONS = 512
"""Directions tried when measuring an object's narrowest width."""


def min_width(mesh: trimesh.Trimesh) -> float:
    """The object's narrowest width over all directions (m).

    That is the smallest opening that could close on it in some orientation.

    Measured over a Fibonacci sphere of WIDTH_DIRECTIONS directions plus the bounding
    boxes' axes, on the convex hull's vertices.
    """
    points = mesh.convex_hull.vertices if len(mesh.vertices) > 3 else mesh.vertices
    i = np.arange(WIDTH_DIRECTIONS) + 0.5
    polar = np.arccos(1 - 2 * i / WIDTH_DIRECTIONS)
    azimuth = math.pi * (1 + 5**0.5) * i
    directions = np.column_stack(
        [np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)]
    )
    obb_axes = mesh.bounding_box_oriented.primitive.transform[:3, :3].T
    directions = np.vstack([directions, np.eye(3), obb_axes])
    projections = points @ directions.T
    return float((projections.max(axis=0) - projections.min(axis=0)).min())


def sample_surface(
    mesh: trimesh.Trimesh, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform surface points (count, 3) and their outward face normals, from ``rng``."""
    areas = mesh.area_faces
    faces = rng.choice(len(areas), size=count, p=areas / areas.sum())
    r1, r2 = rng.random(count), rng.random(count)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    tri = mesh.triangles[faces]
    points = (
        tri[:, 0] + r1[:, None] * (tri[:, 1] - tri[:, 0]) + r2[:, None] * (tri[:, 2] - tri[:, 0])
    )
    return points, mesh.face_normals[faces]


def first_hits(
    mesh: trimesh.Trimesh,
    origins: np.ndarray,
    directions: np.ndarray,
    chunk: int = 256,
    last_within: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) to and face of each ray's first triangle hit (inf and -1 for a miss).

    Args:
        mesh: Triangle mesh (m).
        origins: Ray origins (R, 3), m.
        directions: Unit ray directions (R, 3).
        chunk: Rays intersected at a time (memory bound).
        last_within: Instead of the first hit, the farthest one no farther than this (m).

    Moller-Trumbore intersection, vectorised over rays x triangles.
    """
    tri = mesh.triangles
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    distance = np.full(len(origins), np.inf)
    face = np.full(len(origins), -1)
    for start in range(0, len(origins), chunk):
        o = origins[start : start + chunk, None, :]
        d = directions[start : start + chunk, None, :]
        p = np.cross(d, e2)
        det = np.einsum("rfk,fk->rf", p, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = o - v0
            u = np.einsum("rfk,rfk->rf", s, p) * inv
            q = np.cross(s, e1)
            v = np.einsum("rfk,rfk->rf", np.broadcast_to(d, q.shape), q) * inv
            t = np.einsum("rfk,fk->rf", q, e2) * inv
            hit = (np.abs(det) > PARALLEL_TOLERANCE) & (u >= 0) & (v >= 0) & (u + v <= 1)
        hit &= t > MIN_HIT_DISTANCE_M
        if last_within is not None:
            hit &= t <= last_within
            t = np.where(hit, t, -np.inf)
            best = np.argmax(t, axis=1)
            t = np.where(hit, t, np.inf)
        else:
            t = np.where(hit, t, np.inf)
            best = np.argmin(t, axis=1)
        rows = np.arange(len(best))
        distance[start : start + chunk] = t[rows, best]
        face[start : start + chunk] = np.where(np.isfinite(t[rows, best]), best, -1)
    return distance, face


def cone_directions(
    axis: np.ndarray, half_angle: float, count: int, rng: np.random.Generator
) -> np.ndarray:
    """``count`` unit directions in the cone of ``half_angle`` (rad) about each ``axis`` row.

    Returns an (N, count, 3) array whose first direction per row is the axis itself.
    """
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    b1 = np.cross(axis, helper)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(axis, b1)
    out = [axis]
    for _ in range(count - 1):
        tilt = np.arccos(rng.uniform(math.cos(half_angle), 1.0, size=len(axis)))
        turn = rng.uniform(0, 2 * math.pi, size=len(axis))
        out.append(
            np.cos(tilt)[:, None] * axis
            + np.sin(tilt)[:, None] * (np.cos(turn)[:, None] * b1 + np.sin(turn)[:, None] * b2)
        )
    return np.stack(out, axis=1)


def antipodal_fraction(
    mesh: trimesh.Trimesh,
    rng: np.random.Generator,
    friction: float = ANTIPODAL_FRICTION,
    max_width: float = MAX_OPENING_M,
    n_points: int = ANTIPODAL_POINTS,
    n_directions: int = ANTIPODAL_DIRECTIONS,
) -> float:
    """Fraction of surface points that have an antipodal partner for a parallel-jaw grasp.

    A point p (outward normal n) has a partner if some direction d inside its friction
    cone about -n reaches, as the ray first leaves the object, a point q within
    ``max_width`` (m) whose outward normal lies inside the friction cone about d: the pair
    can be squeezed without slipping (Coulomb friction ``friction``). Pinches across thin
    walls count, and so do squeezes in any direction, not only horizontal ones.
    """
    half_angle = math.atan(friction)
    points, normals = sample_surface(mesh, n_points, rng)
    directions = cone_directions(-normals, half_angle, n_directions, rng)
    origins = np.repeat(points, n_directions, axis=0)
    flat = directions.reshape(-1, 3)
    distance, face = first_hits(mesh, origins + flat * RAY_OFFSET_M, flat)
    ok = (face >= 0) & (distance <= max_width)
    exit_normals = mesh.face_normals[np.maximum(face, 0)]
    ok &= np.einsum("rk,rk->r", exit_normals, flat) >= math.cos(half_angle)
    return float(ok.reshape(n_points, n_directions).any(axis=1).mean())
