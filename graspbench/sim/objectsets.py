"""Object sets: named sets shipped under ``objects/``, user folders, manifests, validation.

A set is resolved the same way everywhere (environment, CLI, dataset generator): a
built-in name (``primitives``, ``household``, ``adversarial``, ``train``) or a folder of
``.obj`` / ``.stl`` / ``.urdf`` files with an optional ``manifest.csv``. Every object is
validated before any trial runs; a file that cannot serve as an object raises one
``ObjectLoadError`` naming the file and the reason.
"""

from __future__ import annotations

import csv
import math
import os
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pybullet_data
import trimesh

from graspbench.sim.gripper import MAX_OPENING_M
from graspbench.sim.meshes import (
    MESH_SUFFIXES,
    cached_decomposition,
    count_obj_parts,
    load_mesh,
)
from graspbench.sim.objects import (
    DEFAULT_DENSITY_KG_M3,
    DEFAULT_FRICTION,
    PRIMITIVES,
    ObjectLoadError,
    ObjectSpec,
)
from graspbench.sim.world import WORKSPACE_SIZE_M

SHIPPED_SETS = ("household", "adversarial", "train")
"""Sets whose files ship under ``objects/``."""
SET_NAMES = ("primitives", *SHIPPED_SETS)
MANIFEST = "manifest.csv"
MANIFEST_COLUMNS = (
    "name",
    "visual",
    "collision",
    "urdf",
    "mass_kg",
    "friction",
    "scale",
    "extent_x_m",
    "extent_y_m",
    "extent_z_m",
    "convex_parts",
    "antipodal_fraction",
    "rgba",
    "source",
    "licence",
)
"""Manifest columns. Paths are relative to the manifest's folder, or ``pybullet_data:``
paths inside the pybullet_data package. Only ``name`` and a file (``visual`` or ``urdf``)
are required in a user manifest; empty cells take the defaults."""
PYBULLET_DATA_PREFIX = "pybullet_data:"
OBJECTS_ENV = "GRASPBENCH_OBJECTS"
"""Environment variable overriding the folder that holds the shipped sets."""
MIN_MASS_KG = 0.02
MAX_MASS_KG = 0.5
"""Masses derived from volume are clipped into this plausible household range (kg)."""


class UnknownObjectSetError(ValueError):
    """An object set name that is neither built in nor an existing folder."""


def objects_root() -> Path:
    """The folder holding the shipped sets (``$GRASPBENCH_OBJECTS`` or the repo's objects/)."""
    default = Path(__file__).resolve().parents[2] / "objects"
    return Path(os.environ.get(OBJECTS_ENV, default))


def resolve_path(text: str, folder: Path) -> Path:
    """A manifest path: ``pybullet_data:...`` or relative to the manifest's folder."""
    if text.startswith(PYBULLET_DATA_PREFIX):
        return Path(pybullet_data.getDataPath()) / text[len(PYBULLET_DATA_PREFIX) :]
    return folder / text


def mass_from_volume(volume_m3: float, density: float = DEFAULT_DENSITY_KG_M3) -> float:
    """Mass (kg) of a solid of ``volume_m3`` at ``density``, clipped to the household range."""
    return float(np.clip(volume_m3 * density, MIN_MASS_KG, MAX_MASS_KG))


def _float(row: dict, key: str, default: float | None, where: str) -> float | None:
    text = (row.get(key) or "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        raise ObjectLoadError(f"{where}: column '{key}' is not a number: '{text}'") from None
    if not math.isfinite(value):
        raise ObjectLoadError(f"{where}: column '{key}' is not finite: '{text}'")
    return value


def read_manifest(path: Path) -> tuple[ObjectSpec, ...]:
    """Object specs from a manifest CSV.

    Meshes without a collision file get a cached convex decomposition.

    Raises:
        ObjectLoadError: For a malformed manifest or a bad row, naming the file and row.
    """
    folder = path.parent
    try:
        with open(path, newline="") as handle:
            rows = list(csv.DictReader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ObjectLoadError(f"{path}: unreadable manifest ({exc})") from None
    if not rows or "name" not in rows[0]:
        raise ObjectLoadError(f"{path}: a manifest needs a header with at least 'name'")
    specs = []
    for number, row in enumerate(rows, start=2):
        where = f"{path} line {number}"
        name = (row.get("name") or "").strip()
        if not name:
            raise ObjectLoadError(f"{where}: empty object name")
        scale = _float(row, "scale", 1.0, where)
        friction = _float(row, "friction", None, where)
        mass = _float(row, "mass_kg", None, where)
        if (row.get("urdf") or "").strip():
            urdf = resolve_path(row["urdf"].strip(), folder)
            specs.append(_urdf_spec(name, urdf, scale, friction))
            continue
        friction = DEFAULT_FRICTION if friction is None else friction
        if not (row.get("visual") or "").strip():
            raise ObjectLoadError(f"{where}: object '{name}' has neither 'visual' nor 'urdf'")
        visual = resolve_path(row["visual"].strip(), folder)
        collision_text = (row.get("collision") or "").strip()
        collision = resolve_path(collision_text, folder) if collision_text else None
        extents = tuple(_float(row, f"extent_{axis}_m", math.nan, where) for axis in "xyz")
        rgba_text = (row.get("rgba") or "").split()
        specs.append(
            _mesh_spec(
                name,
                visual,
                collision,
                scale,
                friction,
                mass,
                extents=None if any(math.isnan(e) for e in extents) else extents,
                antipodal=_float(row, "antipodal_fraction", None, where),
                rgba=tuple(float(x) for x in rgba_text) if len(rgba_text) == 4 else None,
                source=(row.get("source") or "").strip() or "user",
                licence=(row.get("licence") or "").strip() or "unknown",
            )
        )
    _check_unique(specs, path)
    return tuple(specs)


def write_manifest(path: Path, specs: tuple[ObjectSpec, ...]) -> None:
    """Write a manifest CSV for specs whose files lie in (or under) ``path``'s folder."""
    folder = path.parent.resolve()

    def relative(file: str | None) -> str:
        if not file:
            return ""
        resolved = Path(file).resolve()
        data = Path(pybullet_data.getDataPath()).resolve()
        if resolved.is_relative_to(data):
            return PYBULLET_DATA_PREFIX + resolved.relative_to(data).as_posix()
        return resolved.relative_to(folder).as_posix()

    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(MANIFEST_COLUMNS)
        for spec in specs:
            extents = [f"{e:.4f}" for e in spec.extents] if spec.extents else ["", "", ""]
            writer.writerow(
                [
                    spec.name,
                    relative(spec.path) if spec.shape == "mesh" else "",
                    relative(spec.collision_path) if spec.shape == "mesh" else "",
                    relative(spec.path) if spec.shape == "urdf" else "",
                    f"{spec.mass:.4f}" if spec.mass is not None else "",
                    f"{spec.friction:.3f}",
                    f"{spec.scale:g}",
                    *extents,
                    spec.convex_parts,
                    f"{spec.antipodal_fraction:.3f}" if spec.antipodal_fraction is not None else "",
                    " ".join(f"{c:.3f}" for c in spec.rgba),
                    spec.source,
                    spec.licence,
                ]
            )


def _mesh_spec(
    name: str,
    visual: Path,
    collision: Path | None,
    scale: float,
    friction: float,
    mass: float | None,
    extents=None,
    antipodal=None,
    rgba=None,
    source: str = "user",
    licence: str = "unknown",
) -> ObjectSpec:
    if visual.suffix.lower() not in MESH_SUFFIXES:
        raise ObjectLoadError(f"{visual}: unsupported mesh type (use .obj or .stl)")
    mesh = load_mesh(visual, scale)
    if collision is None:
        collision = cached_decomposition(visual)
    else:
        load_mesh(collision, scale)
    if mass is None:
        volume = mesh.volume if mesh.is_watertight else mesh.convex_hull.volume
        mass = mass_from_volume(abs(volume))
    return ObjectSpec(
        name=name,
        shape="mesh",
        mass=mass,
        friction=friction,
        path=str(visual),
        collision_path=str(collision),
        scale=scale,
        rgba=rgba or (0.6, 0.6, 0.65, 1.0),
        extents=tuple(float(e) for e in (extents or mesh.extents)),
        convex_parts=count_obj_parts(collision),
        antipodal_fraction=antipodal,
        source=source,
        licence=licence,
    )


def _urdf_spec(name: str, urdf: Path, scale: float, friction: float | None) -> ObjectSpec:
    """Validate a URDF (XML, referenced meshes) and describe it.

    ``friction`` None keeps the URDF's own ``lateral_friction``, else DEFAULT_FRICTION.
    """
    if not urdf.is_file():
        raise ObjectLoadError(f"{urdf}: file not found")
    if urdf.stat().st_size == 0:
        raise ObjectLoadError(f"{urdf}: empty file")
    try:
        root = ElementTree.parse(urdf).getroot()
    except ElementTree.ParseError as exc:
        raise ObjectLoadError(f"{urdf}: malformed URDF ({exc})") from None
    if root.tag != "robot" or root.find("link") is None:
        raise ObjectLoadError(f"{urdf}: not a URDF robot with at least one link")
    if friction is None:
        own = root.find(".//contact/lateral_friction")
        try:
            friction = float(own.get("value")) if own is not None else DEFAULT_FRICTION
        except (TypeError, ValueError):
            raise ObjectLoadError(f"{urdf}: lateral_friction is not a number") from None
    for geometry in root.iter("mesh"):
        file = geometry.get("filename", "")
        if not (urdf.parent / file.removeprefix("package://")).is_file():
            raise ObjectLoadError(f"{urdf}: references a missing mesh '{file}'")
    collision = urdf_collision_mesh(urdf, root, scale)
    collision_files = [
        urdf.parent / g.get("filename", "").removeprefix("package://")
        for g in root.iterfind(".//collision/geometry/mesh")
    ]
    parts = sum(count_obj_parts(p) for p in collision_files if p.suffix == ".obj") or 1
    extents = tuple(float(e) for e in collision.extents)
    return ObjectSpec(
        name=name,
        shape="urdf",
        friction=friction,
        path=str(urdf),
        scale=scale,
        extents=extents,
        convex_parts=parts,
        source=f"user URDF {urdf.name}",
        licence="unknown",
    )


def urdf_collision_mesh(
    urdf: Path, root: ElementTree.Element | None = None, scale: float = 1.0
) -> trimesh.Trimesh:
    """The first link's collision geometry of a URDF as one mesh in the link frame (m).

    Mesh, box, cylinder and sphere geometries are understood; link-local origins are
    ignored, which is exact for the single-link objects graspbench uses.

    Raises:
        ObjectLoadError: If the URDF has no collision geometry or a bad mesh.
    """
    root = ElementTree.parse(urdf).getroot() if root is None else root
    geometry = root.find(".//collision/geometry")
    shape = geometry[0] if geometry is not None and len(geometry) else None
    if shape is None:
        raise ObjectLoadError(f"{urdf}: the URDF has no collision geometry")

    def numbers(attribute: str, default: str) -> list[float]:
        try:
            return [float(x) for x in shape.get(attribute, default).split()]
        except ValueError:
            raise ObjectLoadError(f"{urdf}: bad {shape.tag} {attribute}") from None

    if shape.tag == "mesh":
        path = urdf.parent / shape.get("filename", "").removeprefix("package://")
        return load_mesh(path, numbers("scale", "1 1 1")[0] * scale)
    if shape.tag == "box":
        return trimesh.creation.box(np.asarray(numbers("size", "")) * scale)
    if shape.tag == "cylinder":
        (radius,), (length,) = numbers("radius", ""), numbers("length", "")
        return trimesh.creation.cylinder(radius * scale, length * scale)
    if shape.tag == "sphere":
        return trimesh.creation.icosphere(radius=numbers("radius", "")[0] * scale)
    raise ObjectLoadError(f"{urdf}: unsupported collision geometry <{shape.tag}>")


def _check_unique(specs, where) -> None:
    seen = set()
    for spec in specs:
        if spec.name in seen:
            raise ObjectLoadError(f"{where}: two objects are called '{spec.name}'")
        seen.add(spec.name)


def check_fits(spec: ObjectSpec) -> None:
    """Raise if an object can never fit the gripper or the workspace.

    The gripper needs some cross-section no wider than its opening (the smallest side of
    the object's bounding box); the workspace needs its largest side to fit.
    """
    extents = spec.extents or (spec.size if spec.shape == "box" else None)
    if spec.shape == "cylinder":
        radius, height = spec.size
        extents = (2 * radius, 2 * radius, height)
    if extents is None:
        return
    where = spec.path or spec.name
    if max(extents) > WORKSPACE_SIZE_M:
        raise ObjectLoadError(
            f"{where}: object '{spec.name}' is {max(extents):.3g} m long and cannot fit the "
            f"{WORKSPACE_SIZE_M} m workspace (are the units metres?)"
        )
    if min(extents) > MAX_OPENING_M:
        raise ObjectLoadError(
            f"{where}: object '{spec.name}' is at least {min(extents):.3g} m across in "
            f"every direction and can never fit the {MAX_OPENING_M} m gripper opening"
        )


def _folder_specs(folder: Path) -> tuple[ObjectSpec, ...]:
    manifest = folder / MANIFEST
    if manifest.is_file():
        return read_manifest(manifest)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (*MESH_SUFFIXES, ".urdf"))
    urdf_meshes = {
        (p.parent / m.get("filename", "")).resolve()
        for p in files
        if p.suffix.lower() == ".urdf"
        for m in _safe_meshes(p)
    }
    specs = []
    for path in files:
        if path.suffix.lower() == ".urdf":
            specs.append(_urdf_spec(path.stem, path, 1.0, None))
        elif path.resolve() not in urdf_meshes:  # meshes a URDF uses are not objects
            specs.append(_mesh_spec(path.stem, path, None, 1.0, DEFAULT_FRICTION, None))
    if not specs:
        raise UnknownObjectSetError(f"object folder {folder} holds no .obj, .stl or .urdf files")
    _check_unique(specs, folder)
    return tuple(specs)


def _safe_meshes(urdf: Path):
    try:
        return list(ElementTree.parse(urdf).getroot().iter("mesh"))
    except (ElementTree.ParseError, OSError):
        return []  # reported properly when the URDF itself is validated


def object_set(name_or_folder: str | Path) -> tuple[ObjectSpec, ...]:
    """The validated objects of a built-in set or a folder.

    Args:
        name_or_folder: ``primitives``, ``household``, ``adversarial``, ``train``, or a
            folder of ``.obj`` / ``.stl`` / ``.urdf`` files with an optional manifest.csv.

    Raises:
        UnknownObjectSetError: An unknown name; the message lists the valid ones.
        ObjectLoadError: A file that cannot serve as an object, named with the reason.
    """
    key = str(name_or_folder)
    if key == "primitives":
        specs = PRIMITIVES
    elif key in SHIPPED_SETS:
        manifest = objects_root() / key / MANIFEST
        if not manifest.is_file():
            raise ObjectLoadError(f"{manifest}: the shipped '{key}' set is missing")
        specs = read_manifest(manifest)
    elif Path(key).is_dir():
        specs = _folder_specs(Path(key))
    else:
        raise UnknownObjectSetError(
            f"unknown object set '{key}': valid names are {', '.join(SET_NAMES)}, "
            "or a folder of .obj, .stl or .urdf files"
        )
    for spec in specs:
        check_fits(spec)
    return specs
