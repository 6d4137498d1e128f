"""``objects import``: finding source objects, EGAD's scaling rule, a real import end to end,
and the per-object scale range of VGN's scenes."""

import csv

import numpy as np
import pytest
import trimesh

from graspbench.assets import IMPORTED_SETS
from graspbench.assets.importer import (
    ObjectImportError,
    egad_cell,
    egad_scale,
    find_sources,
    parse_source_argument,
)
from graspbench.assets.meshes import obj_text
from graspbench.protocols.spec import ProtocolError, load_protocol
from graspbench.sim.gripper import MAX_OPENING_M
from graspbench.sim.objects import PRIMITIVES, find_object
from graspbench.sim.objectsets import manifest_extras, object_set, objects_root
from graspbench.sim.scenes import build_scene
from graspbench.sim.world import World

URDF = """<?xml version="1.0"?>
<robot name="{name}"><link name="base_link">
  <contact><lateral_friction value="0.9"/></contact>
  <inertial><mass value="0.25"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>
  </inertial>
  <visual><geometry><mesh filename="{name}_visual.obj"/></geometry></visual>
  <collision><geometry><mesh filename="{name}_collision.obj"/></geometry></collision>
</link></robot>
"""


def write_box(path, extents, offset=(0.0, 0.0, 0.0)):
    box = trimesh.creation.box(extents)
    box.apply_translation(offset)
    path.write_text(obj_text([(box.vertices, box.faces)]))


@pytest.fixture
def source(tmp_path):
    """A folder as published sets come: one URDF with its meshes, and two plain meshes in mm
    (one far too wide for the gripper)."""
    folder = tmp_path / "src"
    folder.mkdir()
    write_box(folder / "brick_visual.obj", (0.06, 0.04, 0.03), offset=(0.01, 0.0, 0.0))
    write_box(folder / "brick_collision.obj", (0.06, 0.04, 0.03))
    (folder / "brick.urdf").write_text(URDF.format(name="brick"))
    write_box(folder / "B1.obj", (50.0, 30.0, 20.0))
    write_box(folder / "slab.obj", (200.0, 190.0, 180.0))
    return folder


def test_sources_are_urdfs_and_unreferenced_meshes(source):
    found = find_sources(parse_source_argument(f"{source}=x_@0.8"))
    assert [s.name for s in found] == ["x_B1", "x_brick", "x_slab"]
    brick = found[1]
    assert brick.mesh.name == "brick_visual.obj" and brick.urdf is not None
    assert (brick.mass, brick.friction, brick.nominal_scale) == (0.25, 0.9, 0.8)
    assert found[0].mass is None and found[0].urdf is None


def test_bad_source_arguments_are_one_line_errors(tmp_path):
    with pytest.raises(ObjectImportError, match="no such folder"):
        find_sources(parse_source_argument(str(tmp_path / "missing")))
    with pytest.raises(ObjectImportError, match="after @"):
        parse_source_argument(f"{tmp_path}@big")
    with pytest.raises(ObjectImportError, match="holds no"):
        find_sources(parse_source_argument(str(tmp_path)))


def test_egad_rule_sets_the_largest_extent_then_caps_the_smallest():
    long_box = trimesh.creation.box((200.0, 100.0, 50.0))
    assert egad_scale(long_box) * 200.0 == pytest.approx(MAX_OPENING_M)
    cube = trimesh.creation.box((100.0, 100.0, 100.0))
    assert egad_scale(cube) * 100.0 == pytest.approx(0.8 * MAX_OPENING_M)
    assert egad_cell("D3") == (("difficulty", "D"), ("complexity", "3"))
    assert egad_cell("brick") == ()


def test_import_writes_a_loadable_set(tmp_path, source, run_cli, monkeypatch):
    monkeypatch.setenv("GRASPBENCH_OBJECTS", str(tmp_path / "objects"))
    result = run_cli(
        "objects", "import", source, "--set", "mine", "--scale", "0.001",
        "--scale-rule", "egad", "--source", "test set: {file}", "--licence", "CC0",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    written = tmp_path / "objects" / "mine"
    specs = {s.name: s for s in object_set(written)}
    # EGAD's rule resizes every mesh, so the 20 cm slab becomes graspable too.
    assert sorted(specs) == ["B1", "brick", "slab"]
    assert max(specs["B1"].extents) == pytest.approx(MAX_OPENING_M, rel=1e-3)
    assert specs["brick"].mass == pytest.approx(0.25)
    assert specs["brick"].friction == pytest.approx(0.9)
    assert specs["B1"].source == "test set: B1.obj" and specs["B1"].licence == "CC0"
    extras = manifest_extras(written / "manifest.csv")
    assert extras["B1"] == {"difficulty": "B", "complexity": "1"} and extras["brick"] == {}
    assert (written / "B1_collision.obj").is_file() and (written / "B1.urdf").is_file()
    assert "graspbench objects import" in (written / "README.md").read_text()


def test_import_without_rescaling_leaves_out_what_cannot_fit(tmp_path, source, monkeypatch):
    from graspbench.assets.importer import ImportSettings, import_set

    monkeypatch.setenv("GRASPBENCH_OBJECTS", str(tmp_path / "objects"))
    settings = ImportSettings(set_name="mine", source="{file}", licence="CC0")
    manifest = import_set([parse_source_argument(str(source))], settings)
    with open(manifest, newline="") as handle:
        rows = {row["name"]: row for row in csv.DictReader(handle)}
    # Taken as metres, the millimetre meshes are 50 m and 200 m long.
    assert sorted(rows) == ["brick"]
    readme = (manifest.parent / "README.md").read_text()
    assert "| slab |" in readme and "| B1 |" in readme and "workspace" in readme
    assert not list(manifest.parent.glob("slab*"))
    # Centred on the centre of mass although the source mesh was not.
    vertices = trimesh.load(manifest.parent / "brick.obj", force="mesh").vertices
    assert np.abs(vertices.mean(axis=0)).max() < 1e-9
    before = (manifest.parent / "brick_collision.obj").stat().st_mtime_ns
    import_set([parse_source_argument(str(source))], settings)
    assert (manifest.parent / "brick_collision.obj").stat().st_mtime_ns == before


def test_scale_range_scales_every_object_keeping_its_mass():
    spec = find_object(PRIMITIVES, "box_long")
    sizes = []
    for scale_range in (None, (0.5, 0.5)):
        world = World()
        try:
            build_scene(world, (spec,), "isolated", 1, np.random.default_rng(3),
                        scale_range=scale_range)  # fmt: skip
            body = next(iter(world.objects))
            sizes.append(max(world.p.getCollisionShapeData(body, -1)[0][3]))
        finally:
            world.close()
    assert sizes[1] == pytest.approx(sizes[0] / 2)
    scaled = spec.scaled(0.5)
    assert scaled.resolved_mass() == pytest.approx(spec.resolved_mass())


def test_vgn_protocols_carry_their_scale_range_and_older_configs_stay_equal(tmp_path):
    packed = load_protocol("vgn-packed")
    assert packed.object_scale() == (0.875, 1.0)
    assert packed.as_dict()["scale_max"] == 1.0
    assert "scale_min" not in load_protocol("pile").as_dict()
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "b"\nkind = "clutter"\nscene = "pile"\nscale_min = 1.2\nscale_max = 1.0\n'
    )
    with pytest.raises(ProtocolError, match="scale_min"):
        load_protocol(str(bad))


def test_grid_table_counts_each_cell_and_its_margins():
    from graspbench.protocols.tables import grid_table

    cells = {"A0": {"d": "A", "c": "0"}, "A1": {"d": "A", "c": "1"}, "B0": {"d": "B", "c": "0"}}
    rows = [
        {"object": "A0", "success": "1"},
        {"object": "A0", "success": "0"},
        {"object": "A1", "success": "1"},
        {"object": "B0", "success": "0"},
        {"object": "other", "success": "1"},
    ]
    lines = grid_table(rows, cells, "d", "c").splitlines()
    assert lines[0] == "| d \\ c | 0 | 1 | all |"
    assert lines[2] == "| A | 1/2 | 1/1 | 2/3 |"
    assert lines[3] == "| B | 0/1 | - | 0/1 |"
    assert lines[4] == "| all | 1/3 | 1/1 | 2/4 |"
    with pytest.raises(ValueError, match="both"):
        grid_table(rows, {}, "d", "c")


@pytest.mark.parametrize("set_name", IMPORTED_SETS)
def test_imported_sets_ship_with_their_provenance(set_name):
    folder = objects_root() / set_name
    specs = object_set(set_name)
    assert specs, set_name
    for spec in specs:
        assert spec.source and "redistributed by" in spec.source
        assert spec.licence and spec.licence != "unknown"
        assert spec.convex_parts >= 1 and spec.collision_path.endswith("_collision.obj")
    readme = (folder / "README.md").read_text()
    # The held-out objects were moved out of vgn-train after its import.
    moved = len(object_set("heldout")) if set_name == "vgn-train" else 0
    assert f"objects: {len(specs) + moved} imported" in readme
    assert "graspbench objects import" in readme


def test_held_out_objects_keep_their_provenance_and_left_every_training_pool():
    held = object_set("heldout")
    assert len(held) == 19
    for spec in held:
        assert spec.source and "redistributed by" in spec.source and spec.licence
    assert not {spec.name for spec in held} & {spec.name for spec in object_set("vgn-train")}


def test_egad_set_carries_its_grid_cells():
    extras = manifest_extras(objects_root() / "egad" / "manifest.csv")
    cells = {(c["difficulty"], c["complexity"]) for c in extras.values()}
    assert {d for d, _ in cells} <= set("ABCDEFG") and {c for _, c in cells} <= set("0123456")
    assert all(f"{d}{c}" in extras for d, c in cells)
    assert len(cells) == len(extras) >= 40
    # EGAD's rule: the largest extent of each mesh's oriented bounding box is the opening.
    from graspbench.assets.meshes import load_mesh

    for spec in object_set("egad")[:5]:
        extents = load_mesh(spec.path, spec.scale).bounding_box_oriented.primitive.extents
        assert max(extents) == pytest.approx(MAX_OPENING_M, rel=0.02) or min(
            extents
        ) == pytest.approx(0.8 * MAX_OPENING_M, rel=0.02)


EVALUATION_SETS = ("household", "adversarial", "egad", "vgn-pile", "vgn-packed", "heldout")
"""The sets protocols evaluate on: no training object may be one of their objects."""
TRAINING_PREFIXES = ("pile_", "packed_")
"""The prefixes ``vgn-train``'s import gave its two sources' objects."""


def _source_name(name: str) -> str:
    for prefix in TRAINING_PREFIXES:
        if name.startswith(prefix):
            return name[len(prefix) :]
    return name


def _file_hash(path: str) -> str:
    import hashlib
    from pathlib import Path

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_vgn_training_objects_are_no_evaluation_object():
    training = object_set("vgn-train")
    assert len(training) >= 380  # pile/train 303 + packed/train 114, less left out and held out
    assert {spec.name[: spec.name.index("_") + 1] for spec in training} == set(TRAINING_PREFIXES)
    names = {_source_name(spec.name) for spec in training}
    meshes = {_file_hash(spec.path) for spec in training}
    for set_name in EVALUATION_SETS:
        evaluation = object_set(set_name)
        assert not meshes & {_file_hash(spec.path) for spec in evaluation}, set_name
        # VGN names its scans; graspbench's own recipe sets reuse common nouns (its
        # procedural banana is no YCB banana), so names are compared within VGN's sets.
        if set_name.startswith("vgn-") or set_name == "heldout":
            assert not names & {_source_name(spec.name) for spec in evaluation}, set_name


def _shape_key(spec) -> tuple:
    """A scale-free description of a mesh: face count and extents over the largest."""
    from graspbench.assets.meshes import load_mesh

    mesh = load_mesh(spec.path, spec.scale)
    extents = np.sort(mesh.extents) / max(mesh.extents)
    return len(mesh.faces), *np.round(extents, 3)


@pytest.mark.slow
def test_vgn_training_shapes_are_no_evaluation_shape_at_any_scale():
    training = {_shape_key(spec) for spec in object_set("vgn-train")}
    for set_name in EVALUATION_SETS:
        evaluation = {_shape_key(spec): spec.name for spec in object_set(set_name)}
        shared = [name for key, name in evaluation.items() if key in training]
        assert not shared, f"{set_name}: {shared}"


GRID_OBJECTS = ("A0", "A1", "B0")
"""EGAD objects of the tiny grid set: two rows, two columns, one empty cell."""


@pytest.fixture
def tiny_egad(tmp_path):
    """A folder set of three EGAD objects, with their manifest rows and grid columns."""
    folder = tmp_path / "egad3"
    folder.mkdir()
    source = objects_root() / "egad"
    with open(source / "manifest.csv", newline="") as handle:
        reader = csv.DictReader(handle)
        fields = reader.fieldnames
        rows = [row for row in reader if row["name"] in GRID_OBJECTS]
    for row in rows:
        for column in ("visual", "collision", "urdf"):
            if row[column]:
                (folder / row[column]).write_bytes((source / row[column]).read_bytes())
    with open(folder / "manifest.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    return folder


def test_the_grid_picture_is_drawn_for_a_run_beside_its_ceiling(tiny_egad, tmp_path, run_cli):
    from graspbench.protocols.ceiling import measure_ceiling
    from graspbench.protocols.compare import grid_of
    from graspbench.protocols.runner import run_protocol

    protocol = load_protocol("egad").with_overrides(objects=str(tiny_egad), trials_per_object=2)
    run_protocol(protocol, "random", tmp_path / "run", progress=False)
    measure_ceiling(protocol, tmp_path / "ceiling", candidates=6, progress=False)
    run = grid_of(tmp_path / "run", "difficulty", "complexity")
    ceiling = grid_of(tmp_path / "ceiling", "difficulty", "complexity")
    for tally in (run, ceiling):
        assert set(tally) == {
            ("A", "0"), ("A", "1"), ("B", "0"), ("A", "all"), ("B", "all"),
            ("all", "0"), ("all", "1"), ("all", "all"),
        }  # fmt: skip
        assert all(tried == 2 for key, (_, tried) in tally.items() if "all" not in key)
        assert tally[("all", "all")][1] == 6
    picture = tmp_path / "grid.png"
    result = run_cli(
        "report", tmp_path / "run", tmp_path / "ceiling",
        "--grid", "difficulty", "complexity", "--grid-picture", picture,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert f"{tmp_path / 'ceiling'}: successes/attempts by difficulty x complexity" in result.stdout
    assert "| B | " in result.stdout and f"grid picture written to {picture}" in result.stdout
    from PIL import Image

    with Image.open(picture) as image:
        width, height = image.size
    assert image.format == "PNG" and width > 2 * height  # two panels side by side
    refused = run_cli("report", tmp_path / "run", "--grid-picture", picture)
    assert refused.returncode == 2 and "--grid-picture needs --grid" in refused.stderr
