"""The dataset generator, its storage, the training view and the augmentation."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import ISOLATED, SMALL_IMAGE_PX

from graspbench.dataset.generate import (
    DatasetOptions,
    generate_dataset,
    make_env,
    rebuild,
)
from graspbench.dataset.labeller import Labeller, depth_candidates
from graspbench.dataset.storage import (
    MANIFEST,
    DatasetError,
    encode_depth,
    info_lines,
    load_dataset,
    shard_name,
)
from graspbench.envs.planar_grasp import PlanarGraspEnv
from graspbench.grasp import Grasp, lift_grasp
from graspbench.learning.augment import Transform, transform_image, transform_labels
from graspbench.learning.data import GraspDataset, choose_labels, split_indices
from graspbench.sim.camera import Camera, CameraIntrinsics

CLUTTER = replace(ISOLATED, scenes="clutter", min_objects=2, max_objects=3, images=2)


@pytest.fixture
def isolated(small_dataset):
    return small_dataset


@pytest.fixture(scope="module")
def clutter(tmp_path_factory):
    out = tmp_path_factory.mktemp("clutter")
    generate_dataset(CLUTTER, out, workers=1, progress=False)
    return out


def _replay(options: DatasetOptions, root) -> list[tuple[int, int]]:
    """Per image: (labels that succeed again in the rebuilt scene, stored labels)."""
    data = load_dataset(root)
    env = make_env(options)
    outcomes = []
    try:
        for i in range(len(data)):
            obs, _ = rebuild(env, data.scene(i))
            np.testing.assert_array_equal(
                encode_depth(obs["depth"], options.depth_format), data.arrays["depth"][i]
            )
            labeller = Labeller.for_scene(env.scene, obs)
            ok = 0
            for u, v, phi, w in data.labels(i):
                grasp = Grasp(float(u), float(v), float(phi), float(w))
                assert lift_grasp(grasp, obs["depth"], env.camera) is not None
                assert labeller.target_of(grasp) is not None
                ok += labeller.attempt(grasp)
            labeller.release()
            outcomes.append((ok, len(data.labels(i))))
    finally:
        env.close()
    return outcomes


def test_isolated_dataset_has_labels_and_records(isolated):
    data = load_dataset(isolated)
    assert len(data) == ISOLATED.images
    assert data.arrays["num_labels"].sum() > 0
    assert (data.arrays["num_labels"] <= ISOLATED.max_labels).all()
    manifest = json.loads((isolated / MANIFEST).read_text())
    assert manifest["complete"] and manifest["options"]["seed"] == ISOLATED.seed
    assert len(manifest["shards"]) == 2
    for i in range(len(data)):
        labels = data.labels(i)
        assert np.isfinite(labels).all()
        assert ((labels[:, :2] >= 0) & (labels[:, :2] <= SMALL_IMAGE_PX - 1)).all()
        assert (np.abs(labels[:, 2]) <= math.pi / 2 + 1e-6).all()
        assert len(data.scene(i)["objects"]) == 1
        # Every label is centred on an object pixel (the labels lie on the object).
        mask = data.arrays["mask"][i]
        cols, rows = np.rint(labels[:, 0]).astype(int), np.rint(labels[:, 1]).astype(int)
        assert (mask[rows, cols] > 0).all()
    assert data.arrays["screened"].sum() >= data.arrays["num_labels"].sum()


def test_every_stored_label_succeeds_again_in_its_rebuilt_scene(isolated):
    outcomes = _replay(ISOLATED, isolated)
    assert sum(n for _, n in outcomes) > 0
    assert all(ok == n for ok, n in outcomes), outcomes


def test_clutter_labels_succeed_again_and_scenes_hold_several_objects(clutter):
    data = load_dataset(clutter)
    counts = [len(data.scene(i)["objects"]) for i in range(len(data))]
    assert all(CLUTTER.min_objects <= c <= CLUTTER.max_objects for c in counts)
    outcomes = _replay(CLUTTER, clutter)
    assert sum(n for _, n in outcomes) > 0
    assert all(ok == n for ok, n in outcomes), outcomes


def test_confirmed_labels_succeed_under_full_execution(tmp_path):
    options = replace(ISOLATED, images=1, shard_size=1, confirm=True, max_labels=4)
    generate_dataset(options, tmp_path, progress=False)
    data = load_dataset(tmp_path)
    assert data.arrays["confirmed"].sum() >= data.arrays["num_labels"].sum() > 0
    env = make_env(options)
    try:
        obs, _ = rebuild(env, data.scene(0))
        for u, v, phi, w in data.labels(0):
            _, reward, *_ = env.step(np.array([u, v, phi, w], dtype=np.float32))
            assert reward == 1.0
            obs, _ = rebuild(env, data.scene(0))
    finally:
        env.close()


def test_same_arrays_with_one_and_two_workers(isolated, tmp_path):
    generate_dataset(ISOLATED, tmp_path, workers=2, progress=False)
    one, two = load_dataset(isolated), load_dataset(tmp_path)
    for name, array in one.arrays.items():
        np.testing.assert_array_equal(array, two.arrays[name], err_msg=name)


def test_resume_rewrites_only_missing_shards(isolated, tmp_path):
    generate_dataset(ISOLATED, tmp_path, progress=False)
    (tmp_path / shard_name(1)).unlink()
    kept = (tmp_path / shard_name(0)).stat().st_mtime_ns
    with pytest.raises(DatasetError, match="--resume"):
        generate_dataset(ISOLATED, tmp_path, progress=False)
    with pytest.raises(DatasetError, match="other options"):
        generate_dataset(replace(ISOLATED, seed=4), tmp_path, resume=True, progress=False)
    manifest_path = tmp_path / MANIFEST
    manifest = json.loads(manifest_path.read_text())
    older = {key: value for key, value in manifest.items() if key != "labeller"}
    manifest_path.write_text(json.dumps(older))
    with pytest.raises(DatasetError, match="labeller version 1"):
        generate_dataset(ISOLATED, tmp_path, resume=True, progress=False)
    manifest_path.write_text(json.dumps(manifest))
    generate_dataset(ISOLATED, tmp_path, resume=True, progress=False)
    assert (tmp_path / shard_name(0)).stat().st_mtime_ns == kept
    for name, array in load_dataset(isolated).arrays.items():
        np.testing.assert_array_equal(array, load_dataset(tmp_path).arrays[name], err_msg=name)


def test_corrupt_or_missing_dataset_is_a_clear_error(isolated, tmp_path):
    with pytest.raises(DatasetError, match="manifest.json is missing"):
        load_dataset(tmp_path)
    for path in isolated.iterdir():
        (tmp_path / path.name).write_bytes(path.read_bytes())
    (tmp_path / shard_name(1)).write_bytes(b"not a zip file")
    with pytest.raises(DatasetError, match=r"shard-00001\.npz: not a readable dataset shard"):
        load_dataset(tmp_path)
    (tmp_path / MANIFEST).write_text("{")
    with pytest.raises(DatasetError, match="unreadable manifest"):
        load_dataset(tmp_path)


def test_bad_options_are_rejected():
    with pytest.raises(DatasetError, match="valid are isolated, clutter"):
        DatasetOptions(scenes="shelf")
    with pytest.raises(DatasetError, match="min_objects"):
        DatasetOptions(min_objects=5, max_objects=3)
    with pytest.raises(DatasetError, match="'heldout' is held out"):
        DatasetOptions(objects="heldout")
    from graspbench.sim.objectsets import objects_root

    with pytest.raises(DatasetError, match="is held out"):  # the same set named by its folder
        DatasetOptions(objects=str(objects_root() / "heldout"))


def test_info_describes_the_dataset(isolated):
    lines = info_lines(load_dataset(isolated))
    text = "\n".join(lines)
    assert "4 images" in text and "labels per image" in text and "success ratio" in text
    assert "objects used" in text


def test_k_labels_are_chosen_once_and_kept_across_epochs(isolated):
    train = GraspDataset(isolated, split="all", labels_per_image=2, augment=True, seed=5)
    first = [train[i] for i in range(len(train))]
    train.set_epoch(1)
    second = [train[i] for i in range(len(train))]
    for a, b in zip(first, second, strict=True):
        index = int(a["index"])
        chosen = train.chosen_labels(index)
        assert len(chosen) == min(2, len(train.data.labels(index)))
        np.testing.assert_array_equal(chosen, train.chosen_labels(index))
        assert a["labels"].shape == (2, 4)
        # A new epoch re-draws the augmentation, never the labels behind it.
        assert not np.array_equal(a["depth"].numpy(), b["depth"].numpy())
    again = GraspDataset(isolated, split="all", labels_per_image=2, seed=5)
    for i in range(len(again)):
        index = int(again.indices[i])
        np.testing.assert_array_equal(again.chosen_labels(index), train.chosen_labels(index))
    assert choose_labels(10, 3, 0, 1).tolist() != choose_labels(10, 3, 1, 1).tolist()


def test_validation_keeps_all_labels(isolated):
    val = GraspDataset(isolated, split="val", val_fraction=0.25, min_labels=0)
    assert len(val) == 1
    item = val[0]
    n = len(val.data.labels(int(item["index"])))
    assert int(item["mask"].sum()) == n
    assert split_indices(4, "train", 0.25).tolist() == [0, 1, 2]


def test_augmentation_keeps_labels_on_the_object(isolated):
    data = load_dataset(isolated)
    rng = np.random.default_rng(0)
    checked = 0
    for i in range(len(data)):
        labels = data.labels(i)
        mask = data.arrays["mask"][i]
        for _ in range(5):
            transform = Transform.draw(rng)
            warped = transform_image(mask, transform, nearest=True)
            moved, inside = transform_labels(labels, transform, *mask.shape)
            cols, rows = (
                np.rint(moved[inside, 0]).astype(int),
                np.rint(moved[inside, 1]).astype(int),
            )
            # Nearest-pixel rounding can move a label by one pixel onto the object's edge.
            on = warped[rows, cols] > 0
            assert on.mean() >= 0.95 if len(on) else True
            checked += int(inside.sum())
    assert checked > 0


def test_augmentation_turns_angles_with_the_image():
    transform = Transform(rotation=math.pi / 2, zoom=1.5)
    labels = np.array([[40.0, 31.5, 0.0, 10.0]], dtype=np.float32)
    moved, inside = transform_labels(labels, transform, 64, 64)
    # A point right of the centre goes to above it when the image turns anticlockwise.
    np.testing.assert_allclose(moved[0, :2], [31.5, 31.5 - 8.5 * 1.5], atol=1e-4)
    assert moved[0, 2] == pytest.approx(-math.pi / 2)
    assert moved[0, 3] == pytest.approx(15.0)
    assert inside.all()
    # The closing axis (cos phi, -sin phi) turns with the image: compare with a warped bar.
    image = np.zeros((64, 64), np.float32)
    image[31:33, 36:45] = 1.0  # a horizontal bar right of the centre, along phi = 0
    warped = transform_image(image, Transform(rotation=math.pi / 4), nearest=True)
    rows, cols = np.nonzero(warped)
    axis = np.polyfit(cols, -rows, 1)[0]  # slope of the bar in the image's up direction
    assert axis == pytest.approx(1.0, abs=0.2)  # 45 degrees anticlockwise as displayed
    out, inside = transform_labels(np.array([[63.0, 31.5, 0.3, 5.0]]), Transform(0.0, 1.3), 64, 64)
    assert not inside.any()


def test_dataset_cli_generates_and_describes(tmp_path, run_cli):
    out = tmp_path / "ds"
    args = [
        "dataset",
        "--objects",
        "primitives",
        "--images",
        "1",
        "--image-size",
        "48",
        "--attempts",
        "8",
        "--out",
        str(out),
    ]
    done = run_cli(*args)
    assert done.returncode == 0, done.stderr
    assert "1 images" in done.stdout
    info = run_cli("dataset", "info", out)
    assert info.returncode == 0 and "labels per image" in info.stdout
    again = run_cli(*args)
    assert again.returncode == 2 and "--resume" in again.stderr
    assert "Traceback" not in again.stderr
    missing = run_cli("dataset", "info", tmp_path)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1


def test_recipe_fraction_draws_recipe_families_evenly():
    from graspbench.dataset.generate import chosen_object, recipe_families
    from graspbench.sim.objectsets import object_set

    specs = object_set("train")
    families = recipe_families(specs)
    assert "zinc_can" in families and not any("random_urdf" in f for f in families)
    options = DatasetOptions(images=400, recipe_fraction=0.5)
    names = [chosen_object(options, i, specs) for i in range(400)]
    assert names == [chosen_object(options, i, specs) for i in range(400)]
    drawn = [n for n in names if n is not None]
    assert 150 < len(drawn) < 250
    owner = {name: family for family, members in families.items() for name in members}
    assert all(n in owner for n in drawn)
    # Family first: about 200 / 29 draws per family, none left out for long.
    assert len({owner[n] for n in drawn}) >= len(families) - 3
    assert all(n is None for n in (chosen_object(DatasetOptions(), i, specs) for i in range(20)))


def test_recipe_fraction_is_checked():
    with pytest.raises(DatasetError, match="isolated scenes only"):
        DatasetOptions(scenes="clutter", recipe_fraction=0.5)
    with pytest.raises(DatasetError, match=r"\[0, 1\]"):
        DatasetOptions(recipe_fraction=1.5)
    with pytest.raises(DatasetError, match="no recipe objects"):
        from graspbench.dataset.generate import chosen_object
        from graspbench.sim.objectsets import object_set

        chosen_object(replace(ISOLATED, recipe_fraction=1.0), 0, object_set("primitives"))


def test_depth_sampler_proposes_grasps_on_objects_flatter_than_the_overshoot():
    # A 7 mm tall plate: fingertips 1 cm below its top stop on the table, as in a trial.
    camera = Camera(CameraIntrinsics.for_view(SMALL_IMAGE_PX, SMALL_IMAGE_PX))
    table_depth = float(camera.position[2])
    depth = np.full((SMALL_IMAGE_PX, SMALL_IMAGE_PX), table_depth)
    plate = (slice(28, 36), slice(20, 44))
    depth[plate] = table_depth - 0.007
    grasps = depth_candidates(depth, camera, np.random.default_rng(0), 20)
    assert len(grasps) == 20
    # A centre midway between the pads can round off a corner of the plate: then it is
    # not on the object and the labeller skips it.
    on_plate = [depth[camera.pixel_index(g.u, g.v)] < table_depth for g in grasps]
    assert sum(on_plate) >= 18
    for grasp in grasps:
        for side in (-1, 1):
            pad_u, pad_v = np.array([grasp.u, grasp.v]) + side * grasp.axis * grasp.width / 2
            row, col = camera.pixel_index(pad_u, pad_v)
            assert depth[row, col] == table_depth


# Trials of the isolated household protocol (mlgsl at its default width scale): object,
# seed, executed grasp (u, v px; angle rad; width px) and whether the trial succeeded. The
# bowls tilt as they are lifted by the rim; the helmet is lifted by its rim; the cup lies on
# its side and slips out of a grasp on its upper half.
BENCHMARK_TRIALS = [
    ("bowl", 3234523449, (58.0, 46.0, 0.206533, 30.102871), True),
    ("bowl", 1708176455, (74.0, 94.0, 1.211999, 51.766817), False),
    ("helmet", 2848575681, (62.0, 36.0, 0.184233, 33.034455), True),
    ("cup", 263501404, (67.0, 40.0, -0.149676, 36.637693), False),
]


@pytest.fixture(scope="module")
def household_env():
    env = PlanarGraspEnv(
        objects="household", noise=True, observation_keys=("depth", "segmentation")
    )
    yield env
    env.close()


@pytest.mark.parametrize("name, seed, values, succeeded", BENCHMARK_TRIALS)
def test_labeller_judges_a_grasp_as_the_benchmark_does(
    household_env, name, seed, values, succeeded
):
    obs, _ = household_env.reset(seed=seed, options={"object": name})
    labeller = Labeller.for_scene(household_env.scene, obs)
    labelled = labeller.attempt(Grasp(*values))
    labeller.release()
    _, reward, *_ = household_env.step(np.array(values, dtype=np.float32))
    assert labelled == succeeded
    assert reward == float(succeeded)


def test_the_solver_setting_is_recorded_only_when_set(tmp_path, small_dataset):
    from graspbench.dataset.generate import DatasetOptions, generate_dataset

    assert "solver_residual" not in ISOLATED.as_dict()  # older manifests keep matching
    stored = json.loads((small_dataset / "manifest.json").read_text())["options"]
    assert stored == ISOLATED.as_dict()
    coarse = replace(ISOLATED, images=1, shard_size=1, solver_residual=1e-3)
    generate_dataset(coarse, tmp_path / "coarse", workers=1, progress=False)
    options = json.loads((tmp_path / "coarse" / "manifest.json").read_text())["options"]
    assert options["solver_residual"] == 1e-3
    assert DatasetOptions.from_dict(options) == coarse
    with pytest.raises(DatasetError, match=r"solver_residual must be in \(0, 1\)"):
        replace(ISOLATED, solver_residual=0.0)
