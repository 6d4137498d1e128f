"""Object sets: named sets shipped under ``objects/``, user folders, manifests, validation.

A set is resolved the same way everywhere (environment, CLI, dataset generator): a
built-in name (``primitives``, ``household``, ``adversarial``, ``train``) or a folder of
``.obj`` / ``.stl`` / ``.urdf`` files with an optional ``manifest.csv``. Every object is
validated before any trial runs; a file that cannot serve as an object raises one
``ObjectLoadError`` naming the file and the reason.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import math
import os
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, overload

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

from graspbench.assets import BUILT_SETS, HELD_OUT_SETS, IMPORTED_SETS
from graspbench.assets.meshes import (
    MESH_SUFFIXES,
    cached_decomposition,
    count_obj_parts,
    load_mesh,
    min_width,
)
from graspbench.errors import GraspbenchError
from graspbench.resources import data_root
from graspbench.sim._quiet import c_output_silenced
from graspbench.sim.gripper import MAX_OPENING_M
from graspbench.sim.objects import (
    DEFAULT_DENSITY_KG_M3,
    DEFAULT_FRICTION,
    PRIMITIVES,
    ObjectLoadError,
    ObjectSpec,
)
from graspbench.sim.world import WORKSPACE_SIZE_M, vector3

if TYPE_CHECKING:
    import trimesh

SHIPPED_SETS = (*BUILT_SETS, *IMPORTED_SETS, *HELD_OUT_SETS)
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
    "min_width_m",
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
MIN_THICKNESS_M = 0.0005
"""Meshes thinner than this in some axis (m) are flat sheets, not objects."""
DEFAULT_MESH_RGBA = (0.6, 0.6, 0.65, 1.0)
"""Colour of user meshes without one in a manifest."""
DIGEST_CHARS = 16
"""Hex characters kept of an object set's digest."""
MIN_MASS_KG = 0.02
MAX_MASS_KG = 0.5
"""Masses derived from volume are clipped into this plausible household range (kg)."""


class UnknownObjectSetError(GraspbenchError, ValueError):
    """An object set name that is neither built in nor an existing folder."""


def objects_root() -> Path:
    """The folder holding the shipped sets (``$GRASPBENCH_OBJECTS`` or the repo's objects/)."""
    default = data_root() / "objects"
    return Path(os.environ.get(OBJECTS_ENV, default))


def is_held_out(objects: str) -> bool:
    """Whether an object set name or folder is a held-out set (``HELD_OUT_SETS``)."""
    if objects in HELD_OUT_SETS:
        return True
    folder = Path(objects)
    return folder.is_dir() and any(
        folder.resolve() == (objects_root() / name).resolve() for name in HELD_OUT_SETS
    )


def resolve_path(text: str, folder: Path) -> Path:
    """A manifest path: ``pybullet_data:...`` or relative to the manifest's folder."""
    if text.startswith(PYBULLET_DATA_PREFIX):
        return Path(pybullet_data.getDataPath()) / text[len(PYBULLET_DATA_PREFIX) :]
    return folder / text


def mass_from_volume(volume_m3: float, density: float = DEFAULT_DENSITY_KG_M3) -> float:
    """Mass (kg) of ``volume_m3`` (m^3) at ``density`` (kg/m^3), clipped to MIN/MAX_MASS_KG."""
    return float(np.clip(volume_m3 * density, MIN_MASS_KG, MAX_MASS_KG))


@overload
def _float(
    row: dict, key: str, default: float, where: str, minimum: float = ..., positive: bool = ...
) -> float: ...


@overload
def _float(
    row: dict, key: str, default: None, where: str, minimum: float = ..., positive: bool = ...
) -> float | None: ...


def _float(
    row: dict,
    key: str,
    default: float | None,
    where: str,
    minimum: float = -math.inf,
    positive: bool = False,
) -> float | None:
    """A manifest cell as a finite number, or ``default`` when empty.

    The number must be at least ``minimum``, and above 0 if ``positive``.
    """
    text = (row.get(key) or "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        raise ObjectLoadError(f"{where}: column '{key}' is not a number: '{text}'") from None
    if not math.isfinite(value):
        raise ObjectLoadError(f"{where}: column '{key}' is not finite: '{text}'")
    if value < minimum or (positive and value <= 0):
        bound = "above 0" if positive else f"at least {minimum:g}"
        raise ObjectLoadError(f"{where}: column '{key}' must be {bound}, got {value:g}")
    return value


def _count(row: dict, key: str, where: str) -> int | None:
    """A manifest cell as a whole number of at least 1, or None when empty."""
    value = _float(row, key, None, where, positive=True)
    if value is None:
        return None
    if value != int(value):
        raise ObjectLoadError(f"{where}: {key} must be a whole number, got {row[key]!r}")
    return int(value)


def _rgba(row: dict, where: str) -> tuple[float, float, float, float] | None:
    text = (row.get("rgba") or "").split()
    if not text:
        return None
    try:
        rgba = tuple(float(x) for x in text)
    except ValueError:
        rgba = ()
    if len(rgba) != 4 or not all(0.0 <= c <= 1.0 for c in rgba):
        raise ObjectLoadError(f"{where}: column 'rgba' needs four numbers in [0, 1]")
    return rgba


def read_manifest(path: Path, measured: bool = False) -> tuple[ObjectSpec, ...]:
    """Object specs from a manifest CSV.

    Meshes without a collision file get a cached convex decomposition.

    Args:
        path: The manifest.
        measured: Take a mesh row's extents, narrowest width and mass from the manifest
            without loading its meshes, when the row gives them and a collision file (the
            files must still exist). For the shipped sets, whose manifests
            ``graspbench objects`` wrote from the meshes; every other manifest is checked
            mesh by mesh.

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
        scale = _float(row, "scale", 1.0, where, positive=True)
        friction = _float(row, "friction", None, where, minimum=0.0)
        mass = _float(row, "mass_kg", None, where, positive=True)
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
        extents = vector3(
            _float(row, f"extent_{axis}_m", math.nan, where, positive=True) for axis in "xyz"
        )
        specs.append(
            _mesh_spec(
                name,
                visual,
                collision,
                scale,
                friction,
                mass,
                extents=None if any(math.isnan(e) for e in extents) else extents,
                narrowest=_float(row, "min_width_m", None, where, positive=True),
                antipodal=_float(row, "antipodal_fraction", None, where, minimum=0.0),
                rgba=_rgba(row, where),
                source=(row.get("source") or "").strip() or "user",
                licence=(row.get("licence") or "").strip() or "unknown",
                measured=measured,
                parts=_count(row, "convex_parts", where),
            )
        )
    _check_unique(specs, path)
    return tuple(specs)


def write_manifest(
    path: Path,
    specs: tuple[ObjectSpec, ...],
    extra: Mapping[str, Mapping[str, str]] | None = None,
) -> None:
    """Write a manifest CSV for specs whose files lie in (or under) ``path``'s folder.

    Args:
        path: The manifest to write.
        specs: Its objects, in order.
        extra: Further columns per object name (EGAD's grid cell), written after the
            standard ones; read back with ``manifest_extras``.
    """
    folder = path.parent.resolve()
    extra = extra or {}
    extra_columns = sorted({key for columns in extra.values() for key in columns})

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
        writer.writerow((*MANIFEST_COLUMNS, *extra_columns))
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
                    f"{spec.min_width:.4f}" if spec.min_width is not None else "",
                    spec.convex_parts,
                    f"{spec.antipodal_fraction:.3f}" if spec.antipodal_fraction is not None else "",
                    " ".join(f"{c:.3f}" for c in spec.rgba),
                    spec.source,
                    spec.licence,
                    *(extra.get(spec.name, {}).get(key, "") for key in extra_columns),
                ]
            )


def manifest_extras(path: Path) -> dict[str, dict[str, str]]:
    """The non-standard, non-empty columns of a manifest, per object name."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return {
        row["name"]: {k: v for k, v in row.items() if k not in MANIFEST_COLUMNS and v}
        for row in rows
    }


def _solid_measures(mesh: trimesh.Trimesh, where: Path) -> tuple[float, float]:
    """Volume (m^3, of the hull if the mesh is not closed) and narrowest width (m).

    Raises:
        ObjectLoadError: For a flat or degenerate mesh, which cannot be a dynamic body.
    """
    if min(mesh.extents) < MIN_THICKNESS_M:
        raise ObjectLoadError(
            f"{where}: the mesh is flat ({min(mesh.extents):.2g} m thick); a graspable "
            "object needs a volume"
        )
    try:
        volume = abs(mesh.volume) if mesh.is_watertight else mesh.convex_hull.volume
        narrowest = min_width(mesh)
    except Exception as exc:  # scipy's Qhull raises its own error types on degenerate input
        raise ObjectLoadError(f"{where}: degenerate mesh ({type(exc).__name__})") from None
    return volume, narrowest


def _mesh_spec(
    name: str,
    visual: Path,
    collision: Path | None,
    scale: float,
    friction: float,
    mass: float | None,
    extents=None,
    narrowest: float | None = None,
    antipodal: float | None = None,
    rgba=None,
    source: str = "user",
    licence: str = "unknown",
    measured: bool = False,
    parts: int | None = None,
) -> ObjectSpec:
    """Validate a mesh object, then find or make its convex decomposition.

    ``measured`` trusts given extents, narrowest width, mass and convex ``parts`` (see
    read_manifest).
    """
    if visual.suffix.lower() not in MESH_SUFFIXES:
        raise ObjectLoadError(f"{visual}: unsupported mesh type (use .obj or .stl)")
    given = (extents, narrowest, mass, collision)
    measured = measured and all(value is not None for value in given)
    if measured:
        for file in (visual, collision):
            if file is not None and not file.is_file():
                raise ObjectLoadError(f"{file}: file not found")
    else:
        mesh = load_mesh(visual, scale)
        extents = extents or mesh.extents
        if narrowest is None or mass is None:
            volume, narrowest = _solid_measures(mesh, visual)
            mass = mass_from_volume(volume) if mass is None else mass
    assert mass is not None and narrowest is not None
    spec = ObjectSpec(
        name=name,
        shape="mesh",
        mass=mass,
        friction=friction,
        path=str(visual),
        scale=scale,
        rgba=rgba or DEFAULT_MESH_RGBA,
        extents=vector3(extents),
        min_width=narrowest,
        antipodal_fraction=antipodal,
        source=source,
        licence=licence,
    )
    check_fits(spec)  # before decomposing: CoACD on a 10 m cube would take minutes for nothing
    if collision is None:
        collision = cached_decomposition(visual)
    elif not measured:
        load_mesh(collision, scale)
    counted = parts if measured and parts is not None else count_obj_parts(collision)
    return replace(spec, collision_path=str(collision), convex_parts=counted)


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
            friction = float(own.get("value", "")) if own is not None else DEFAULT_FRICTION
        except (TypeError, ValueError):
            raise ObjectLoadError(f"{urdf}: lateral_friction is not a number") from None
    for geometry in root.iter("mesh"):
        file = geometry.get("filename", "")
        if not urdf_mesh_path(urdf, file).is_file():
            raise ObjectLoadError(f"{urdf}: references a missing mesh '{file}'")
    for mass in root.iterfind(".//inertial/mass"):
        try:
            value = float(mass.get("value", ""))
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise ObjectLoadError(
                f"{urdf}: mass must be a number above 0 (a massless link never moves), "
                f"got '{mass.get('value')}'"
            )
    collision = urdf_collision_mesh(urdf, root, scale)
    _, narrowest = _solid_measures(collision, urdf)
    collision_files = [
        urdf_mesh_path(urdf, g.get("filename", ""))
        for g in root.iterfind(".//collision/geometry/mesh")
    ]
    spec = ObjectSpec(
        name=name,
        shape="urdf",
        mass=_urdf_loaded_mass(urdf, scale),
        friction=friction,
        path=str(urdf),
        scale=scale,
        extents=vector3(collision.extents),
        min_width=narrowest,
        convex_parts=sum(count_obj_parts(p) for p in collision_files) or 1,
        source=f"user URDF {urdf.name}",
        licence="unknown",
    )
    return spec


def urdf_mesh_path(urdf: Path, filename: str) -> Path:
    """A mesh a URDF names (``package://`` dropped), relative to the URDF's folder."""
    return urdf.parent / filename.removeprefix("package://")


def _urdf_loaded_mass(urdf: Path, scale: float) -> float:
    """Load a URDF once in a private PyBullet client; its base mass (kg)."""
    with c_output_silenced():
        client = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        with c_output_silenced():
            body = client.loadURDF(str(urdf), globalScaling=scale)
        mass = float(client.getDynamicsInfo(body, -1)[0])
    except pybullet.error as exc:
        raise ObjectLoadError(f"{urdf}: PyBullet cannot load it ({exc})") from None
    finally:
        client.disconnect()
    if mass <= 0:
        raise ObjectLoadError(f"{urdf}: the base link has no mass, so it would never move")
    return mass


def urdf_collision_mesh(
    urdf: Path, root: ElementTree.Element | None = None, scale: float = 1.0
) -> trimesh.Trimesh:
    """The first link's collision geometry of a URDF as one mesh in the link frame (m).

    Mesh, box, cylinder and sphere geometries are understood; link-local origins are
    ignored, which is exact for the single-link objects graspbench uses.

    Raises:
        ObjectLoadError: If the URDF has no collision geometry or a bad mesh.
    """
    import trimesh  # here, not above: importing it costs a process about a second

    root = ElementTree.parse(urdf).getroot() if root is None else root
    geometry = root.find(".//collision/geometry")
    shape = geometry[0] if geometry is not None and len(geometry) else None
    if shape is None:
        raise ObjectLoadError(f"{urdf}: the URDF has no collision geometry")

    def numbers(attribute: str, count: int, default: str = "") -> list[float]:
        try:
            values = [float(x) for x in shape.get(attribute, default).split()]
        except ValueError:
            values = []
        if len(values) != count or not all(math.isfinite(v) and v > 0 for v in values):
            raise ObjectLoadError(
                f"{urdf}: <{shape.tag} {attribute}> needs {count} positive number(s)"
            )
        return values

    if shape.tag == "mesh":
        path = urdf_mesh_path(urdf, shape.get("filename", ""))
        return load_mesh(path, numbers("scale", 3, "1 1 1")[0] * scale)
    if shape.tag == "box":
        return trimesh.creation.box(np.asarray(numbers("size", 3)) * scale)
    if shape.tag == "cylinder":
        (radius,), (length,) = numbers("radius", 1), numbers("length", 1)
        return trimesh.creation.cylinder(radius * scale, length * scale)
    if shape.tag == "sphere":
        return trimesh.creation.icosphere(radius=numbers("radius", 1)[0] * scale)
    raise ObjectLoadError(f"{urdf}: unsupported collision geometry <{shape.tag}>")


def _check_unique(specs, where) -> None:
    seen = set()
    for spec in specs:
        if spec.name in seen:
            raise ObjectLoadError(f"{where}: two objects are called '{spec.name}'")
        seen.add(spec.name)


def check_fits(spec: ObjectSpec) -> None:
    """Raise if an object can never fit the gripper or the workspace.

    The gripper needs some direction in which the object is no wider than its opening;
    the workspace needs the object's largest side to fit.
    """
    where = spec.path or spec.name
    if spec.extents and max(spec.extents) > WORKSPACE_SIZE_M:
        raise ObjectLoadError(
            f"{where}: object '{spec.name}' is {max(spec.extents):.3g} m long and cannot fit "
            f"the {WORKSPACE_SIZE_M} m workspace (are the units metres?)"
        )
    narrowest = spec.narrowest()
    if narrowest is not None and narrowest > MAX_OPENING_M:
        raise ObjectLoadError(
            f"{where}: object '{spec.name}' is at least {narrowest:.3g} m across in "
            f"every direction and can never fit the {MAX_OPENING_M} m gripper opening"
        )


def _folder_specs(folder: Path) -> tuple[ObjectSpec, ...]:
    manifest = folder / MANIFEST
    if manifest.is_file():
        return read_manifest(manifest)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (*MESH_SUFFIXES, ".urdf"))
    urdf_meshes = {m for p in files if p.suffix.lower() == ".urdf" for m in urdf_meshes_of(p)}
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


def urdf_meshes_of(urdf: Path) -> set[Path]:
    """The resolved mesh files a URDF references (none if it cannot be parsed)."""
    try:
        meshes = list(ElementTree.parse(urdf).getroot().iter("mesh"))
    except (ElementTree.ParseError, OSError):
        return set()  # reported properly when the URDF itself is validated
    return {urdf_mesh_path(urdf, m.get("filename", "")).resolve() for m in meshes}


@functools.lru_cache(maxsize=len(SHIPPED_SETS))
def _shipped_specs(manifest: Path, mtime_ns: int, size: int) -> tuple[ObjectSpec, ...]:
    """A shipped set's specs, read once per process (and again if its manifest changes)."""
    return read_manifest(manifest, measured=True)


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
        stamp = manifest.stat()
        specs = _shipped_specs(manifest, stamp.st_mtime_ns, stamp.st_size)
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


def shipped_set_size(name: str) -> int:
    """Objects in a shipped set (or ``primitives``), from its manifest's rows, unvalidated.

    Raises:
        UnknownObjectSetError: A name that is no shipped set.
    """
    if name == "primitives":
        return len(PRIMITIVES)
    if name not in SHIPPED_SETS:
        raise UnknownObjectSetError(
            f"unknown object set '{name}': valid names are {', '.join(SET_NAMES)}"
        )
    with open(objects_root() / name / MANIFEST, newline="") as handle:
        return sum(1 for _ in csv.DictReader(handle))


def object_set_digest(name_or_folder: str | Path) -> str:
    """A short hash of an object set's files (its folder's, or the primitives' specs).

    Two installations whose digests differ build different scenes from the same seed (a
    run's ``config.json`` records it, so a replay can say why it cannot reproduce a run).
    It reads the files once and validates nothing: the set was validated when it loaded.
    Files a manifest takes from pybullet_data are covered by the recorded pybullet version.
    """
    digest = hashlib.sha256()
    key = str(name_or_folder)
    if key == "primitives":
        digest.update(repr(PRIMITIVES).encode())
    else:
        folder = objects_root() / key if key in SHIPPED_SETS else Path(key)
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            digest.update(path.relative_to(folder).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:DIGEST_CHARS]
