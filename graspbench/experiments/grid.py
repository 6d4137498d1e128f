"""Training runs of an experiment: train, evaluate offline and physically, run a protocol.

A run is a pure function of its :class:`RunSpec` and the :class:`ExperimentSettings`
(one torch thread, seeded training, seeded physics), so a table is the same whatever the
number of workers; only ``train_seconds`` and ``run_seconds`` are timings. Each finished run leaves
``result.json`` in its folder; a later command with the same settings reuses it instead of
training again, which is how an interrupted experiment resumes and how tables share runs. A
run interrupted while training continues from its last finished epoch (the training state
that ``graspbench train`` saves beside the checkpoint), and one interrupted while evaluated
continues its evaluation: the offline and physical scores measured so far are kept in
``.evaluation.json`` (reused for the same checkpoint bytes and evaluation settings) and the
protocol run in ``.sim.partial`` resumes from its last finished unit (for the same
protocol, checkpoint path and bytes, width scale and platform; otherwise it is made afresh).
A long grid loses at most one epoch of training, or one evaluation stage, per interruption.
A run is locked while it is planned, trained and evaluated, and a table while it is
written (:func:`lock_path`), so a second experiment that reaches either on the same
machine is refused, not interleaved (a Ray executor's runs are locked here only while
planned, not while they train or their folders are written back).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from graspbench.dataset.storage import read_manifest
from graspbench.errors import GraspbenchError
from graspbench.learning.config import (
    ARCHITECTURES,
    DEFAULT_INIT,
    INITS,
    LEGACY_INIT,
    LOSSES,
    SAM_PLACEMENTS,
    STOP_REASONS,
    TrainArgs,
    log_path,
    state_path,
    stopped_by,
)
from graspbench.outputs import held_alone, replaced_on_success, write_text_atomically
from graspbench.parallel import (
    SHIPPED_OBJECTS,
    Executor,
    completed_map,
    extract_archive,
    folder_archive,
    ordered_map,
)

if TYPE_CHECKING:
    from graspbench.learning.evaluate import Physical, TopK

RESULT = "result.json"
"""A finished run's record (its key and its table row), written last and atomically."""
CHECKPOINT = "model.pt"
SIM_FOLDER = "sim"
"""The protocol run's tables inside a run folder."""
EVALUATION = ".evaluation.json"
"""What an unfinished evaluation has measured so far (see :func:`evaluate_offline`); it goes
once the run's record is written."""
SIM_PARTIAL = f".{SIM_FOLDER}.partial"
"""The protocol run of an unfinished evaluation, moved to ``SIM_FOLDER`` when it ends."""
TABLE_PARTIAL = ".partial"
"""Appended to a table's name while its rows are written."""
LOCK_SUFFIX = ".lock"
"""Of the hidden file locked while a run folder or a table is written (:func:`lock_path`)."""
WIDTH_SCALES = (1.0, 1.15, 1.3, 1.5, 2.0, 2.5, 3.0, 4.0, 6.0, 10.0)
"""Width scales tried per run; the shipped planners' rule picks one (see
:func:`choose_width_scale`). They reach the gripper's full opening (10 opens it fully for
any predicted width above a tenth of it) because runs whose widths are too narrow chose the
largest of an earlier list that stopped at 2 (``results/README.md``)."""
DEFAULT_EPOCHS = 100
"""Epoch cap of every run: twice the paper's 50, so that the patience rule, not the cap,
ends a run (``results/README.md`` says which runs the paper's cap stopped)."""
DEFAULT_PATIENCE = 10
"""Epochs without a better validation Top-1 after which a run stops (as the recipe of the
candidate checkpoints, ``models/candidates/``)."""
SIM_PROTOCOL = "isolated"
"""Protocol every run is evaluated on by default: the powered ``isolated`` household one (540
trials), which separates two planners where the paper-sized 108 trials could not."""
CLUTTER_SIM_PROTOCOL = "clutter"
"""Protocol of ``experiment clutter``'s runs: the powered clutter removal (100 rounds)."""
DEFAULT_SEEDS = (0, 1, 2)
"""Training seeds of every row of ``graspbench experiment``'s tables (a library call of
``run_table`` without ``seeds`` runs the settings' one seed)."""
MLGSL_WIDTH_WEIGHT = 100.0
"""Width-term weight of the ``mlgsl`` loss, as for the shipped ``mlgsl.pt`` (its model card
says why: the NLL term dwarfs a width MSE in units of 150 px). The MSE losses keep 1."""
ROW_COLUMNS = (
    "run",
    "arch",
    "sam",
    "loss",
    "labels_per_image",
    "images",
    "epochs",
    "seed",
    "init",
    "best_epoch",
    "top1",
    "top5",
    "width_mae_px",
    "angle_mae_deg",
    "accuracy",
    "recall",
    "precision",
    "physical_images",
    "width_scale",
    "physical_top1",
    "sim_protocol",
    "sim_objects",
    "sim_attempts",
    "sim_successes",
    "sim_success_rate",
    "sim_ci_low",
    "sim_ci_high",
    "sim_removal_rate",
    "sim_collision_free_ratio",
    "train_seconds",
    "run_seconds",
    "folder",
)
"""Columns of an experiment table. Rates are fractions. ``images`` counts the training images used
(those with at least one label); Top-1/Top-5 and the width and angle errors are on every
validation image with all its labels; ``accuracy``/``recall``/``precision`` from 100 uniformly
drawn grasps executed on each of ``physical_images`` validation images; ``physical_top1`` is the
share of the ``scale_images`` validation images whose best grasp succeeded at the chosen
``width_scale``; ``sim_*`` are the protocol's attempts, successes, success rate, Wilson 95 %
interval, removal rate (clutter-type protocols only) and share of attempts without a collision;
``train_seconds`` is the whole training (every sitting of it) and ``run_seconds`` the whole run
(training, evaluations and the protocol; one CPU thread throughout, so a table's compute is the
sum of its runs' ``run_seconds``; a run evaluated again counts its latest evaluation only, and
a protocol run continued after an interruption the sitting that finished it), the only
timings; ``folder`` the run's folder (checkpoint, epoch log, simulated tables in ``sim/``)."""


class ExperimentError(GraspbenchError, ValueError):
    """An experiment that cannot run (a run folder made with other settings, bad options)."""


@dataclass(frozen=True)
class RunSpec:
    """What one training run of an experiment varies.

    Attributes:
        loss: ``mlgsl``, ``imgmse``, ``pixmse`` or ``mlgsl_log``.
        labels_per_image: K labels of each training image (chosen once per image).
        arch: ``fcn`` (the paper's network) or ``ggcnn2``.
        sam: SAM block placement of the FCN (``none``, ``down``, ``up``, ``all``).
        images: Train on only the first this many training images (None: all of them).
        data: Dataset folder of this run (None: the experiment's ``data``).
    """

    loss: str
    labels_per_image: int
    arch: str = "fcn"
    sam: str = "none"
    images: int | None = None
    data: str | None = None

    def __post_init__(self) -> None:
        if self.loss not in LOSSES or self.arch not in ARCHITECTURES:
            raise ExperimentError(f"bad run: loss '{self.loss}', arch '{self.arch}'")
        if self.sam not in SAM_PLACEMENTS or self.labels_per_image < 1:
            raise ExperimentError(f"bad run: sam '{self.sam}', K {self.labels_per_image}")

    @property
    def name(self) -> str:
        """A readable, unique folder name, e.g. ``fcn-mlgsl-k2-all-sam_none``."""
        images = "all" if self.images is None else f"n{self.images}"
        name = f"{self.arch}-{self.loss}-k{self.labels_per_image}-{images}-sam_{self.sam}"
        return name if self.data is None else f"{name}-data_{Path(self.data).name}"


@dataclass(frozen=True)
class ExperimentSettings:
    """What every run of an experiment shares.

    Attributes:
        data: Dataset folder (training and validation images).
        runs: Folder of the cached training runs, shared by the experiment tables.
        epochs: Epoch cap of every run (twice the paper's 50); with ``patience`` a run
            usually stops before it. Under a higher cap a run continues from its folder under a
            lower one (and is that run if patience had stopped it).
        seed: Seeds every run's training, label choice and physical draws.
        workers: Runs trained at the same time, one process and one torch thread each.
        physical_images: Validation images with 100 executed uniform grasps each, for
            accuracy and recall.
        scale_images: Validation images whose best grasp is executed at each width scale
            to choose the run's width scale, the shipped planners' rule (None: all of them).
        protocol: Protocol of the simulated evaluation (name or TOML path).
        objects: Object set of that protocol (None: the protocol's own).
        overwrite: Rerun runs whose folder holds a run with other settings; the
            training is reused where only the evaluation differs (a finished run whose
            record and checkpoint name the same training is evaluated again; a saved state
            of the same training is continued) and starts afresh otherwise.
        widths: Width scales tried when choosing a run's scale.
        init: Weight initialisation of every run (one of ``INITS``); a run folder's name
            says it when it is not PyTorch's default.
        patience: Stop a run once this many epochs in a row brought no better validation
            Top-1, ``epochs`` being the cap (None: every run trains ``epochs``, the budget of
            the tables made before the rule); a run folder's name says it when set.
    """

    data: Path
    runs: Path = Path("results/runs")
    epochs: int = DEFAULT_EPOCHS
    seed: int = DEFAULT_SEEDS[0]
    workers: int = 1
    physical_images: int = 50
    scale_images: int | None = None
    protocol: str = SIM_PROTOCOL
    objects: str | None = None
    overwrite: bool = False
    widths: tuple[float, ...] = WIDTH_SCALES
    init: str = DEFAULT_INIT
    patience: int | None = DEFAULT_PATIENCE

    def __post_init__(self) -> None:
        if self.patience is not None and self.patience < 1:
            raise ExperimentError(f"patience must be at least 1 epoch, got {self.patience}")
        if self.init not in INITS:
            raise ExperimentError(f"unknown init '{self.init}': valid are {', '.join(INITS)}")
        if self.epochs < 1 or self.workers < 1:
            raise ExperimentError("epochs and workers must be at least 1")
        if self.physical_images < 0 or (self.scale_images is not None and self.scale_images < 1):
            raise ExperimentError("physical images must be >= 0 and scale images >= 1")
        if not self.widths or not all(scale > 0 for scale in self.widths):
            raise ExperimentError(f"width scales must be positive numbers, got {self.widths}")


def width_weight(loss: str) -> float:
    """The width-term weight a run of ``loss`` trains with (see ``MLGSL_WIDTH_WEIGHT``)."""
    return MLGSL_WIDTH_WEIGHT if loss == "mlgsl" else 1.0


def run_folder(spec: RunSpec, settings: ExperimentSettings) -> Path:
    """Where a run's checkpoint, epoch log, protocol tables and ``result.json`` live."""
    sim = Path(settings.protocol).stem + (f"_{settings.objects}" if settings.objects else "")
    init = "" if settings.init == LEGACY_INIT else f"-init_{settings.init}"
    budget = f"e{settings.epochs}" + (f"p{settings.patience}" if settings.patience else "")
    return Path(settings.runs) / f"{spec.name}{init}-{budget}-s{settings.seed}-{sim}"


def run_data(spec: RunSpec, settings: ExperimentSettings) -> Path:
    """The dataset a run trains and validates on."""
    return Path(spec.data) if spec.data is not None else Path(settings.data)


def run_key(spec: RunSpec, settings: ExperimentSettings, data_hash: str) -> dict:
    """Everything a run's outcome depends on; a cached run is reused only if it matches."""
    return {
        "spec": asdict(spec),
        "data_hash": data_hash,
        "epochs": settings.epochs,
        "seed": settings.seed,
        "init": settings.init,
        "width_weight": width_weight(spec.loss),
        "physical_images": settings.physical_images,
        "scale_images": settings.scale_images,
        "widths": list(settings.widths),
        "protocol": settings.protocol,
        "objects": settings.objects,
        # Only when set, so that the runs cached before the rule existed keep their key.
        **({"patience": settings.patience} if settings.patience is not None else {}),
        **_evaluation_size(spec, settings),
    }


def _evaluation_size(spec: RunSpec, settings: ExperimentSettings) -> dict:
    """``{"sim_image_size": px}`` when a run's protocol runs at other than its own size.

    A run is evaluated at its training images' size (see :func:`execute_run`); the key
    says so only where that differs from the protocol file's, so that the keys of the
    runs cached before the rule (all at the protocol's size) stay valid.
    """
    from graspbench.protocols.spec import load_protocol

    size = int(read_manifest(run_data(spec, settings))["options"]["image_size"])
    return {} if size == load_protocol(settings.protocol).image_size else {"sim_image_size": size}


def choose_width_scale(
    model, q_activation: str, val, images: int | None, widths: Sequence[float] = WIDTH_SCALES
) -> tuple[float, dict[float, float]]:
    """The smallest width scale whose physical Top-1 is the best of ``widths``.

    The physical Top-1 is measured on the first ``images`` of ``val`` (None: all of them).

    Returns:
        The chosen scale and the physical Top-1 at each scale tried.
    """
    from graspbench.learning.evaluate import physical_scores

    by_scale = {
        float(s): physical_scores(
            model, q_activation, val, samples=0, images=images, width_scale=s
        ).top1_success
        for s in widths
    }
    best = max(by_scale.values())
    return min(s for s, rate in by_scale.items() if rate == best), by_scale


def train_args(spec: RunSpec, settings: ExperimentSettings) -> TrainArgs:
    """The ``TrainArgs`` of a run: one thread, its folder's checkpoint, the shared budget."""
    return TrainArgs(
        data=run_data(spec, settings),
        out=run_folder(spec, settings) / CHECKPOINT,
        arch=spec.arch,
        loss=spec.loss,
        labels_per_image=spec.labels_per_image,
        epochs=settings.epochs,
        seed=settings.seed,
        sam=spec.sam,
        init=settings.init,
        images=spec.images,
        threads=1,
        width_weight=width_weight(spec.loss),
        patience=settings.patience,
    )


def execute_run(job: tuple[RunSpec, ExperimentSettings, str]) -> dict:
    """Train, evaluate and simulate one run; write its ``result.json``; return its row.

    Raises:
        ExperimentError: Another process is planning, training or evaluating the run
            (its :func:`lock_path` is held), or its folder holds a state it cannot
            continue.
    """
    folder = run_folder(job[0], job[1])
    folder.parent.mkdir(parents=True, exist_ok=True)
    with held_alone(lock_path(folder), lambda: _run_busy(folder)):
        return _train_and_evaluate(job)


def _train_and_evaluate(job: tuple[RunSpec, ExperimentSettings, str]) -> dict:
    from graspbench.learning.checkpoint import load_checkpoint
    from graspbench.learning.data import GraspDataset
    from graspbench.learning.train import ResumeError, train
    from graspbench.protocols.runner import ResumeRefused, run_protocol
    from graspbench.protocols.spec import load_protocol

    spec, settings, data_hash = job
    folder = run_folder(spec, settings)
    checkpoint = folder / CHECKPOINT
    data = run_data(spec, settings)
    args = train_args(spec, settings)
    previous = _trained_record(spec, settings, data_hash)
    if previous is not None:
        # Only the evaluation changed: the checkpoint is this run's. The earlier record
        # stays until this one replaces it, since it is all that says the run was trained.
        epochs_run = int(previous["row"]["epochs"])
        train_seconds = float(previous["row"]["train_seconds"])
    else:
        # A result left by an earlier version of this run must not outlive a rerun that fails.
        (folder / RESULT).unlink(missing_ok=True)
        try:  # an interrupted run continues from its last finished epoch
            trained = train(args, progress=False, resume=True)
        except ResumeError as exc:  # its state was made with other settings or data
            if not settings.overwrite:
                raise ExperimentError(
                    f"{folder} holds a training state this run cannot continue ({exc}); "
                    "use --overwrite to train it afresh, or another --runs folder"
                ) from None
            shutil.rmtree(folder)
            trained = train(args, progress=False)
        epochs_run = trained.meta.get("epochs_run", settings.epochs)
        train_seconds = trained.meta["total_seconds"]
    trained_at = time.perf_counter()
    model, meta = load_checkpoint(checkpoint)
    val = GraspDataset(data, "val", labels_per_image=None)
    offline = evaluate_offline(model, meta["q_activation"], val, settings, data_hash, folder)
    # The network sees the protocol's images at the size it was trained on.
    protocol = load_protocol(settings.protocol).with_overrides(
        objects=settings.objects, image_size=int(meta["image_size"])
    )
    # Beside the protocol tables of an earlier evaluation, which stay until the record goes.
    sim_partial = folder / SIM_PARTIAL
    options = {"model": str(checkpoint), "width_scale": offline.width_scale}
    try:  # an interrupted protocol run of this checkpoint and scale goes on
        summary_path = run_protocol(
            protocol, "learned", sim_partial, resume=True, progress=False, planner_options=options
        )
    except ResumeRefused:  # it holds another evaluation's units (or another platform's)
        shutil.rmtree(sim_partial, ignore_errors=True)
        summary_path = run_protocol(
            protocol, "learned", sim_partial, progress=False, planner_options=options
        )
    with open(summary_path, newline="") as handle:
        sim = next(csv.DictReader(handle))
    row = {
        "run": spec.name,
        "arch": spec.arch,
        "sam": spec.sam,
        "loss": spec.loss,
        "labels_per_image": spec.labels_per_image,
        "images": meta["dataset"]["train_images"],
        "epochs": epochs_run,
        "seed": settings.seed,
        "init": settings.init,
        "best_epoch": meta["metrics"]["epoch"],
        "top1": offline.scores.top1,
        "top5": offline.scores.top5,
        "width_mae_px": offline.scores.width_mae_px,
        "angle_mae_deg": offline.scores.angle_mae_deg,
        "accuracy": offline.physical.accuracy,
        "recall": offline.physical.recall,
        "precision": offline.physical.precision,
        "physical_images": offline.physical.images,
        "width_scale": offline.width_scale,
        "physical_top1": offline.by_scale[offline.width_scale],
        "sim_protocol": protocol.name,
        "sim_objects": protocol.objects,
        "sim_attempts": int(sim["attempts"]),
        "sim_successes": int(sim["successes"]),
        "sim_success_rate": float(sim["success_rate"]),
        "sim_ci_low": float(sim["ci_low"]),
        "sim_ci_high": float(sim["ci_high"]),
        "sim_removal_rate": float(sim["removal_rate"]) if sim["removal_rate"] else None,
        "sim_collision_free_ratio": float(sim["collision_free_ratio"]),
        "train_seconds": train_seconds,
        # Training's earlier sittings count, and the evaluation stages of earlier sittings.
        "run_seconds": train_seconds + offline.earlier_seconds + time.perf_counter() - trained_at,
    }
    record = {
        "key": run_key(spec, settings, data_hash),
        "row": row,
        "physical_top1_by_width_scale": {str(s): r for s, r in offline.by_scale.items()},
    }
    if previous is not None:  # what else it said of the training (``continued_from``) holds
        record.update({k: v for k, v in previous.items() if k not in record})
    (folder / RESULT).unlink(missing_ok=True)
    shutil.rmtree(folder / SIM_FOLDER, ignore_errors=True)
    sim_partial.rename(folder / SIM_FOLDER)
    write_text_atomically(folder / RESULT, json.dumps(record, indent=2) + "\n")
    (folder / EVALUATION).unlink(missing_ok=True)
    return row


@dataclass(frozen=True)
class OfflineEvaluation:
    """A run's scores on its validation images, before its protocol run.

    Attributes:
        scores: Top-1, Top-5 and the regression errors on every validation image.
        width_scale: The width scale chosen (:func:`choose_width_scale`).
        by_scale: The physical Top-1 (a fraction) at each width scale tried.
        physical: Accuracy, recall and precision of uniform grasps at ``width_scale``.
        earlier_seconds: What the stages read from ``EVALUATION`` took in earlier sittings
            (0 where this sitting measured them all).
    """

    scores: TopK
    width_scale: float
    by_scale: dict[float, float]
    physical: Physical
    earlier_seconds: float = 0.0


def evaluation_key(settings: ExperimentSettings, data_hash: str, checkpoint: Path) -> dict:
    """What a run's offline evaluation depends on: the checkpoint's bytes, data and settings."""
    import hashlib

    return {
        "checkpoint_sha256": hashlib.sha256(Path(checkpoint).read_bytes()).hexdigest(),
        "data_hash": data_hash,
        "seed": settings.seed,
        "physical_images": settings.physical_images,
        "scale_images": settings.scale_images,
        "widths": list(settings.widths),
    }


def evaluate_offline(
    model, q_activation: str, val, settings: ExperimentSettings, data_hash: str, folder: Path
) -> OfflineEvaluation:
    """Score a run's checkpoint on ``val``: Top-k, the width scale, the physical scores.

    Each stage's result is saved in ``folder``'s ``EVALUATION`` as soon as it is measured,
    and a later call with the same :func:`evaluation_key` reads it instead of measuring it
    again (the width-scale choice executes every scale on the validation images: minutes).
    A file of another key (another checkpoint or evaluation setting) is measured afresh.
    """
    from graspbench.learning.evaluate import PHYSICAL_SAMPLES, physical_scores, top_k

    started = time.perf_counter()
    path = Path(folder) / EVALUATION
    key = evaluation_key(settings, data_hash, Path(folder) / CHECKPOINT)
    saved = _saved_evaluation(path, key)
    earlier = float(saved.get("seconds", 0.0))

    def save(**stage) -> None:
        saved.update(stage, key=key, seconds=earlier + time.perf_counter() - started)
        write_text_atomically(path, json.dumps(saved, indent=2) + "\n")

    if "scores" not in saved:
        save(scores=asdict(top_k(model, q_activation, val)))
    if "by_scale" not in saved:
        scale, by_scale = choose_width_scale(
            model, q_activation, val, settings.scale_images, settings.widths
        )
        save(width_scale=scale, by_scale={str(s): r for s, r in by_scale.items()})
    if "physical" not in saved:
        physical = physical_scores(
            model,
            q_activation,
            val,
            samples=PHYSICAL_SAMPLES,
            seed=settings.seed,
            images=settings.physical_images,
            width_scale=float(saved["width_scale"]),
        )
        save(physical=asdict(physical))
    return OfflineEvaluation(**_read_stages(saved), earlier_seconds=earlier)


def evaluation_seconds(folder: Path) -> float:
    """Seconds the evaluation stages saved in ``folder``'s ``EVALUATION`` took (0: none)."""
    try:
        return float(json.loads((Path(folder) / EVALUATION).read_text()).get("seconds", 0.0))
    except (OSError, ValueError, TypeError, AttributeError):
        return 0.0


def _saved_evaluation(path: Path, key: dict) -> dict:
    """The stages saved in ``path`` under ``key`` (empty: none, unreadable or another key).

    A file whose stages no longer fit the scores' fields (another version's) is empty too,
    to be measured afresh.
    """
    try:
        saved = json.loads(path.read_text())
        if not isinstance(saved, dict) or saved.get("key") != key:
            return {}
        _read_stages(saved)
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return {}
    return saved


def _read_stages(saved: dict) -> dict:
    """The evaluation stages in ``saved``, as :class:`OfflineEvaluation`'s fields.

    Raises:
        ValueError, TypeError, KeyError or AttributeError: a stage does not fit its fields.
    """
    from graspbench.learning.evaluate import Physical, TopK

    stages: dict = {}
    if "scores" in saved:
        stages["scores"] = TopK(**saved["scores"])
    if "by_scale" in saved:
        stages["width_scale"] = float(saved["width_scale"])
        stages["by_scale"] = {float(s): float(r) for s, r in saved["by_scale"].items()}
    if "physical" in saved:
        stages["physical"] = Physical(**saved["physical"])
    return stages


CONTINUED_FILES = (CHECKPOINT, log_path(Path(CHECKPOINT)).name, state_path(Path(CHECKPOINT)).name)
"""What a run continued from the same run under a lower cap takes from its folder."""


def continue_lower_cap(spec: RunSpec, settings: ExperimentSettings, data_hash: str) -> Path | None:
    """Start a run that has no folder yet from the same run under a lower epoch cap.

    A run under cap C and one under a lower cap are the same run up to the lower one's
    last epoch (training resumes exactly, ``learning.train``), so what the lower one
    trained is not trained again. The highest lower cap that serves is used: a finished
    run that patience stopped (``stopped_by``) has this run's outcome, so its folder is
    copied whole, its ``result.json`` given this run's key (and ``continued_from``) and its
    protocol run's ``config.json`` this folder's checkpoint; a finished run that reached
    its cap, or a cut-off one, serves if its folder holds a training state this run can
    continue, whose checkpoint, epoch log and state are copied for this run to train on.
    A finished run made with other settings, and a state trained with other settings or
    data, are not used. The copied checkpoint's metadata still names the lower cap's
    settings and folder.

    Returns:
        The folder continued from, None if none (or this run's folder already exists).

    Raises:
        ExperimentError: Another process holds the run (:func:`lock_path`).
    """
    folder = run_folder(spec, settings)
    if folder.exists():
        return None
    folder.parent.mkdir(parents=True, exist_ok=True)
    with held_alone(lock_path(folder), lambda: _run_busy(folder)):
        if folder.exists():  # another process may have made it since the check above
            return None
        return _continue_from_lower_cap(spec, settings, data_hash, folder)


def _continue_from_lower_cap(
    spec: RunSpec, settings: ExperimentSettings, data_hash: str, folder: Path
) -> Path | None:
    from graspbench.learning.train import ResumeError, check_resumable

    partial = folder.with_name(f".{folder.name}.partial")
    for cap in range(settings.epochs - 1, 0, -1):
        lower = replace(settings, epochs=cap)
        source = run_folder(spec, lower)
        record, stopped, same = None, None, False
        if (source / RESULT).is_file():
            try:
                record = json.loads((source / RESULT).read_text())
                stopped = record_stopped_by(record)
                wanted = run_key(spec, lower, data_hash)
                same = _same_run(record["key"], wanted)
                alike = _same_training(record["key"], wanted)
            except (OSError, ValueError, KeyError, TypeError):
                continue
            if not alike:  # where only the evaluation differs, its state may still serve
                continue
        shutil.rmtree(partial, ignore_errors=True)
        if record is not None and same and stopped == STOP_REASONS[0]:
            shutil.copytree(source, partial)
            record = {
                **record,
                "key": run_key(spec, settings, data_hash),
                "continued_from": source.name,
            }
            write_text_atomically(partial / RESULT, json.dumps(record, indent=2) + "\n")
            _point_protocol_run(partial / SIM_FOLDER, source, folder)
        elif state_path(source / CHECKPOINT).is_file():
            partial.mkdir(parents=True)
            for name in CONTINUED_FILES:
                if (source / name).is_file():
                    shutil.copy2(source / name, partial / name)
            try:
                check_resumable(
                    replace(train_args(spec, settings), out=partial / CHECKPOINT), data_hash
                )
            except ResumeError:
                shutil.rmtree(partial)
                continue
        else:
            continue
        partial.rename(folder)
        return source
    return None


def lock_path(path: Path) -> Path:
    """The hidden file beside ``path`` locked while it is written.

    A run folder's is held while the run is planned, trained and evaluated, a table's
    while its rows are written. It is never renamed or removed, so every writer locks
    the same file.
    """
    return path.with_name(f".{path.name}{LOCK_SUFFIX}")


def _busy(path: Path, doing: str, instead: str) -> ExperimentError:
    return ExperimentError(
        f"{path} is being {doing} by another process: wait for it to end, or {instead}"
    )


def _run_busy(folder: Path) -> ExperimentError:
    return _busy(folder, "planned, trained or evaluated", "leave the run out (--only, --seeds)")


def _point_protocol_run(sim: Path, source: Path, folder: Path) -> None:
    """Make a copied protocol run's ``config.json`` name the copy's checkpoint."""
    config_path = sim / "config.json"
    if not config_path.is_file():
        return
    config = json.loads(config_path.read_text())
    options = config.get("planner_options") or {}
    if options.get("model") == str(source / CHECKPOINT):
        options["model"] = str(folder / CHECKPOINT)
        write_text_atomically(config_path, json.dumps(config, indent=2) + "\n")


def _cached_row(
    spec: RunSpec, settings: ExperimentSettings, data_hash: str, done_only: bool = False
) -> dict | None:
    """The row of a finished run with the same key, None if it must be (re)trained.

    ``done_only`` (a table of the runs done, which trains nothing) only changes the advice
    given for a folder holding a run made with other settings.
    """
    path = run_folder(spec, settings) / RESULT
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
        key, row = record["key"], record["row"]
    except (OSError, ValueError, KeyError, TypeError):
        raise ExperimentError(f"{path}: unreadable run record; delete its folder") from None
    if not _same_run(key, run_key(spec, settings, data_hash)):
        if settings.overwrite:
            return None
        advice = (
            "run the experiment without --done to redo it with --overwrite"
            if done_only
            else "use --overwrite (a run trained alike is only evaluated again)"
        )
        raise ExperimentError(
            f"{path.parent} holds a run made with other settings (another dataset, seed, "
            f"budget or evaluation rule); {advice}, or give another --runs folder"
        )
    return row


TRAINING_KEY_FIELDS = ("spec", "data_hash", "epochs", "seed", "init", "width_weight", "patience")
"""The parts of a run's key that its training depends on; the others set its evaluation."""


def _same_training(saved: dict, wanted: dict) -> bool:
    """Whether two run keys name the same training (their evaluations may differ)."""

    def training(key: dict) -> dict:
        return {field: key.get(field) for field in TRAINING_KEY_FIELDS}

    return _same_run(training(saved), training(wanted))


def _trained_record(spec: RunSpec, settings: ExperimentSettings, data_hash: str) -> dict | None:
    """The record of a finished run in ``spec``'s folder trained as this run would be, else None.

    Its evaluation settings (width scales, validation images) may differ: its checkpoint is
    then this run's, and an ``--overwrite`` evaluates it again instead of training it again
    (a finished run's folder need not keep a training state). The record's key and the
    checkpoint's own metadata must both name this run's training: its settings, its data
    and the best epoch the record reports.
    """
    from graspbench.learning.checkpoint import CheckpointError, load_checkpoint
    from graspbench.learning.train import changed_settings

    folder = run_folder(spec, settings)
    try:
        record = json.loads((folder / RESULT).read_text())
        key, row = record["key"], record["row"]
        epochs, best = int(row["epochs"]), int(row["best_epoch"])
        float(row["train_seconds"])
        if not _same_training(key, run_key(spec, settings, data_hash)):
            return None
        _, meta = load_checkpoint(folder / CHECKPOINT)
        same = (
            meta["dataset"]["manifest_hash"] == data_hash
            and int(meta["metrics"]["epoch"]) == best <= epochs
            and not changed_settings(meta["training"], train_args(spec, settings))
        )
    except (OSError, ValueError, KeyError, TypeError, CheckpointError):
        return None
    return record if same else None


def _same_run(saved: dict, wanted: dict) -> bool:
    """Whether two run keys name the same run: equal but for the path of a run's own dataset.

    The dataset's contents are in the key (its manifest hash), and the folder is named by
    the dataset's folder name, so the same dataset given by another path (relative or
    absolute, or a Ray worker's copy) is the same run.
    """

    def without_path(key: dict) -> dict:
        spec = key.get("spec")
        if not isinstance(spec, dict):
            return key
        return {**key, "spec": {k: v for k, v in spec.items() if k != "data"}}

    return without_path(saved) == without_path(wanted)


def record_stopped_by(record: dict) -> str | None:
    """Why a finished run stopped (a ``STOP_REASONS`` entry), from its ``result.json``.

    Raises:
        KeyError, TypeError, ValueError: If the record lacks its epochs or best epoch.
    """
    key, row = record["key"], record["row"]
    patience = key.get("patience")
    return stopped_by(
        int(row["epochs"]),
        int(row["best_epoch"]),
        int(key["epochs"]),
        None if patience is None else int(patience),
    )


def folder_stopped_by(folder: Path) -> str | None:
    """Why the finished run in ``folder`` stopped (None: no readable ``result.json``)."""
    try:
        return record_stopped_by(json.loads((Path(folder) / RESULT).read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        return None


RUN_STATES = ("done", "evaluating", "training", "not started")
"""What :func:`run_status` says of a run: finished (its ``result.json``), trained but not yet
evaluated to the end (its epoch log meets the stopping rule), cut off while training with a
saved training state or epoch log (it resumes from there), or never begun."""


@dataclass(frozen=True)
class RunStatus:
    """How far one run of an experiment has got, read from its folder (trains nothing).

    Attributes:
        run: The run's name (its table row's ``run``).
        seed: Its training seed.
        init: Its initialisation.
        state: One of ``RUN_STATES``.
        epochs: Epochs trained so far (for a finished run, those it ran).
        best_epoch: The epoch of the best validation Top-1 so far (None: none yet).
        val_top1: That epoch's validation Top-1, a fraction (None: none yet).
        seconds: Training seconds recorded so far, with the evaluation stages saved of an
            evaluating run (a finished run: the whole run's).
        folder: The run's folder.
        sim: A finished run's protocol successes and attempts (None before).
        stopped: Why a finished or evaluating run stopped training, a ``STOP_REASONS``
            entry (None while training).
    """

    run: str
    seed: int
    init: str
    state: str
    epochs: int
    best_epoch: int | None
    val_top1: float | None
    seconds: float
    folder: Path
    sim: tuple[int, int] | None = None
    stopped: str | None = None


def run_status(spec: RunSpec, settings: ExperimentSettings) -> RunStatus:
    """Where ``spec`` under ``settings`` stands: from its ``result.json`` or its epoch log.

    A folder holding a run made with other settings is reported by what it holds; the
    experiment itself refuses it (see :func:`run_grid`).
    """
    folder = run_folder(spec, settings)
    result = folder / RESULT
    best: int | None
    top1: float | None
    sim: tuple[int, int] | None = None
    stopped: str | None = None
    if result.is_file():
        try:
            record = json.loads(result.read_text())
            row = record["row"]
            stopped = record_stopped_by(record)
            state, epochs = RUN_STATES[0], int(row["epochs"])
            best, top1 = int(row["best_epoch"]), float(row["top1"])
            seconds = float(row.get("run_seconds") or row["train_seconds"])
            sim = (int(row["sim_successes"]), int(row["sim_attempts"]))
        except (OSError, ValueError, KeyError, TypeError):
            raise ExperimentError(f"{result}: unreadable run record; delete its folder") from None
    else:
        log = log_path(folder / CHECKPOINT)
        rows: list[dict] = []
        if log.is_file():
            with open(log, newline="") as handle:
                rows = list(csv.DictReader(handle))
        started = bool(rows) or state_path(folder / CHECKPOINT).is_file()
        bests = [row for row in rows if row.get("best") == "1"]
        epochs = len(rows)
        best = int(bests[-1]["epoch"]) if bests else None
        if best is not None:  # a run whose log meets the stopping rule is being evaluated
            stopped = stopped_by(epochs, best, settings.epochs, settings.patience)
        state = RUN_STATES[1] if stopped else RUN_STATES[2] if started else RUN_STATES[3]
        top1 = float(bests[-1]["val_top1"]) if bests else None
        seconds = float(rows[-1]["seconds"]) if rows else 0.0
        if stopped:
            seconds += evaluation_seconds(folder)
    return RunStatus(
        run=spec.name,
        seed=settings.seed,
        init=settings.init,
        state=state,
        epochs=epochs,
        best_epoch=best,
        val_top1=top1,
        seconds=seconds,
        folder=folder,
        sim=sim,
        stopped=stopped,
    )


def _no_setup() -> None:
    """Runs need no per-process state: each builds its own simulator and network."""


def run_grid(
    specs: Iterable[RunSpec],
    settings: ExperimentSettings,
    progress: bool = True,
    executor: Executor | None = None,
) -> Iterator[dict]:
    """Each run's row in ``specs`` order, training only runs not already cached.

    The same as :func:`run_grids` with one settings.
    """
    return run_grids(specs, [settings], progress, executor)


def run_grids(
    specs: Iterable[RunSpec],
    settings: Sequence[ExperimentSettings],
    progress: bool = True,
    executor: Executor | None = None,
    done_only: bool = False,
) -> Iterator[dict]:
    """Each run's row, ``specs`` in order for each settings in order, training the missing.

    The runs of every settings (a table's seeds) share one pool of workers. The datasets,
    the protocols and the cached runs are checked before this returns, so a bad experiment
    fails before any table is opened; the runs themselves happen as rows are taken.

    Args:
        specs: The runs, in table order.
        settings: One block of rows each (a seed, an initialisation).
        progress: Show a progress bar.
        executor: Where the runs train (None: ``settings[0].workers`` local processes). On
            a Ray executor each run is one task of one CPU, given to whichever actor is
            free: the datasets, the object sets and the protocol file, and what a cut-off
            run left in its folder here travel with the job, and each finished run's folder
            is written here as soon as it comes back, so no node needs a shared filesystem
            and an interruption keeps every finished run. The rows are those of a local
            run (a test compares them); a run cut off on the cluster starts again from what
            its folder held here.
        done_only: Train nothing and touch no run folder: yield the rows of the runs
            already done and leave out the others (cut off, not started, or done only
            under a lower epoch cap, which the experiment itself would copy or continue).

    Raises:
        DatasetError: If a dataset cannot be read.
        ProtocolError / UnknownObjectSetError: If the simulated evaluation's protocol or
            object set is unusable (checked here, not after the first training).
        ExperimentError: If a run is listed twice, its folder holds a run made with other
            settings, or (Ray) a path cannot reach the workers.
    """
    from graspbench.learning.checkpoint import manifest_hash
    from graspbench.protocols.spec import load_protocol
    from graspbench.sim.objectsets import object_set

    if executor is not None:
        executor.require()
    specs = list(specs)
    if len(set(specs)) != len(specs):
        raise ExperimentError("an experiment lists the same run twice")
    hashes: dict[str, str] = {}
    plan: list[tuple[RunSpec, ExperimentSettings, str, dict | None]] = []
    folders = [run_folder(spec, each) for each in settings for spec in specs]
    if len(set(folders)) != len(folders):
        raise ExperimentError("an experiment lists the same run twice (a seed given twice?)")
    for each in settings:
        object_set(load_protocol(each.protocol).with_overrides(objects=each.objects).objects)
        for spec in specs:
            data = str(run_data(spec, each))
            if data not in hashes:
                hashes[data] = manifest_hash(read_manifest(Path(data)))
            if not done_only:
                continue_lower_cap(spec, each, hashes[data])
            row = _cached_row(spec, each, hashes[data], done_only)
            if row is not None or not done_only:
                plan.append((spec, each, hashes[data], row))
    todo = [(spec, each, data_hash) for spec, each, data_hash, row in plan if row is None]
    if executor is not None and executor.kind == "ray":
        fresh = _shipped_runs(todo, executor)
    else:
        workers = min(settings[0].workers if settings else 1, max(len(todo), 1))
        fresh = ordered_map(_no_setup, (), execute_run, todo, workers)
    return _rows(plan, fresh, len(todo), progress)


FOLDER_MODE = 0o777
"""A returned run folder's permissions before the umask, as ``mkdir`` makes them."""
SHIPPED_DATA = "files/data"
"""Where a Ray job's datasets are put in its workers' working directory."""
SHIPPED_RUNS = "files/runs"
"""The run folders' root in a Ray worker's working directory."""
SHIPPED_PROTOCOLS = "files/protocols"
"""Where a Ray job's protocol files are put in its workers' working directory."""


def _shipped_path(path: str, what: str) -> str:
    """A path that a Ray job ships as it is: relative, inside the working directory.

    Object folders appear in a run's rows and tables as given, so they travel under the
    same name for the rows to be those of a local run.

    Raises:
        ExperimentError: If the path is absolute, climbs out with ``..`` or is missing.
    """
    candidate = Path(path)
    if candidate.is_absolute() or ".." in candidate.parts:
        raise ExperimentError(
            f"{what} {path}: on Ray, give it relative to the working directory without "
            "'..' (it is shipped under that name, and rows record it as given)"
        )
    if not candidate.exists():
        raise ExperimentError(f"{what} {path} does not exist")
    return path


def _objects_files(objects: str, what: str) -> dict[str, Path]:
    """The files a Ray job ships for an object set (a shipped set, primitives or a folder)."""
    from graspbench.sim.objectsets import SET_NAMES, SHIPPED_SETS, objects_root

    if objects in SHIPPED_SETS:
        return {f"{SHIPPED_OBJECTS}/{objects}": objects_root() / objects}
    if objects in SET_NAMES:  # made in code (the primitives): nothing to ship
        return {}
    return {_shipped_path(objects, what): Path(objects)}


def _shipped_runs(
    todo: Sequence[tuple[RunSpec, ExperimentSettings, str]], executor: Executor
) -> Iterator[dict]:
    """Prepare ``todo`` for a Ray executor now; the rows (in order) as runs come back."""
    from graspbench.protocols.spec import load_protocol
    from graspbench.sim.objectsets import OBJECTS_ENV

    files: dict[str, Path] = {}
    shipped_data: dict[str, str] = {}
    shipped_protocols: dict[str, str] = {}
    jobs = []
    for spec, settings, data_hash in todo:
        protocol = load_protocol(settings.protocol).with_overrides(objects=settings.objects)
        remote_protocol = settings.protocol
        if Path(settings.protocol).suffix == ".toml":  # rows name it by its name, not path
            remote_protocol = shipped_protocols.setdefault(
                settings.protocol,
                f"{SHIPPED_PROTOCOLS}/{len(shipped_protocols)}/{Path(settings.protocol).name}",
            )
            files[remote_protocol] = Path(settings.protocol)
        files.update(_objects_files(protocol.objects, "object folder"))
        data = str(run_data(spec, settings))
        if data not in shipped_data:
            # The folder's own name is kept: a run trained on another dataset is named by it.
            shipped_data[data] = f"{SHIPPED_DATA}/{len(shipped_data)}/{Path(data).name}"
            files[shipped_data[data]] = Path(data)
            objects = str(read_manifest(Path(data))["options"]["objects"])
            files.update(_objects_files(objects, f"the object folder of dataset {data},"))
        remote = replace(
            settings,
            data=Path(shipped_data.get(str(Path(settings.data)), str(settings.data))),
            runs=Path(SHIPPED_RUNS),
            protocol=remote_protocol,
            workers=1,
        )
        there = spec if spec.data is None else replace(spec, data=shipped_data[data])
        folder = run_folder(spec, settings)
        left = folder_archive(folder) if folder.is_dir() else None
        jobs.append((there, remote, data_hash, left))
    results = completed_map(
        _no_setup,
        (),
        execute_shipped,
        jobs,
        executor,
        files=files,
        env_vars={OBJECTS_ENV: SHIPPED_OBJECTS},
    )
    return _in_order(todo, results)


def _in_order(
    todo: Sequence[tuple[RunSpec, ExperimentSettings, str]], results: Iterator[tuple[int, tuple]]
) -> Iterator[dict]:
    """Write each run's folder as it comes back; yield the rows in ``todo`` order."""
    waiting: dict[int, dict] = {}
    for index in range(len(todo)):
        while index not in waiting:
            done, (row, archive) = next(results)
            spec, settings, data_hash = todo[done]
            _put_run(run_folder(spec, settings), archive, run_key(spec, settings, data_hash))
            waiting[done] = row
        yield waiting.pop(index)


def _put_run(folder: Path, archive: bytes, key: dict) -> None:
    """Replace ``folder`` by a run folder that came back, its record keyed for this machine.

    Unpacked beside the folder and renamed into place, so an interruption leaves either
    what the folder held before or the whole returned run (a cut between the two renames
    puts the old folder back).
    """
    folder.parent.mkdir(parents=True, exist_ok=True)
    incoming = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    previous = folder.with_name(f".{folder.name}.replaced")
    try:
        extract_archive(archive, incoming)
        # The worker's key names its copies of the datasets; this machine's names its own.
        record = json.loads((incoming / RESULT).read_text())
        record["key"] = key
        (incoming / RESULT).write_text(json.dumps(record, indent=2) + "\n")
        umask = os.umask(0)
        os.umask(umask)
        incoming.chmod(FOLDER_MODE & ~umask)  # mkdtemp's folder is its owner's only
        if folder.is_dir():
            shutil.rmtree(previous, ignore_errors=True)
            folder.rename(previous)
            incoming.rename(folder)
            shutil.rmtree(previous)
        else:
            incoming.rename(folder)
    finally:
        if not folder.exists() and previous.is_dir():  # cut off between the two renames
            previous.rename(folder)
        shutil.rmtree(incoming, ignore_errors=True)


def execute_shipped(job: tuple[RunSpec, ExperimentSettings, str, bytes | None]) -> tuple:
    """A Ray worker's run: restore what its folder held, run it, return row and folder.

    Returns:
        The run's row and its folder as a zip archive (:func:`folder_archive`).
    """
    spec, settings, data_hash, left = job
    folder = run_folder(spec, settings)
    if folder.is_dir():  # an earlier try of this task on this actor
        shutil.rmtree(folder)
    if left is not None:
        extract_archive(left, folder)
    row = execute_run((spec, settings, data_hash))
    return row, folder_archive(folder)


def _rows(plan, fresh, todo: int, progress: bool) -> Iterator[dict]:
    bar = tqdm(total=len(plan), unit="run", disable=None if progress else True)
    bar.update(len(plan) - todo)
    for spec, settings, _, row in plan:
        if row is None:
            bar.set_description(f"{spec.name} s{settings.seed}")
            row = next(fresh)
            bar.update(1)
        yield {**row, "folder": str(run_folder(spec, settings))}
    bar.close()


def compute_hours(rows: Iterable[dict]) -> tuple[float, int]:
    """The CPU hours of a table's runs (their ``run_seconds``; one thread each).

    Returns:
        The hours, and how many rows lack ``run_seconds`` (runs cached before it was
        recorded; their ``train_seconds`` is counted instead, a lower bound).
    """
    seconds, missing = 0.0, 0
    for row in rows:
        value = row.get("run_seconds")
        if value in (None, ""):
            missing += 1
            value = row.get("train_seconds") or 0.0
        seconds += float(value)
    return seconds / 3600.0, missing


def format_value(value) -> str:
    """A table cell: floats with four decimals, None empty."""
    if value is None:
        return ""
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def write_rows(path: Path, columns: Sequence[str], rows: Iterable[dict]) -> list[dict]:
    """Write a CSV table row by row into ``<path>.partial``, then move it to ``path``.

    An interrupted experiment leaves the partial table (every finished row flushed) and
    never a ``path`` that looks complete.

    Raises:
        ExperimentError: Another process is writing the same table (:func:`lock_path`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    written = []
    with (
        held_alone(
            lock_path(path), lambda: _busy(path, "written", "give this one another --table")
        ),
        replaced_on_success(path, TABLE_PARTIAL) as partial,
        open(partial, "w", newline="") as handle,
    ):
        writer = csv.DictWriter(handle, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({c: format_value(row.get(c)) for c in columns})
            handle.flush()
            written.append(row)
    return written
