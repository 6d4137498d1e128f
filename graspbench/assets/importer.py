"""Offline importer of third-party meshes into a shipped object set under ``objects/``.

``graspbench objects import SRC [SRC ...] --set NAME`` turns folders of meshes (``.obj`` or
``.stl``) or single-link URDFs into graspbench's own format: per object a visual mesh in
metres centred on its centre of mass, graspbench's convex decomposition of that visual mesh
(CoACD, as for the recipe sets: the collision meshes that come with published sets are often
one or two hulls, so a bowl would collide as a solid), a URDF, and a row of ``manifest.csv``
with mass, friction, measured geometry, source and licence. Every object then goes through
the object check (it rests, fits the gripper, and an oracle grasp lifts it); objects that
fail are left out and listed with the reason in the set's ``README.md``.

Like ``objects build`` it runs CoACD, which takes seconds to minutes per object, so it is
never run by CI. It can be rerun: an object whose visual mesh is unchanged keeps its
decomposition.
"""

from __future__ import annotations

import math
import re
import sys
import xml.etree.ElementTree as ElementTree
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from graspbench.assets import MASS_RULES, SCALE_RULES
from graspbench.assets.build import write_object_urdf
from graspbench.assets.check import check_object
from graspbench.assets.meshes import (
    MESH_SUFFIXES,
    antipodal_fraction,
    count_obj_parts,
    decompose_to,
    load_mesh,
    min_width,
    obj_text,
)
from graspbench.errors import GraspbenchError
from graspbench.outputs import write_text_atomically
from graspbench.sim.gripper import MAX_OPENING_M
from graspbench.sim.objects import DEFAULT_FRICTION, ObjectLoadError, ObjectSpec
from graspbench.sim.objectsets import (
    MANIFEST,
    check_fits,
    mass_from_volume,
    objects_root,
    urdf_mesh_path,
    urdf_meshes_of,
    write_manifest,
)
from graspbench.sim.world import vector3

EGAD_MIN_TO_MAX = 0.8
"""EGAD's rule: after scaling the largest extent of the oriented bounding box to the
gripper's opening, an object whose smallest extent exceeds this share of the opening is
scaled down until it equals it (EGAD's ``prepare_meshes.py``)."""
EGAD_CELL = re.compile(r"^([A-G])([0-6])$")
"""EGAD evaluation objects are named by grid cell: difficulty A-G, complexity 0-6."""
PALETTE = (
    (0.80, 0.35, 0.25, 1.0),
    (0.30, 0.55, 0.80, 1.0),
    (0.35, 0.70, 0.35, 1.0),
    (0.85, 0.70, 0.25, 1.0),
    (0.60, 0.40, 0.70, 1.0),
    (0.30, 0.70, 0.70, 1.0),
    (0.75, 0.50, 0.40, 1.0),
    (0.55, 0.55, 0.60, 1.0),
)
"""Colours given to imported objects in turn (published sets carry textures, not colours)."""
NAME_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")


class ObjectImportError(GraspbenchError, ValueError):
    """Bad importer input: a missing folder, an unknown rule, a clash of object names."""


@dataclass(frozen=True)
class Source:
    """One object found in a source folder.

    Attributes:
        name: Object name in the new set (file stem, with the folder's prefix).
        mesh: The visual mesh file.
        urdf: The URDF that referenced it, if the object came as a URDF.
        mass: Mass the source gives (kg), if any.
        friction: Lateral friction the source gives, if any.
        nominal_scale: Its folder's manifest scale, if the folder names one.
    """

    name: str
    mesh: Path
    urdf: Path | None = None
    mass: float | None = None
    friction: float | None = None
    nominal_scale: float | None = None


@dataclass(frozen=True)
class SourceFolder:
    """A source folder as given on the command line: ``FOLDER[=PREFIX][@SCALE]``.

    Attributes:
        folder: The folder.
        prefix: Put before its object names, to keep names unique across folders.
        nominal_scale: Manifest scale of its objects, overriding the settings' one.
    """

    folder: Path
    prefix: str = ""
    nominal_scale: float | None = None

    def __str__(self) -> str:
        text = self.folder.as_posix() + (f"={self.prefix}" if self.prefix else "")
        return text + (f"@{self.nominal_scale:g}" if self.nominal_scale is not None else "")


@dataclass(frozen=True)
class ImportSettings:
    """How ``objects import`` turns source files into a set.

    Attributes:
        set_name: Folder name of the new set under ``objects/``.
        scale: Factor applied to every source mesh first (0.001 for millimetres).
        scale_rule: ``none``, or ``egad``: scale each mesh so that the largest extent of its
            oriented bounding box equals the gripper's opening, then shrink it until its
            smallest extent is at most 0.8 of the opening.
        mass_rule: ``source`` keeps a URDF's own mass and derives the others from the
            volume; ``density`` derives every mass from the volume.
        friction: Lateral friction; None keeps a URDF's own and gives the others
            DEFAULT_FRICTION.
        source: Provenance written into every row; ``{file}`` is replaced by the source
            file's name.
        licence: Licence written into every row.
        nominal_scale: The manifest's ``scale`` of every object, at which it is checked:
            the largest its protocols draw (VGN's packed scenes scale the published meshes
            by 0.7-0.8, so an object that only fits the gripper that small still serves
            there). A protocol's ``scale_min``/``scale_max`` are relative to it.
        workers: Decompositions run at once (each in its own process).
    """

    set_name: str
    scale: float = 1.0
    scale_rule: str = "none"
    mass_rule: str = "source"
    friction: float | None = None
    source: str = "{file}"
    licence: str = "unknown"
    nominal_scale: float = 1.0
    workers: int = 1


@dataclass(frozen=True)
class Imported:
    """The outcome of importing one object: its spec, or why it was left out."""

    name: str
    spec: ObjectSpec | None
    reason: str = ""
    extra: tuple[tuple[str, str], ...] = ()


def parse_source_argument(text: str) -> SourceFolder:
    """``FOLDER[=PREFIX][@SCALE]`` as a SourceFolder.

    Raises:
        ObjectImportError: If SCALE is not a positive number.
    """
    text, at, scale_text = text.rpartition("@") if "@" in text else (text, "", "")
    folder, _, prefix = text.partition("=")
    scale = None
    if at:
        try:
            scale = float(scale_text)
        except ValueError:
            scale = math.nan
        if not (math.isfinite(scale) and scale > 0):
            raise ObjectImportError(f"'{scale_text}' after @ must be a scale above 0")
    return SourceFolder(Path(folder), prefix, scale)


def find_sources(where: SourceFolder) -> list[Source]:
    """The objects of a folder: each URDF, and each mesh that no URDF references.

    Raises:
        ObjectImportError: If the folder does not exist or holds no objects.
    """
    folder, prefix = where.folder, where.prefix
    if not folder.is_dir():
        raise ObjectImportError(f"{folder}: no such folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (*MESH_SUFFIXES, ".urdf"))
    sources: list[Source] = []
    referenced: set[Path] = set()
    for urdf in (p for p in files if p.suffix.lower() == ".urdf"):
        sources.append(_urdf_source(urdf, prefix))
        referenced |= urdf_meshes_of(urdf)
    for mesh in (p for p in files if p.suffix.lower() in MESH_SUFFIXES):
        if mesh.resolve() not in referenced:
            sources.append(Source(name=_safe_name(prefix + mesh.stem), mesh=mesh))
    if not sources:
        raise ObjectImportError(f"{folder}: holds no .obj, .stl or .urdf files")
    return sorted(
        (replace(s, nominal_scale=where.nominal_scale) for s in sources), key=lambda s: s.name
    )


def _safe_name(text: str) -> str:
    return NAME_UNSAFE.sub("_", text)


def _urdf_source(urdf: Path, prefix: str) -> Source:
    """A URDF object: its visual mesh (the collision mesh if it has none), mass, friction."""
    name = _safe_name(prefix + urdf.stem)
    try:
        root = ElementTree.parse(urdf).getroot()
    except (ElementTree.ParseError, OSError) as exc:
        raise ObjectImportError(f"{urdf}: unreadable URDF ({exc})") from None
    mesh = root.find(".//visual/geometry/mesh")
    if mesh is None:
        mesh = root.find(".//collision/geometry/mesh")
    if mesh is None:
        raise ObjectImportError(f"{urdf}: the URDF references no mesh")
    mass_element = root.find(".//inertial/mass")
    friction_element = root.find(".//contact/lateral_friction")
    return Source(
        name=name,
        mesh=urdf_mesh_path(urdf, mesh.get("filename", "")),
        urdf=urdf,
        mass=_number(mass_element),
        friction=_number(friction_element),
    )


def _number(element: ElementTree.Element | None) -> float | None:
    if element is None:
        return None
    try:
        value = float(element.get("value", ""))
    except ValueError:
        return None
    return value if math.isfinite(value) and value > 0 else None


def egad_scale(mesh: trimesh.Trimesh, opening: float = MAX_OPENING_M) -> float:
    """EGAD's scale factor for a gripper of maximum ``opening`` (m).

    The largest extent of the mesh's oriented bounding box becomes ``opening``; if the
    smallest extent would then exceed EGAD_MIN_TO_MAX x ``opening``, the factor shrinks so
    that it equals it.
    """
    extents = np.sort(mesh.bounding_box_oriented.primitive.extents)
    factor = opening / extents[-1]
    if extents[0] * factor > EGAD_MIN_TO_MAX * opening:
        factor = EGAD_MIN_TO_MAX * opening / extents[0]
    return float(factor)


def egad_cell(name: str) -> tuple[tuple[str, str], ...]:
    """EGAD's grid cell of an object named like ``D3``: (difficulty, complexity) columns."""
    match = EGAD_CELL.match(name)
    if match is None:
        return ()
    return (("difficulty", match.group(1)), ("complexity", match.group(2)))


def prepared_mesh(source: Source, settings: ImportSettings) -> trimesh.Trimesh:
    """The source mesh in metres, scaled by the settings' rule, centred on its centre of mass.

    Raises:
        ObjectLoadError: For a mesh that cannot be read or has no volume.
    """
    mesh = load_mesh(source.mesh, settings.scale)
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    if settings.scale_rule == "egad":
        mesh.apply_scale(egad_scale(mesh))
    solid = mesh if mesh.is_watertight and mesh.volume > 0 else mesh.convex_hull
    if solid.volume <= 0:
        raise ObjectLoadError(f"{source.mesh}: the mesh encloses no volume")
    mesh.apply_translation(-solid.center_mass)
    return mesh


def import_object(source: Source, index: int, folder: Path, settings: ImportSettings) -> Imported:
    """Write one object's files into ``folder`` and describe it (decomposition included).

    Objects that cannot be read, fit the workspace or be decomposed come back with a reason
    instead of a spec; nothing is raised for them.
    """
    nominal = source.nominal_scale or settings.nominal_scale
    try:
        mesh = prepared_mesh(source, settings)
        solid = mesh if mesh.is_watertight else mesh.convex_hull
        volume = abs(float(solid.volume))
        mass = (
            source.mass
            if settings.mass_rule == "source" and source.mass is not None
            else mass_from_volume(volume * nominal**3)
        )
        friction = settings.friction
        if friction is None:
            friction = source.friction if source.friction is not None else DEFAULT_FRICTION
        visual = folder / f"{source.name}.obj"
        collision = folder / f"{source.name}_collision.obj"
        spec = ObjectSpec(
            name=source.name,
            shape="mesh",
            mass=mass,
            friction=friction,
            path=str(visual),
            collision_path=str(collision),
            rgba=PALETTE[index % len(PALETTE)],
            extents=vector3(mesh.extents),
            min_width=min_width(mesh),
            source=settings.source.format(file=source.mesh.name),
            licence=settings.licence,
        )
        spec = spec.scaled(nominal)
        check_fits(spec)
        text = obj_text([(mesh.vertices, mesh.faces)])
        changed = not visual.is_file() or visual.read_text() != text
        if changed:
            write_text_atomically(visual, text)
        if changed or not collision.is_file():
            decompose_to(mesh, collision, source=source.mesh)
        inertia = np.diag(solid.moment_inertia) * (mass / max(volume, 1e-12))
        write_object_urdf(
            folder / f"{source.name}.urdf",
            spec,
            inertia_diagonal=(float(inertia[0]), float(inertia[1]), float(inertia[2])),
        )
        spec = replace(
            spec,
            convex_parts=count_obj_parts(collision),
            antipodal_fraction=antipodal_fraction(
                mesh.copy().apply_scale(nominal), np.random.default_rng(0)
            ),
        )
    except ObjectLoadError as exc:
        return Imported(source.name, None, reason=str(exc))
    extra = egad_cell(source.name) if settings.scale_rule == "egad" else ()
    return Imported(source.name, spec, extra=extra)


def import_set(
    sources: Sequence[SourceFolder], settings: ImportSettings, root: Path | None = None
) -> Path:
    """Import every object of the source folders into ``root/settings.set_name``.

    Args:
        sources: The source folders.
        settings: Scaling, mass, friction and provenance rules.
        root: Folder holding the sets (default: the shipped ``objects/``).

    Returns:
        The new set's manifest.

    Raises:
        ObjectImportError: For bad settings, a missing folder or two objects of one name.
    """
    if settings.scale_rule not in SCALE_RULES:
        raise ObjectImportError(f"unknown scale rule '{settings.scale_rule}': use {SCALE_RULES}")
    if settings.mass_rule not in MASS_RULES:
        raise ObjectImportError(f"unknown mass rule '{settings.mass_rule}': use {MASS_RULES}")
    for key in ("scale", "nominal_scale"):
        if not getattr(settings, key) > 0:
            raise ObjectImportError(f"--{key.replace('_', '-')} must be above 0")
    found = [s for where in sources for s in find_sources(where)]
    names = [s.name for s in found]
    clashes = sorted({n for n in names if names.count(n) > 1})
    if clashes:
        raise ObjectImportError(
            f"two source objects are called {', '.join(clashes[:5])}: give each folder a "
            "prefix (FOLDER=PREFIX)"
        )
    folder = (root or objects_root()) / settings.set_name
    folder.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(max_workers=max(1, settings.workers)) as pool:
        jobs = [
            pool.submit(import_object, source, index, folder, settings)
            for index, source in enumerate(found)
        ]
        imported = []
        for done, job in enumerate(jobs, start=1):
            imported.append(job.result())
            _progress(done, len(jobs), f"prepared {imported[-1].name}")
    kept: list[Imported] = []
    left_out: list[Imported] = []
    for done, item in enumerate(imported, start=1):
        if item.spec is not None:
            result = check_object(item.spec)
            if result.passed:
                kept.append(item)
            else:
                item = replace(item, spec=None, reason=f"object check: {result.failure()}")
        if item.spec is None:
            left_out.append(item)
            for stale in folder.glob(f"{item.name}*"):
                if stale.stem in (item.name, f"{item.name}_collision"):
                    stale.unlink()
        _progress(done, len(imported), f"checked {item.name}")
    manifest = folder / MANIFEST
    extra = {item.name: dict(item.extra) for item in kept if item.extra}
    write_manifest(manifest, tuple(i.spec for i in kept if i.spec is not None), extra=extra)
    write_text_atomically(folder / "README.md", set_readme(sources, settings, kept, left_out))
    return manifest


def set_readme(
    sources: Sequence[SourceFolder],
    settings: ImportSettings,
    kept: Sequence[Imported],
    left_out: Sequence[Imported],
) -> str:
    """The generated README of an imported set: provenance, rules and what was left out."""
    command = " ".join(
        [
            "graspbench objects import",
            *(str(where) for where in sources),
            f"--set {settings.set_name}",
            f"--scale {settings.scale:g}",
            f"--scale-rule {settings.scale_rule}",
            f"--mass-rule {settings.mass_rule}",
            f"--nominal-scale {settings.nominal_scale:g}",
            *([f"--friction {settings.friction:g}"] if settings.friction is not None else []),
            f'--source "{settings.source}"',
            f'--licence "{settings.licence}"',
        ]
    )
    lines = [
        f"# objects/{settings.set_name}/",
        "",
        "Generated by `graspbench objects import`; do not edit by hand. Rebuild with:",
        "",
        "```",
        command,
        "```",
        "",
        f"- objects: {len(kept)} imported, {len(left_out)} left out",
        f"- source of every object: {settings.source.format(file='FILE')}",
        f"- licence: {settings.licence}",
        f"- scaling: x{settings.scale:g}, then rule `{settings.scale_rule}`; centred on the "
        "centre of mass",
        f"- mass: rule `{settings.mass_rule}`; friction: "
        + (f"{settings.friction:g}" if settings.friction is not None else "the source's own")
        + f", else {DEFAULT_FRICTION}",
        f"- manifest scale {settings.nominal_scale:g} (the largest its protocols draw; the "
        "object check ran at it)",
        "- collision: graspbench's own CoACD decomposition of the visual mesh "
        "(`NAME_collision.obj`, one `o` group per part)",
        "",
    ]
    if left_out:
        lines += ["## Left out", "", "| object | why |", "| --- | --- |"]
        lines += [f"| {item.name} | {item.reason.replace('|', '/')} |" for item in left_out]
        lines.append("")
    return "\n".join(lines)


def _progress(done: int, total: int, what: str) -> None:
    print(f"  [{done}/{total}] {what}", file=sys.stderr, flush=True)
