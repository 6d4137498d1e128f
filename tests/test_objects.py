import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graspbench.assets.build import generate_mesh, recipe_rng, visual_obj_text
from graspbench.assets.check import check_object
from graspbench.assets.meshes import antipodal_fraction
from graspbench.assets.recipes import ADVERSARIAL, HOUSEHOLD
from graspbench.sim.objects import ObjectLoadError, ObjectSpec
from graspbench.sim.objectsets import (
    SHIPPED_SETS,
    UnknownObjectSetError,
    object_set,
    objects_root,
    read_manifest,
)
from graspbench.sim.scenes import build_scene
from graspbench.sim.world import World

BOX_OBJ = """v -0.02 -0.015 -0.01
v 0.02 -0.015 -0.01
v 0.02 0.015 -0.01
v -0.02 0.015 -0.01
v -0.02 -0.015 0.01
v 0.02 -0.015 0.01
v 0.02 0.015 0.01
v -0.02 0.015 0.01
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
"""


def scaled_box(factor):
    lines = []
    for line in BOX_OBJ.splitlines():
        if line.startswith("v "):
            xyz = [float(x) * factor for x in line.split()[1:]]
            line = "v " + " ".join(f"{x:.6f}" for x in xyz)
        lines.append(line)
    return "\n".join(lines) + "\n"


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPBENCH_CACHE", str(tmp_path / "cache"))


def test_shipped_sets_have_the_promised_sizes():
    assert len(object_set("household")) >= 18
    assert len(object_set("adversarial")) >= 10
    assert len(object_set("train")) >= 100


@pytest.mark.parametrize("set_name", ["household", "adversarial"])
def test_every_evaluation_object_loads_and_comes_to_rest(set_name):
    world = World()
    try:
        for index, spec in enumerate(object_set(set_name)):
            world.reset()
            placed = build_scene(world, (spec,), "isolated", 1, np.random.default_rng(index))
            assert len(placed) == 1 and world.objects_at_rest(), spec.name
            assert spec.convex_parts >= 1 and 0.0 <= spec.antipodal_fraction <= 1.0
            assert 0.02 <= spec.mass <= 0.5, spec.name
    finally:
        world.close()


def test_every_training_object_loads_and_comes_to_rest():
    world = World()
    try:
        for index, spec in enumerate(object_set("train")):
            world.reset()
            build_scene(world, (spec,), "isolated", 1, np.random.default_rng(index))
            assert len(world.objects) == 1 and world.objects_at_rest(), spec.name
    finally:
        world.close()


def test_training_pool_is_disjoint_from_the_evaluation_sets():
    def digests(name):
        return {hashlib.sha256(open(s.path, "rb").read()).hexdigest() for s in object_set(name)}

    evaluation = digests("household") | digests("adversarial")
    train = object_set("train")
    assert not digests("train") & evaluation
    names = {s.name for s in object_set("household")} | {s.name for s in object_set("adversarial")}
    assert not names & {s.name for s in train}
    random_blocks = [s for s in train if s.name.startswith("random_urdf_")]
    assert random_blocks and not any(s.name.endswith("0") for s in random_blocks)


def test_adversarial_objects_have_fewer_antipodal_pairs():
    household = np.mean([s.antipodal_fraction for s in object_set("household")])
    adversarial = np.mean([s.antipodal_fraction for s in object_set("adversarial")])
    assert adversarial < household - 0.2


@pytest.mark.parametrize(
    "family,recipes,index",
    [("household", HOUSEHOLD, 0), ("household", HOUSEHOLD, 15), ("adversarial", ADVERSARIAL, 8)],
)
def test_generator_reproduces_the_shipped_meshes_byte_for_byte(tmp_path, family, recipes, index):
    recipe = recipes[index]
    out = tmp_path / "again.obj"
    visual_obj_text(generate_mesh(recipe, recipe_rng(family, index, 0)), out)
    shipped = objects_root() / family / f"{recipe.name}.obj"
    assert out.read_bytes() == shipped.read_bytes()


def test_generator_variants_differ_from_the_evaluation_object(tmp_path):
    a = generate_mesh(HOUSEHOLD[2], recipe_rng("household", 2, 0))
    b = generate_mesh(HOUSEHOLD[2], recipe_rng("household", 2, 1))
    assert not np.allclose(a.extents, b.extents)


def test_antipodal_fraction_of_simple_shapes():
    import trimesh

    rng = np.random.default_rng(0)
    assert antipodal_fraction(trimesh.creation.box((0.05, 0.05, 0.05)), rng) == 1.0
    # A 12 cm cube has no parallel faces within the 8.5 cm opening.
    assert antipodal_fraction(trimesh.creation.box((0.12, 0.12, 0.12)), rng) == 0.0


def test_user_mesh_folder_is_decomposed_once_and_cached(tmp_path, capfd):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "block.obj").write_text(scaled_box(1.5))  # 6 x 4.5 x 3 cm
    specs = object_set(folder)
    assert [s.name for s in specs] == ["block"]
    assert "decomposing" in capfd.readouterr().err
    assert specs[0].collision_path.startswith(str(tmp_path / "cache"))
    assert specs[0].mass == pytest.approx(6 * 4.5 * 3 * 1e-6 * 500, rel=0.01)
    object_set(folder)
    assert "decomposing" not in capfd.readouterr().err
    result = check_object(specs[0])
    assert result.passed and result.rests and result.grasp_found


def test_user_manifest_sets_mass_friction_and_scale(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "block.obj").write_text(scaled_box(10.0))  # authored in centimetres x 10
    (folder / "manifest.csv").write_text(
        "name,visual,collision,mass_kg,friction,scale\nbrick,block.obj,block.obj,0.3,0.9,0.1\n"
    )
    (spec,) = object_set(folder)
    assert (spec.name, spec.mass, spec.friction, spec.scale) == ("brick", 0.3, 0.9, 0.1)
    assert spec.extents == pytest.approx((0.04, 0.03, 0.02))


URDF = (
    "<robot name='u'><link name='u'><inertial><mass value='0.1'/><inertia ixx='1e-4' "
    "iyy='1e-4' izz='1e-4' ixy='0' ixz='0' iyz='0'/></inertial><collision><geometry>"
    "{geometry}</geometry></collision></link></robot>"
)

BAD_FILES = [
    ("empty.obj", "", "empty file"),
    ("garbage.obj", "\x00\x01 not a mesh \xff" * 20, "no faces|not a readable mesh"),
    ("points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
    ("nan.obj", BOX_OBJ.replace("v 0.02 0.015 0.01", "v nan 0.015 0.01"), "non-finite"),
    ("huge.obj", scaled_box(250.0), "cannot fit the 0.3 m workspace"),
    ("bad.urdf", "<robot name='x'><link name='a'>", "malformed URDF"),
    (
        "missing.urdf",
        "<robot name='x'><link name='a'><visual><geometry><mesh filename='gone.obj'/>"
        "</geometry></visual></link></robot>",
        "missing mesh 'gone.obj'",
    ),
    ("flat.obj", "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nf 1 2 3\n", "flat"),
    ("garbage.stl", "\x00\x01 definitely not an STL " * 10, "not a readable mesh"),
    ("short_box.urdf", URDF.format(geometry="<box size='0.05 0.05'/>"), "needs 3 positive"),
    (
        "no_mass.urdf",
        URDF.format(geometry="<box size='0.05 0.05 0.05'/>").replace("value='0.1'", "value='abc'"),
        "mass must be a number above 0",
    ),
    (
        "weightless.urdf",
        URDF.format(geometry="<box size='0.05 0.05 0.05'/>").replace("value='0.1'", "value='0'"),
        "mass must be a number above 0",
    ),
]


@pytest.mark.parametrize("file_name,content,message", BAD_FILES)
def test_bad_object_files_are_named_errors(tmp_path, file_name, content, message):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / file_name).write_bytes(content.encode("latin-1"))
    with pytest.raises(ObjectLoadError, match=message) as error:
        object_set(folder)
    assert file_name in str(error.value)


def test_object_wider_than_the_gripper_every_way_is_an_error(tmp_path):
    folder = tmp_path / "bad"
    folder.mkdir()
    # A 12 x 9 x 9 cm brick: no side fits the 8.5 cm opening.
    obj = BOX_OBJ.replace("0.02", "0.06").replace("0.015", "0.045").replace("0.01", "0.045")
    (folder / "brick.obj").write_text(obj)
    with pytest.raises(ObjectLoadError, match="never fit the 0.085 m gripper"):
        object_set(folder)


def test_unknown_set_lists_valid_names(tmp_path):
    with pytest.raises(UnknownObjectSetError, match="household, adversarial, train"):
        object_set("kitchen")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UnknownObjectSetError, match="holds no .obj, .stl or .urdf"):
        object_set(empty)


def test_missing_mesh_in_a_spec_names_the_file(tmp_path):
    from graspbench.sim.objects import load_object

    world = World()
    try:
        ghost = ObjectSpec("ghost", "mesh", mass=0.1, path=str(tmp_path / "ghost.obj"))
        with pytest.raises(ObjectLoadError, match="ghost.obj"):
            load_object(world.p, ghost, (0, 0, 0.1))
    finally:
        world.close()


def test_cli_lists_a_set(run_cli):
    result = run_cli("objects", "list", "adversarial")
    assert result.returncode == 0
    assert result.stdout.split() == [s.name for s in object_set("adversarial")]


def test_cli_lists_every_set_with_its_size(run_cli):
    from graspbench.sim.objectsets import SET_NAMES

    result = run_cli("objects", "list")
    assert result.returncode == 0, result.stderr
    listed = {line.split()[0]: int(line.split()[1]) for line in result.stdout.splitlines()}
    assert list(listed) == list(SET_NAMES)
    for name in ("adversarial", "vgn-train"):
        assert listed[name] == len(object_set(name))
    assert "vgn-train" in result.stdout and "imported (objects import)" in result.stdout


def test_cli_bad_folder_is_one_line_and_exit_2(tmp_path, run_cli):
    (tmp_path / "empty.stl").write_bytes(b"")
    result = run_cli("objects", "check", str(tmp_path))
    assert result.returncode == 2 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "empty.stl: empty file" in lines[0]


def test_cli_check_prints_the_table(tmp_path, run_cli):
    (tmp_path / "block.obj").write_text(BOX_OBJ)
    result = run_cli("objects", "check", str(tmp_path), "--seed", "1")
    assert result.returncode == 0, result.stderr
    header, row, summary = result.stdout.strip().splitlines()
    assert "antipodal" in header and row.startswith("block") and "yes" in row
    assert summary.startswith("1/1 objects passed")


LARGE_SETS = ("train", "vgn-train")


@pytest.mark.parametrize(
    "set_name",
    [pytest.param(s, marks=pytest.mark.slow) if s in LARGE_SETS else s for s in SHIPPED_SETS],
)
def test_a_shipped_set_read_from_its_measures_equals_a_read_mesh_by_mesh(set_name):
    manifest = objects_root() / set_name / "manifest.csv"
    assert read_manifest(manifest, measured=True) == read_manifest(manifest)


MEASURED_HEADER = (
    "name,visual,collision,mass_kg,extent_x_m,extent_y_m,extent_z_m,min_width_m,convex_parts\n"
)


def test_a_measured_read_trusts_the_numbers_but_not_missing_files(tmp_path):
    (tmp_path / "block.obj").write_text("\x00 not a mesh " * 20)
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(MEASURED_HEADER + "brick,block.obj,block.obj,0.1,0.04,0.03,0.02,0.03,3\n")
    (spec,) = read_manifest(manifest, measured=True)
    assert (spec.mass, spec.extents, spec.min_width, spec.convex_parts) == (
        0.1,
        (0.04, 0.03, 0.02),
        0.03,
        3,
    )
    with pytest.raises(ObjectLoadError, match="no faces|not a readable mesh"):
        read_manifest(manifest)
    manifest.write_text(MEASURED_HEADER + "brick,block.obj,block.obj,0.1,0.04,0.03,0.02,0.03,2.5\n")
    with pytest.raises(ObjectLoadError, match="line 2: convex_parts must be a whole number"):
        read_manifest(manifest, measured=True)
    manifest.write_text(MEASURED_HEADER + "brick,block.obj,gone.obj,0.1,0.04,0.03,0.02,0.03,3\n")
    with pytest.raises(ObjectLoadError, match="gone.obj: file not found"):
        read_manifest(manifest, measured=True)


@pytest.mark.slow
@pytest.mark.parametrize("set_name", SHIPPED_SETS)
def test_shipped_sets_pass_the_object_check(set_name):
    failed = [r.name for r in map(check_object, object_set(set_name)) if not r.passed]
    assert failed == []


def test_urdf_folder_keeps_the_urdfs_friction(tmp_path):
    import shutil

    import pybullet_data

    data = pybullet_data.getDataPath()
    shutil.copy(f"{data}/cube_small.urdf", tmp_path / "cube_small.urdf")
    shutil.copy(f"{data}/cube.obj", tmp_path / "cube.obj")
    (spec,) = object_set(tmp_path)  # cube.obj is the URDF's mesh, not an object of its own
    assert spec.name == "cube_small" and spec.shape == "urdf" and spec.friction == 1.0
    world = World()
    try:
        placed = build_scene(world, (spec,), "isolated", 1, np.random.default_rng(0))
        assert placed[0].name == "cube_small"
    finally:
        world.close()


def test_urdf_with_primitive_geometry_is_checked(tmp_path):
    (tmp_path / "brick.urdf").write_text(
        "<robot name='brick'><link name='brick'>"
        "<inertial><mass value='0.1'/><inertia ixx='1e-4' iyy='1e-4' izz='1e-4' ixy='0' "
        "ixz='0' iyz='0'/></inertial>"
        "<collision><geometry><box size='0.06 0.04 0.03'/></geometry></collision>"
        "<visual><geometry><box size='0.06 0.04 0.03'/></geometry></visual>"
        "</link></robot>"
    )
    (spec,) = object_set(tmp_path)
    assert spec.extents == pytest.approx((0.06, 0.04, 0.03))
    assert check_object(spec).passed


def test_a_thin_bar_stored_diagonally_still_fits_the_gripper(tmp_path):
    import trimesh

    from graspbench.assets.meshes import write_obj

    bar = trimesh.creation.box((0.22, 0.015, 0.015))
    bar.apply_transform(trimesh.transformations.rotation_matrix(0.955, (1, -1, 0)))
    bar.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, (0, 0, 1)))
    assert min(bar.extents) > 0.085  # every side of its bounding box is too wide
    write_obj(tmp_path / "bar.obj", [(bar.vertices, bar.faces)])
    (spec,) = object_set(tmp_path)
    assert spec.narrowest() == pytest.approx(0.015, abs=1e-4)


@pytest.mark.parametrize(
    "row,message",
    [
        ("b,block.obj,0.1,0.6,0,", "'scale' must be above 0"),
        ("b,block.obj,0,0.6,1,", "'mass_kg' must be above 0"),
        ("b,block.obj,0.1,-0.2,1,", "'friction' must be at least 0"),
        ("b,block.obj,0.1,0.6,1,red green blue one", "'rgba' needs four numbers"),
        ("b,block.obj,heavy,0.6,1,", "'mass_kg' is not a number: 'heavy'"),
        ("b,gone.obj,0.1,0.6,1,", "gone.obj: file not found"),
    ],
)
def test_bad_manifest_rows_are_named_errors(tmp_path, row, message):
    (tmp_path / "block.obj").write_text(BOX_OBJ)
    (tmp_path / "manifest.csv").write_text(f"name,visual,mass_kg,friction,scale,rgba\n{row}\n")
    with pytest.raises(ObjectLoadError, match=message) as error:
        object_set(tmp_path)
    assert "manifest.csv line 2" in str(error.value) or "gone.obj" in str(error.value)


def test_a_folder_named_like_a_mesh_is_an_error(tmp_path):
    (tmp_path / "block.obj").mkdir()
    (tmp_path / "manifest.csv").write_text("name,visual\nb,block.obj\n")
    with pytest.raises(ObjectLoadError, match="is a folder, not a mesh file"):
        object_set(tmp_path)


def test_an_object_too_large_fails_before_any_decomposition(tmp_path):
    (tmp_path / "huge.obj").write_text(scaled_box(250.0))
    with pytest.raises(ObjectLoadError, match="workspace"):
        object_set(tmp_path)
    assert not (tmp_path / "cache").exists()


def test_package_urls_in_urdfs_exclude_their_meshes(tmp_path):
    (tmp_path / "block.obj").write_text(BOX_OBJ)
    (tmp_path / "block.urdf").write_text(
        URDF.format(geometry="<mesh filename='package://block.obj'/>")
    )
    (spec,) = object_set(tmp_path)
    assert spec.shape == "urdf" and spec.mass == pytest.approx(0.1)


def test_binary_stl_collision_meshes_are_counted_as_one_part(tmp_path):
    import trimesh

    trimesh.creation.box((0.04, 0.03, 0.02)).export(tmp_path / "block.stl")
    (tmp_path / "block.obj").write_text(BOX_OBJ)
    (tmp_path / "manifest.csv").write_text("name,visual,collision\nb,block.obj,block.stl\n")
    (spec,) = object_set(tmp_path)
    assert spec.convex_parts == 1


def test_decomposition_works_from_a_script_without_a_main_guard(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "block.obj").write_text(scaled_box(1.5))
    script = tmp_path / "top_level.py"
    script.write_text(
        "import gymnasium as gym, graspbench\n"
        f"env = gym.make(graspbench.ENV_ID, objects={str(tmp_path / 'meshes')!r}, image_size=32)\n"
        "env.reset(seed=0)\nprint('ok', len(env.unwrapped.specs))\n"
    )
    done = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**__import__("os").environ, "GRASPBENCH_CACHE": str(tmp_path / "cache")},
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok 1"


def test_concurrent_first_uses_share_one_cached_decomposition(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "block.obj").write_text(scaled_box(1.2))
    code = (
        "import sys; from graspbench.sim.objectsets import object_set; "
        "print(object_set(sys.argv[1])[0].collision_path)"
    )
    env = {**__import__("os").environ, "GRASPBENCH_CACHE": str(tmp_path / "cache")}
    runs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(tmp_path / "meshes")],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(2)
    ]
    outputs = [run.communicate(timeout=300) for run in runs]
    assert all(run.returncode == 0 for run in runs), outputs
    paths = {out.strip() for out, _ in outputs}
    assert len(paths) == 1
    assert list((tmp_path / "cache" / "decompositions").iterdir()) == [Path(paths.pop())]


def test_stored_antipodal_fractions_match_a_recomputation():
    from graspbench.assets.meshes import load_mesh

    for set_name in ("household", "adversarial"):
        spec = object_set(set_name)[3]
        again = antipodal_fraction(load_mesh(spec.path), np.random.default_rng(0))
        assert again == pytest.approx(spec.antipodal_fraction, abs=0.001)


def test_oracle_without_candidates_reports_no_grasp():
    import trimesh

    from graspbench.assets.check import oracle_candidates

    # A sphere's horizontal squeezes all exceed a zero-width cone once friction is zero
    # and the opening is far smaller than the ball: no candidate, and no crash.
    ball = trimesh.creation.icosphere(radius=0.2)
    assert oracle_candidates(ball, np.random.default_rng(0), 8, friction=0.0) == []
