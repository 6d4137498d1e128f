"""``graspbench dataset``: depth images with sparse, physically executed grasp labels.

Image ``i`` of a dataset with seed ``s`` is the benchmark environment's observation after
``env.reset(seed=image_seed(s, i))``: the same scene builder, camera and depth noise. Its
labels are the successes among candidates executed in that scene (see
:mod:`graspbench.dataset.labeller`). Images are labelled in worker processes and written
in shards of ``shard_size`` images in index order, so the arrays are the same for any
number of workers, and an interrupted run resumes at the first missing shard.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from graspbench.dataset.labeller import (
    LABELLER_VERSION,
    LabelConfig,
    Labeller,
    draw_candidates,
)
from graspbench.dataset.storage import (
    DEPTH_FORMATS,
    FORMAT_VERSION,
    MANIFEST,
    STAT_FIELDS,
    DatasetError,
    encode_depth,
    shard_name,
)
from graspbench.outputs import prepare_folder, replaced_on_success, write_text_atomically
from graspbench.parallel import Executor, Worker, map_shipped, unit_seed
from graspbench.provenance import package_versions
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX
from graspbench.sim.objectsets import is_held_out, object_set
from graspbench.sim.scenes import SceneBuildError
from graspbench.sim.world import SOLVER_RESIDUAL_M_S

SCENE_TYPES = {"isolated": "isolated", "clutter": "pile"}
"""Dataset scene types and the scene builder each uses (clutter: the clutter protocol's pile)."""
CANDIDATE_STREAM = 1
"""Spawn key of an image's candidate generator, separate from its scene's."""
COUNT_STREAM = 2
"""Spawn key of the generator that draws a clutter scene's object count."""
OBJECT_STREAM = 3
"""Spawn key of the generator that draws an isolated image's object (``recipe_fraction``)."""
RECIPE_SOURCE_PREFIX = "graspbench.assets.recipes:"
"""How a manifest's ``source`` names a recipe object: ``<prefix>FAMILY seed=...``."""
DEFAULT_SHARD_SIZE = 100
"""Images per shard file."""
SCENE_RETRIES = 3
"""Derived seeds tried when an image's scene cannot be built (its object never rests)."""


@dataclass(frozen=True)
class DatasetOptions:
    """Everything that determines a dataset's arrays.

    Attributes:
        scenes: Scene kind: ``isolated`` (one object) or ``clutter`` (a pile of
            ``min_objects`` to ``max_objects`` objects; only collision-free grasps are labels).
        images: Number of images.
        objects: Object set or folder (``train``: objects no benchmark set holds).
        seed: Base seed; image ``i`` is built from (seed, i).
        image_size: Square camera side (px).
        noise: Apply the benchmark's depth noise to the stored images and the grasps.
        max_labels: Labelling of an image stops after this many successes.
        attempts: Candidates tried per image at most.
        uniform_fraction: Share of candidates drawn uniformly instead of by the sampler.
        min_objects: Fewest objects dropped into a clutter scene.
        max_objects: Most objects dropped into a clutter scene.
        depth_format: Stored depth: ``float16`` metres or ``uint16_mm`` millimetres.
        shard_size: Images per shard file.
        confirm: Keep only labels that also succeed under the benchmark's full execution.
        recipe_fraction: Isolated scenes: share of the images whose object is drawn family
            first from the set's recipe objects (a recipe family uniformly, then one of its
            variants); the other images draw uniformly from the whole set, as the
            benchmark env does. The training pool holds 786 random_urdfs and two or three
            variants of each of 29 recipe families, so uniform draws show a recipe shape
            in 7 % of the images.
        solver_residual: The physics solver's early-stopping threshold (m/s; PyBullet's
            default 1e-7, see ``graspbench.sim.world.World``); it changes labels.
    """

    scenes: str = "isolated"
    images: int = 1000
    objects: str = "train"
    seed: int = 0
    image_size: int = DEFAULT_IMAGE_SIZE_PX
    noise: bool = True
    max_labels: int = 32
    attempts: int = 48
    uniform_fraction: float = 0.25
    min_objects: int = 3
    max_objects: int = 10
    depth_format: str = "float16"
    shard_size: int = DEFAULT_SHARD_SIZE
    confirm: bool = False
    recipe_fraction: float = 0.0
    solver_residual: float = SOLVER_RESIDUAL_M_S

    def __post_init__(self) -> None:
        if self.scenes not in SCENE_TYPES:
            raise DatasetError(
                f"unknown scenes '{self.scenes}': valid are {', '.join(SCENE_TYPES)}"
            )
        if self.depth_format not in DEPTH_FORMATS:
            raise DatasetError(
                f"unknown depth format '{self.depth_format}': valid are {', '.join(DEPTH_FORMATS)}"
            )
        if self.images < 1 or self.shard_size < 1 or self.image_size < 8:
            raise DatasetError("images and shard_size must be at least 1, image_size at least 8")
        if not 1 <= self.min_objects <= self.max_objects:
            raise DatasetError("need 1 <= min_objects <= max_objects")
        if not 0.0 <= self.recipe_fraction <= 1.0:
            raise DatasetError("recipe_fraction must be in [0, 1]")
        if not 0 < self.solver_residual < 1:
            raise DatasetError("solver_residual must be in (0, 1) m/s")
        if is_held_out(self.objects):
            raise DatasetError(
                f"object set '{self.objects}' is held out: no dataset is made from it "
                "(objects/heldout/README.md)"
            )
        if self.recipe_fraction > 0 and self.scenes != "isolated":
            raise DatasetError("recipe_fraction applies to isolated scenes only")
        try:
            self.label_config()
        except ValueError as exc:
            raise DatasetError(str(exc)) from None

    def label_config(self) -> LabelConfig:
        """The labeller's settings."""
        return LabelConfig(
            attempts=self.attempts,
            max_labels=self.max_labels,
            uniform_fraction=self.uniform_fraction,
            collision_free=True,
            confirm=self.confirm,
        )

    @property
    def num_shards(self) -> int:
        """Shard files of the complete dataset."""
        return -(-self.images // self.shard_size)

    def shard_range(self, shard: int) -> range:
        """Image indices stored in shard ``shard``."""
        start = shard * self.shard_size
        return range(start, min(start + self.shard_size, self.images))

    def as_dict(self) -> dict:
        """Plain form for the manifest.

        The solver residual is left out at its default, so manifests written before that
        option existed still match.
        """
        values = asdict(self)
        if self.solver_residual == SOLVER_RESIDUAL_M_S:
            del values["solver_residual"]
        return values

    @classmethod
    def from_dict(cls, values: dict) -> DatasetOptions:
        """Options from their ``as_dict`` form (unknown keys are an error)."""
        names = {f.name for f in fields(cls)}
        unknown = set(values) - names
        if unknown:
            raise DatasetError(f"unknown dataset options: {', '.join(sorted(unknown))}")
        return cls(**values)


def image_seed(seed: int, index: int) -> int:
    """The environment seed of image ``index`` of a dataset with base seed ``seed``."""
    return unit_seed(seed, index)


def clutter_count(options: DatasetOptions, index: int) -> int:
    """Objects dropped into clutter image ``index``."""
    rng = np.random.default_rng(np.random.SeedSequence([options.seed, index, COUNT_STREAM]))
    return int(rng.integers(options.min_objects, options.max_objects + 1))


def make_env(options: DatasetOptions):
    """The benchmark environment that builds and observes the dataset's scenes."""
    from graspbench.envs.planar_grasp import PlanarGraspEnv

    return PlanarGraspEnv(
        objects=options.objects,
        scene=SCENE_TYPES[options.scenes],
        num_objects=options.max_objects,
        image_size=options.image_size,
        noise=options.noise,
        observation_keys=("depth", "segmentation"),
        solver_residual=options.solver_residual,
    )


def recipe_families(specs) -> dict[str, list[str]]:
    """Recipe family -> names of its objects, in set order (random_urdfs have no family)."""
    families: dict[str, list[str]] = {}
    for spec in specs:
        if spec.source.startswith(RECIPE_SOURCE_PREFIX):
            family = spec.source[len(RECIPE_SOURCE_PREFIX) :].split()[0]
            families.setdefault(family, []).append(spec.name)
    return families


def chosen_object(options: DatasetOptions, index: int, specs) -> str | None:
    """The object of isolated image ``index`` under ``recipe_fraction`` (None: env's draw).

    Raises:
        DatasetError: If a recipe draw is due and the set has no recipe objects.
    """
    if options.recipe_fraction <= 0:
        return None
    rng = np.random.default_rng(np.random.SeedSequence([options.seed, index, OBJECT_STREAM]))
    if rng.random() >= options.recipe_fraction:
        return None
    families = recipe_families(specs)
    if not families:
        raise DatasetError(f"object set '{options.objects}' has no recipe objects to draw")
    family = sorted(families)[int(rng.integers(len(families)))]
    names = families[family]
    return names[int(rng.integers(len(names)))]


def reset_options(options: DatasetOptions, index: int, specs=()) -> dict:
    """The ``env.reset`` options that rebuild image ``index`` (``specs``: the object set)."""
    if options.scenes == "isolated":
        name = chosen_object(options, index, specs)
        return {} if name is None else {"object": name}
    return {"num_objects": clutter_count(options, index)}


def rebuild(env, scene: dict) -> tuple[dict, dict]:
    """Rebuild a stored image's scene in ``env`` (made by :func:`make_env` with the options).

    Args:
        env: The dataset's environment.
        scene: The image's scene record (``GraspData.scene(i)``).

    Returns:
        The observation (float32 depth, as labelled) and the reset info.
    """
    return env.reset(seed=int(scene["seed"]), options=scene["reset_options"])


# --- worker side --------------------------------------------------------------------------


class LabellingWorker(Worker):
    """Builds, observes and labels images of a dataset: one environment per worker process.

    Args:
        options: The dataset's options (``DatasetOptions.as_dict()``).
    """

    def __init__(self, options: dict) -> None:
        self.options = DatasetOptions(**options)
        self.env = make_env(self.options)

    def __call__(self, index: int) -> dict:
        """Build, observe and label image ``index``.

        Returns:
            The image's arrays and records (see :mod:`graspbench.dataset.storage`), plus
            its wall-clock ``timing`` (s), which is not stored with the arrays.

        Raises:
            DatasetError: Whatever went wrong, with the image's index and seed to replay it.
        """
        seed = image_seed(self.options.seed, index)
        try:
            return _label(self.env, self.options, index, seed)
        except Exception as exc:
            raise DatasetError(
                f"image {index} (seed {seed}) failed: {type(exc).__name__}: {exc}"
            ) from None

    def close(self) -> None:
        """Close the environment."""
        self.env.close()


def _reset(env, options: DatasetOptions, index: int, seed: int):
    """Reset to image ``index``'s scene; on a scene that cannot be built, derived seeds.

    Returns:
        The observation, the info and the seed that built the scene (stored with the image).
    """
    for retry in range(SCENE_RETRIES + 1):
        try:
            obs, info = env.reset(seed=seed, options=reset_options(options, index, env.scene.specs))
            return obs, info, seed
        except SceneBuildError:
            if retry == SCENE_RETRIES:
                raise
            seed = unit_seed(seed, retry + 1)
    raise AssertionError("unreachable")


def _label(env, options: DatasetOptions, index: int, seed: int) -> dict:
    start = time.perf_counter()
    obs, info, seed = _reset(env, options, index, seed)
    reset_s = time.perf_counter() - start
    depth, segmentation = obs["depth"], obs["segmentation"]
    config = options.label_config()
    rng = np.random.default_rng(np.random.SeedSequence([options.seed, index, CANDIDATE_STREAM]))
    start = time.perf_counter()
    candidates = draw_candidates(depth, env.scene.camera, rng, config)
    sample_s = time.perf_counter() - start
    labeller = Labeller.for_scene(env.scene, obs)
    labels, stats = labeller.label(candidates, config)
    labeller.release()
    label_array = np.array(
        [[g.u, g.v, g.angle, g.width] for g in labels], dtype=np.float32
    ).reshape(-1, 4)
    scene = {
        "seed": seed,
        "reset_options": reset_options(options, index, env.scene.specs),
        "objects": info["objects"],
        "removed": info["removed"],
    }
    timing = dict(stats.seconds)
    timing["sample"] += sample_s
    timing["reset"] = reset_s
    return {
        "index": index,
        "seed": seed,
        "depth": encode_depth(depth, options.depth_format),
        "mask": segmentation.astype(np.uint8),
        "labels": label_array,
        "stats": {name: getattr(stats, name) for name in STAT_FIELDS},
        "scene": json.dumps(scene, sort_keys=True),
        "timing": timing,
    }


# --- driver side --------------------------------------------------------------------------


def _camera_record(options: DatasetOptions) -> dict:
    from graspbench.sim.camera import Camera, CameraIntrinsics

    camera = Camera(CameraIntrinsics.for_view(options.image_size, options.image_size))
    return {"intrinsics": camera.intrinsics.as_dict(), "camera_pose": camera.pose.tolist()}


def _write_json(path: Path, data: dict) -> None:
    write_text_atomically(path, json.dumps(data, indent=2) + "\n")


def prepare_output(out: Path, options: DatasetOptions, resume: bool, overwrite: bool) -> dict:
    """Create or reopen a dataset folder; its manifest, with the shards already written.

    Raises:
        DatasetError: If the folder holds a dataset and neither flag allows it, or a resume
            does not match the stored options.
    """
    manifest_path = out / MANIFEST
    if prepare_folder(
        out,
        marker=MANIFEST,
        owned=("shard-*.npz", MANIFEST),
        what="dataset",
        resume=resume,
        overwrite=overwrite,
        error=DatasetError,
    ):
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{manifest_path}: unreadable manifest ({exc})") from None
        if manifest.get("options") != options.as_dict():
            raise DatasetError(f"{out} holds a dataset with other options; cannot resume it")
        if manifest.get("labeller", 1) != LABELLER_VERSION:
            raise DatasetError(
                f"{out} was labelled by labeller version {manifest.get('labeller', 1)}, this "
                f"is version {LABELLER_VERSION}; cannot resume it (use --overwrite)"
            )
        manifest["shards"] = [s for s in manifest.get("shards", []) if (out / s["file"]).exists()]
        return manifest
    specs = object_set(options.objects)
    return {
        "format": FORMAT_VERSION,
        "labeller": LABELLER_VERSION,
        "options": options.as_dict(),
        "versions": package_versions(),
        "object_names": [spec.name for spec in specs],
        "camera": _camera_record(options),
        "complete": False,
        "shards": [],
        "seconds": 0.0,
        "stage_seconds": {},
    }


def _save_shard(out: Path, shard: int, records: list[dict], options: DatasetOptions) -> dict:
    """Write one shard atomically; its manifest entry."""
    n = len(records)
    labels = np.full((n, options.max_labels, 4), np.nan, dtype=np.float32)
    num_labels = np.zeros(n, dtype=np.int16)
    for i, record in enumerate(records):
        k = len(record["labels"])
        labels[i, :k] = record["labels"]
        num_labels[i] = k
    arrays = {
        "index": np.array([r["index"] for r in records], dtype=np.int64),
        "seed": np.array([r["seed"] for r in records], dtype=np.uint64),
        "depth": np.stack([r["depth"] for r in records]),
        "mask": np.stack([r["mask"] for r in records]),
        "labels": labels,
        "num_labels": num_labels,
        "scene": np.array([r["scene"] for r in records]),
    }
    for name in STAT_FIELDS:
        arrays[name] = np.array([r["stats"][name] for r in records], dtype=np.int64)
    path = out / shard_name(shard)
    with replaced_on_success(path) as partial, open(partial, "wb") as handle:
        # NumPy's stub types **arrays against its allow_pickle keyword.
        np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]
    return {
        "file": path.name,
        "first": int(records[0]["index"]),
        "images": n,
        "labels": int(num_labels.sum()),
        "attempts": int(arrays["attempts"].sum()),
        "screened": int(arrays["screened"].sum()),
    }


def generate_dataset(
    options: DatasetOptions,
    out: Path,
    workers: int = 1,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    executor: Executor | None = None,
) -> dict:
    """Generate (or finish) a dataset in ``out``; its final manifest.

    Args:
        options: What to generate.
        out: Dataset folder (created).
        workers: Worker processes.
        resume: Continue a dataset in ``out``, skipping its finished shards.
        overwrite: Replace a dataset in ``out``.
        progress: Show a progress bar with images and labels per second.
        executor: Where the images are labelled (default: ``workers`` local processes); a
            Ray executor gives the same arrays.
    """
    if workers < 1:
        raise DatasetError("workers must be at least 1")
    executor = executor or Executor(workers=workers)
    executor.require()
    manifest = prepare_output(out, options, resume, overwrite)
    done = {entry["first"] // options.shard_size for entry in manifest["shards"]}
    _write_json(out / MANIFEST, manifest)
    todo = [i for s in range(options.num_shards) if s not in done for i in options.shard_range(s)]
    bar = tqdm(
        total=options.images,
        initial=options.images - len(todo),
        unit="img",
        disable=None if progress else True,
        desc=f"dataset {options.scenes}",
    )
    pending: dict[int, list[dict]] = {}
    stage = dict(manifest.get("stage_seconds", {}))
    start = time.perf_counter()
    seconds_before = float(manifest.get("seconds", 0.0))
    labels_now = attempts_now = 0
    results = map_shipped(LabellingWorker, options.as_dict(), todo, executor)
    try:
        for record in results:
            shard = record["index"] // options.shard_size
            pending.setdefault(shard, []).append(record)
            for key, value in record.pop("timing").items():
                stage[key] = stage.get(key, 0.0) + value
            labels_now += len(record["labels"])
            attempts_now += record["stats"]["attempts"]
            if len(pending[shard]) == len(options.shard_range(shard)):
                manifest["shards"].append(_save_shard(out, shard, pending.pop(shard), options))
                manifest["shards"].sort(key=lambda entry: entry["first"])
                manifest["seconds"] = seconds_before + time.perf_counter() - start
                manifest["stage_seconds"] = stage
                _write_json(out / MANIFEST, manifest)
            bar.update(1)
            elapsed = max(time.perf_counter() - start, 1e-9)
            bar.set_postfix(
                labels_s=f"{labels_now / elapsed:.0f}", attempts_s=f"{attempts_now / elapsed:.0f}"
            )
    finally:
        bar.close()
    manifest["complete"] = len(manifest["shards"]) == options.num_shards
    manifest["seconds"] = seconds_before + time.perf_counter() - start
    manifest["stage_seconds"] = stage
    manifest["workers"] = workers
    _write_json(out / MANIFEST, manifest)
    return manifest
