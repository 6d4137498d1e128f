"""Performance benchmarks, measured on the machine they run on.

Figures: one core's float32 arithmetic rate (the yardstick), physics steps per second,
milliseconds per depth render and per complete isolated grasp attempt (scene build + settle
+ render + execute + re-render), labelling speed, planning time per grasp (CTPG), training
images per second on one thread, and whole protocol runs. Each result gives its
:class:`Figure` list; ``bench --json`` saves them with the platform and ``--baseline``
sets them beside a saved run's (:func:`baseline_lines`).
"""

from __future__ import annotations

import contextlib
import json
import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from graspbench.envs.planar_grasp import PlanarGraspEnv
from graspbench.errors import GraspbenchError
from graspbench.grasp import Grasp, wrap_angle
from graspbench.protocols.tables import plural
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX, Camera, CameraIntrinsics
from graspbench.sim.gripper import Gripper
from graspbench.sim.objectsets import object_set
from graspbench.sim.scenes import build_scene
from graspbench.sim.world import SOLVER_RESIDUAL_M_S, World

DEFAULT_OBJECTS = "household"
"""Object set of the benchmark scenes."""


def physics_suffix(solver_residual: float | None) -> str:
    """``/solver_residual=X`` for a figure measured at another solver setting, else ``""``."""
    if solver_residual is None or solver_residual == SOLVER_RESIDUAL_M_S:
        return ""
    return f"/solver_residual={solver_residual:g}"


@dataclass(frozen=True)
class Figure:
    """One measured figure of a benchmark, as saved by ``bench --json``.

    Attributes:
        key: Stable identifier, the same from run to run for the same measurement.
        value: The measurement, in ``unit``.
        unit: Its unit (``steps/s``, ``ms``, ``images/s``, ...).
        higher_is_better: True for a rate, False for a duration.
    """

    key: str
    value: float
    unit: str
    higher_is_better: bool

    def speedup(self, baseline: float) -> float:
        """How many times faster than ``baseline`` (> 1: faster), whatever the unit."""
        if self.higher_is_better:
            return self.value / baseline if baseline else float("inf")
        return baseline / self.value if self.value else float("inf")


@dataclass(frozen=True)
class SimBenchResult:
    """Measured simulator speeds.

    Attributes:
        objects: Object set the scenes were drawn from.
        steps_per_s: Physics steps per second with ``step_objects`` objects and the gripper.
        step_objects: Objects in the scene during the step measurement.
        render_ms: Median milliseconds per depth render at ``image_size``.
        image_size: Square camera side (px).
        attempt_ms: Median milliseconds per complete isolated grasp attempt.
        reset_ms: Median milliseconds of the scene build, settle and first render alone.
        attempt_steps: Median physics steps per grasp execution.
        successes: Successful attempts among ``attempts``.
        attempts: Isolated attempts timed.
        solver_residual: The solver's early-stopping threshold of every scene (m/s).
    """

    objects: str
    steps_per_s: float
    step_objects: int
    render_ms: float
    image_size: int
    attempt_ms: float
    reset_ms: float
    attempt_steps: float
    successes: int
    attempts: int
    solver_residual: float = SOLVER_RESIDUAL_M_S

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        physics = physics_suffix(self.solver_residual)
        settings = f", {physics[1:]}" if physics else ""
        return [
            f"physics: {self.steps_per_s:,.0f} steps/s "
            f"({self.step_objects} {self.objects} objects + gripper{settings})",
            f"depth render: {self.render_ms:.2f} ms at {self.image_size}x{self.image_size} px",
            f"isolated attempt: {self.attempt_ms:.1f} ms median "
            f"(reset {self.reset_ms:.1f} ms; {self.attempt_steps:.0f} steps per execution; "
            f"{self.successes}/{self.attempts} aimed grasps succeeded)",
        ]

    def figures(self) -> list[Figure]:
        """The figures ``bench --json`` saves."""
        size = f"{self.image_size}px"
        physics = physics_suffix(self.solver_residual)
        objects = f"{self.objects}/{self.step_objects}{physics}"
        return [
            Figure(f"physics/{objects}", self.steps_per_s, "steps/s", True),
            Figure(f"render/{size}", self.render_ms, "ms", False),
            Figure(f"attempt/{self.objects}/{size}{physics}", self.attempt_ms, "ms", False),
            Figure(f"reset/{self.objects}/{size}{physics}", self.reset_ms, "ms", False),
        ]


def _median_ms(samples: list[float]) -> float:
    return 1000.0 * statistics.median(samples)


def bench_steps(
    objects: str = DEFAULT_OBJECTS,
    n_steps: int = 2400,
    n_objects: int = 5,
    seed: int = 0,
    solver_residual: float = SOLVER_RESIDUAL_M_S,
) -> float:
    """Physics steps per second in a settled pile of ``n_objects`` with the gripper parked."""
    world = World(solver_residual=solver_residual)
    try:
        Gripper(world.p)
        build_scene(world, object_set(objects), "pile", n_objects, np.random.default_rng(seed))
        start = time.perf_counter()
        world.step(n_steps)
        return n_steps / (time.perf_counter() - start)
    finally:
        world.close()


def bench_render(
    objects: str = DEFAULT_OBJECTS, image_size: int = DEFAULT_IMAGE_SIZE_PX, repeats: int = 50
) -> float:
    """Median milliseconds per depth render of a 5-object pile."""
    world = World()
    try:
        Gripper(world.p)
        build_scene(world, object_set(objects), "pile", 5, np.random.default_rng(0))
        camera = Camera(CameraIntrinsics.for_view(image_size))
        samples = []
        for _ in range(repeats):
            start = time.perf_counter()
            camera.render(world.p)
            samples.append(time.perf_counter() - start)
        return _median_ms(samples)
    finally:
        world.close()


AIMED_OPENING_M = 0.08
"""Opening of the benchmark's aimed grasps, measured on the table plane (m)."""


def aimed_grasp(segmentation: np.ndarray, camera: Camera) -> Grasp:
    """A grasp at the object's pixel centroid across its narrowest image axis.

    A stand-in for a planner, so the benchmark times realistic attempts (contact, closing,
    lifting) rather than misses on the empty table: the closing axis is the minor principal
    axis of the object's pixels, the opening AIMED_OPENING_M.
    """
    rows, cols = np.nonzero(segmentation > 0)
    points = np.column_stack([cols, rows]).astype(float)
    centre = points.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((points - centre).T))
    minor = vectors[:, 0]  # eigenvalues ascend: the first vector spans the narrow side
    angle = wrap_angle(float(np.arctan2(-minor[1], minor[0])))
    width = AIMED_OPENING_M / camera.metres_per_pixel(camera.position[2])
    return Grasp(float(centre[0]), float(centre[1]), angle, width)


def bench_attempts(
    objects: str = DEFAULT_OBJECTS,
    attempts: int = 30,
    image_size: int = DEFAULT_IMAGE_SIZE_PX,
    seed: int = 0,
    solver_residual: float = SOLVER_RESIDUAL_M_S,
) -> tuple[float, float, float, int]:
    """Time complete isolated attempts through the environment.

    Returns:
        Median ms per attempt (reset + step), median ms per reset, median physics steps per
        execution, and the number of successes.
    """
    env = PlanarGraspEnv(
        objects=objects,
        image_size=image_size,
        max_consecutive_failures=1,
        observation_keys=("depth", "segmentation"),
        solver_residual=solver_residual,
    )
    attempt_s, reset_s, steps = [], [], []
    successes = 0
    try:
        for i in range(attempts):
            start = time.perf_counter()
            obs, _ = env.reset(seed=seed + i)
            reset_done = time.perf_counter()
            grasp = aimed_grasp(obs["segmentation"], env.scene.camera)
            _, reward, _, _, info = env.step(
                np.array([grasp.u, grasp.v, grasp.angle, grasp.width], dtype=np.float32)
            )
            end = time.perf_counter()
            attempt_s.append(end - start)
            reset_s.append(reset_done - start)
            steps.append(info["steps"])
            successes += int(reward)
    finally:
        env.close()
    return _median_ms(attempt_s), _median_ms(reset_s), statistics.median(steps), successes


def bench_sim(
    objects: str = DEFAULT_OBJECTS,
    image_size: int = DEFAULT_IMAGE_SIZE_PX,
    attempts: int = 30,
    solver_residual: float = SOLVER_RESIDUAL_M_S,
) -> SimBenchResult:
    """Run every simulator benchmark on one object set."""
    n_objects = 5
    steps_per_s = bench_steps(objects, n_objects=n_objects, solver_residual=solver_residual)
    render_ms = bench_render(objects, image_size)
    attempt_ms, reset_ms, attempt_steps, successes = bench_attempts(
        objects, attempts, image_size, solver_residual=solver_residual
    )
    return SimBenchResult(
        objects=objects,
        steps_per_s=steps_per_s,
        step_objects=n_objects,
        render_ms=render_ms,
        image_size=image_size,
        attempt_ms=attempt_ms,
        reset_ms=reset_ms,
        attempt_steps=attempt_steps,
        successes=successes,
        attempts=attempts,
        solver_residual=solver_residual,
    )


@dataclass(frozen=True)
class LabellingBenchResult:
    """Speed of the dataset generator (physically labelled grasp attempts).

    Attributes:
        scenes: ``isolated`` or ``clutter``.
        images: Images labelled.
        workers: Worker processes.
        seconds: Whole-process wall-clock time of the generation (s), pool start included.
        candidates: Candidates considered.
        executed: Candidates executed physically (passed the descent sweep).
        labels: Successful attempts kept as labels.
        stage_seconds: Worker time per stage (reset, sample, sweep, screen, confirm).
        solver_residual: The solver's early-stopping threshold of the scenes (m/s).
    """

    scenes: str
    images: int
    workers: int
    seconds: float
    candidates: int
    executed: int
    labels: int
    stage_seconds: dict
    solver_residual: float = SOLVER_RESIDUAL_M_S

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        total = sum(self.stage_seconds.values()) or 1.0
        stages = ", ".join(
            f"{k} {100 * v / total:.0f} %" for k, v in sorted(self.stage_seconds.items()) if v
        )
        return [
            f"labelling ({self.scenes}, {self.images} images, {plural(self.workers, 'worker')}): "
            f"{self.executed / self.seconds:.0f} executed attempts/s, "
            f"{self.candidates / self.seconds:.0f} candidates/s, "
            f"{self.labels / self.seconds:.0f} labels/s, {self.images / self.seconds:.2f} images/s",
            f"labelling worker time: {stages}",
        ]

    def figures(self) -> list[Figure]:
        """The figures ``bench --json`` saves."""
        key = f"labelling/{self.scenes}/{self.workers}w{physics_suffix(self.solver_residual)}"
        return [
            Figure(f"{key}/executed", self.executed / self.seconds, "attempts/s", True),
            Figure(f"{key}/labels", self.labels / self.seconds, "labels/s", True),
        ]


def bench_labelling(
    images: int = 40,
    workers: int = 2,
    scenes: str = "isolated",
    objects: str = "train",
    solver_residual: float = SOLVER_RESIDUAL_M_S,
) -> LabellingBenchResult:
    """Generate a throw-away dataset and report how fast grasps were labelled."""
    import tempfile
    from pathlib import Path

    from graspbench.dataset.generate import DatasetOptions, generate_dataset
    from graspbench.dataset.storage import load_dataset

    options = DatasetOptions(
        scenes=scenes,
        images=images,
        objects=objects,
        shard_size=images,
        solver_residual=solver_residual,
    )
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        manifest = generate_dataset(options, Path(folder), workers=workers, progress=False)
        seconds = time.perf_counter() - start
        arrays = load_dataset(Path(folder)).arrays
    return LabellingBenchResult(
        scenes=scenes,
        images=images,
        workers=workers,
        seconds=seconds,
        candidates=int(arrays["attempts"].sum()),
        executed=int(arrays["screened"].sum()),
        labels=int(arrays["num_labels"].sum()),
        stage_seconds=manifest["stage_seconds"],
        solver_residual=solver_residual,
    )


@dataclass(frozen=True)
class PlannerBenchResult:
    """Planning time per grasp (CTPG) of one planner.

    Attributes:
        planner: Planner name.
        calls: Timed ``plan`` calls, one per isolated scene.
        image_size: Square camera side (px).
        median_ms: Median milliseconds per call.
        p95_ms: 95th percentile (ms).
    """

    planner: str
    calls: int
    image_size: int
    median_ms: float
    p95_ms: float
    variant: str = ""

    @property
    def label(self) -> str:
        """The planner's name with its variant (``mlgsl``, ``mlgsl channels_last``)."""
        return f"{self.planner} {self.variant}".strip()

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        return [
            f"CTPG {self.label}: {self.median_ms:.1f} ms median, {self.p95_ms:.1f} ms p95 "
            f"({self.calls} calls, {self.image_size} px)"
        ]

    def figures(self) -> list[Figure]:
        """The figures ``bench --json`` saves."""
        key = f"ctpg/{self.label.replace(' ', '/')}/{self.image_size}px"
        return [
            Figure(f"{key}/median", self.median_ms, "ms", False),
            Figure(f"{key}/p95", self.p95_ms, "ms", False),
        ]


def bench_planner(
    planner: str,
    calls: int = 100,
    objects: str = DEFAULT_OBJECTS,
    image_size: int = DEFAULT_IMAGE_SIZE_PX,
    seed: int = 0,
    options: dict | None = None,
) -> PlannerBenchResult:
    """Time ``plan`` on ``calls`` noisy isolated scenes, as the protocol runner times it.

    Args:
        planner: Planner name.
        calls: Timed calls, one per scene.
        objects: Object set of the scenes.
        image_size: Square camera side (px).
        seed: Seed of the first scene.
        options: The planner's constructor options; they name the result's variant.

    Raises:
        PlannerError: An unknown planner or a bad checkpoint.
    """
    from graspbench.planners import Observation, attach_simulation, load_planner, reset_planner

    instance = load_planner(planner, options)
    env = PlanarGraspEnv(objects=objects, image_size=image_size, noise=True)
    rng = np.random.default_rng(seed)
    samples = []
    try:
        for i in range(calls):
            obs, info = env.reset(seed=seed + i)
            observation = Observation(depth=obs["depth"], intrinsics=info["intrinsics"])
            reset_planner(instance)
            attach_simulation(instance, env, np.random.SeedSequence([seed, i]))
            start = time.perf_counter()
            instance.plan(observation, rng)
            samples.append(time.perf_counter() - start)
    finally:
        env.close()
    return PlannerBenchResult(
        planner=planner,
        calls=calls,
        image_size=image_size,
        median_ms=_median_ms(samples),
        p95_ms=1000.0 * float(np.percentile(samples, 95)),
        variant=" ".join(f"{k}={json.dumps(v)}" for k, v in sorted((options or {}).items())),
    )


@dataclass(frozen=True)
class ProtocolBenchResult:
    """Whole-process speed of a protocol run (pool start and table writing included).

    Attributes:
        protocol: Protocol name.
        kind: Its kind: ``isolated`` (reported as trials/s) or clutter-type (rounds/min).
        planner: Planner name.
        workers: Worker processes.
        units: Trials (isolated) or rounds (clutter-type) played.
        attempts: Grasp attempts made.
        seconds: Wall-clock time of ``run_protocol`` (s).
        solver_residual: The override of the protocol's solver threshold (m/s), if any.
    """

    protocol: str
    kind: str
    planner: str
    workers: int
    units: int
    attempts: int
    seconds: float
    solver_residual: float | None = None

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        rate = (
            f"{self.units / self.seconds:.1f} trials/s"
            if self.kind == "isolated"
            else f"{60 * self.units / self.seconds:.1f} rounds/min, "
            f"{self.attempts / self.seconds:.1f} attempts/s"
        )
        return [
            f"protocol {self.protocol} with {self.planner}, {plural(self.workers, 'worker')}: "
            f"{rate} "
            f"({self.units} units, {self.attempts} attempts in {self.seconds:.1f} s)"
        ]

    def figures(self) -> list[Figure]:
        """The figures ``bench --json`` saves."""
        physics = physics_suffix(self.solver_residual)
        key = f"protocol/{self.protocol}/{self.planner}/{self.workers}w/{self.units}{physics}"
        if self.kind == "isolated":
            return [Figure(key, self.units / self.seconds, "trials/s", True)]
        return [Figure(key, 60 * self.units / self.seconds, "rounds/min", True)]


def bench_protocol(
    protocol: str,
    planner: str = "random",
    workers: int = 1,
    units: int | None = None,
    solver_residual: float | None = None,
) -> ProtocolBenchResult:
    """Run a protocol into a throw-away folder and time it as a user's run would take.

    Args:
        protocol: Protocol name or ``.toml`` path.
        planner: Planner name.
        workers: Worker processes.
        units: Override the trials per object (isolated) or the rounds (clutter-type).
        solver_residual: Override the protocol's solver threshold (m/s).
    """
    import csv
    import tempfile
    from pathlib import Path

    from graspbench.protocols.runner import run_protocol
    from graspbench.protocols.spec import load_protocol

    spec = load_protocol(protocol)
    if units is not None:
        key = "trials_per_object" if spec.kind == "isolated" else "rounds"
        spec = spec.with_overrides(**{key: units})
    spec = spec.with_overrides(solver_residual=solver_residual)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        run_protocol(spec, planner, Path(folder), workers, progress=False)
        seconds = time.perf_counter() - start
        with open(Path(folder) / "trials.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
    return ProtocolBenchResult(
        protocol=spec.name,
        kind=spec.kind,
        planner=planner,
        workers=workers,
        units=len({row["round"] for row in rows}),
        attempts=len(rows),
        seconds=seconds,
        solver_residual=solver_residual,
    )


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run the block on one torch thread, then restore the thread count."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


TRAINING_BENCH_RUNS = (("fcn", "mlgsl", 2), ("ggcnn2", "imgmse", 16))
"""(architecture, loss, labels per image) of the timed training steps: the shipped two."""
LABEL_JITTER_PX = 3
"""Spread of the benchmark's labels around the aimed grasp (px)."""


@dataclass(frozen=True)
class TrainingBenchResult:
    """Speed of one optimiser step of a grasp network on one CPU thread.

    Attributes:
        arch: Network.
        loss: Loss.
        labels_per_image: K labels per image.
        channels_last: Whether the network ran channels-last.
        batch: Images per step.
        image_size: Square image side (px).
        steps: Timed steps (after two untimed ones).
        step_ms: Median milliseconds per step (forward, loss, backward, Adam).
    """

    arch: str
    loss: str
    labels_per_image: int
    channels_last: bool
    batch: int
    image_size: int
    steps: int
    step_ms: float

    @property
    def images_per_s(self) -> float:
        """Training images per second on the one thread."""
        return 1000.0 * self.batch / self.step_ms

    @property
    def layout(self) -> str:
        """``channels-last`` or ``default`` memory layout."""
        return "channels-last" if self.channels_last else "default"

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        return [
            f"training {self.arch} {self.loss} K={self.labels_per_image}, {self.layout}: "
            f"{self.images_per_s:.1f} images/s on 1 thread ({self.step_ms:.0f} ms per step "
            f"of {self.batch} images at {self.image_size} px, median of {self.steps})"
        ]

    def figures(self) -> list[Figure]:
        """The figures ``bench --json`` saves."""
        key = f"training/{self.arch}/{self.loss}/{self.layout}/{self.image_size}px"
        return [Figure(key, self.images_per_s, "images/s", True)]


def bench_training(
    arch: str,
    loss: str,
    labels_per_image: int,
    channels_last: bool = True,
    batch: int = 16,
    steps: int = 5,
    image_size: int = DEFAULT_IMAGE_SIZE_PX,
    seed: int = 0,
) -> TrainingBenchResult:
    """Time the optimiser step of ``graspbench train`` on one thread.

    The batch is ``batch`` depth images of isolated household scenes, each with
    ``labels_per_image`` labels around its aimed grasp; loading and augmentation are left
    out (0.1 ms per image, against tens of milliseconds of network work).
    """
    import torch

    from graspbench.learning.losses import LossWeights, loss_function
    from graspbench.learning.models import build_model, network_input

    rng = np.random.default_rng(seed)
    env = PlanarGraspEnv(
        objects=DEFAULT_OBJECTS, image_size=image_size, observation_keys=("depth", "segmentation")
    )
    depths, labels = [], []
    try:
        for i in range(batch):
            obs, _ = env.reset(seed=seed + i)
            grasp = aimed_grasp(obs["segmentation"], env.scene.camera)
            row = np.array([grasp.u, grasp.v, grasp.angle, grasp.width], dtype=np.float32)
            jitter = rng.uniform(-LABEL_JITTER_PX, LABEL_JITTER_PX, (labels_per_image, 2))
            rows = np.repeat(row[None], labels_per_image, axis=0)
            rows[:, :2] = np.clip(rows[:, :2] + jitter, 0, image_size - 1)
            depths.append(obs["depth"])
            labels.append(rows)
    finally:
        env.close()
    with one_torch_thread():
        torch.manual_seed(seed)
        model = build_model(arch, init="kaiming", channels_last=channels_last).train()
        optimiser = torch.optim.Adam(model.parameters())
        loss_fn = loss_function(loss)
        weights = LossWeights()
        depth = torch.from_numpy(np.stack(depths))[:, None]
        label_tensor = torch.from_numpy(np.stack(labels))
        mask = torch.ones(label_tensor.shape[:2], dtype=torch.bool)

        def step() -> None:
            value = loss_fn(model(network_input(model, depth)), label_tensor, mask, weights)
            optimiser.zero_grad()
            value.backward()
            optimiser.step()

        samples = []
        for i in range(steps + 2):
            start = time.perf_counter()
            step()
            if i >= 2:
                samples.append(time.perf_counter() - start)
    return TrainingBenchResult(
        arch=arch,
        loss=loss,
        labels_per_image=labels_per_image,
        channels_last=channels_last,
        batch=batch,
        image_size=image_size,
        steps=steps,
        step_ms=_median_ms(samples),
    )


BENCH_FORMAT = 1
"""Version of the ``bench --json`` file layout."""


def bench_report(figures: list[Figure], settings: dict) -> dict:
    """The ``bench --json`` document: platform, versions, settings and figures."""
    import datetime

    from graspbench import __version__
    from graspbench.determinism import platform_fingerprint

    return {
        "format": BENCH_FORMAT,
        "graspbench": __version__,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "platform": platform_fingerprint(),
        "settings": settings,
        "figures": [
            {"key": f.key, "value": f.value, "unit": f.unit, "higher_is_better": f.higher_is_better}
            for f in figures
        ],
    }


def save_bench_report(path, figures: list[Figure], settings: dict) -> None:
    """Write :func:`bench_report` to ``path`` as JSON (replaced only once complete)."""
    from graspbench.outputs import replaced_on_success

    with replaced_on_success(path) as partial:
        partial.write_text(json.dumps(bench_report(figures, settings), indent=1) + "\n")


class BenchFileError(GraspbenchError, ValueError):
    """A ``--baseline`` file that is missing or not a ``bench --json`` file."""


def load_bench_report(path) -> dict:
    """A saved ``bench --json`` document, its figures as :class:`Figure` under ``figures``.

    Raises:
        BenchFileError: Missing, unreadable, or not a format-BENCH_FORMAT bench file.
    """
    from pathlib import Path

    path = Path(path)
    try:
        document = json.loads(path.read_text())
    except FileNotFoundError:
        raise BenchFileError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BenchFileError(f"{path}: not a JSON file ({exc.__class__.__name__})") from None
    if not isinstance(document, dict) or document.get("format") != BENCH_FORMAT:
        raise BenchFileError(f"{path}: not a format-{BENCH_FORMAT} 'graspbench bench --json' file")
    try:
        document["figures"] = [
            Figure(str(f["key"]), float(f["value"]), str(f["unit"]), bool(f["higher_is_better"]))
            for f in document["figures"]
        ]
    except (KeyError, TypeError, ValueError):
        raise BenchFileError(
            f"{path}: its figures lack key, value, unit or higher_is_better"
        ) from None
    return document


def baseline_lines(figures: list[Figure], baseline: dict) -> list[str]:
    """Each figure beside the baseline's figure of the same key, with the speed-up.

    The speed-up is > 1 where this run is faster (a higher rate or a shorter time).
    """
    from graspbench.determinism import describe_difference, platform_fingerprint

    here = platform_fingerprint()
    there = baseline.get("platform") or {}
    lines = [
        f"baseline: graspbench {baseline.get('graspbench', '?')} of {baseline.get('date', '?')}"
    ]
    if there.get("key") != here["key"]:
        lines.append(f"  another platform: {describe_difference(here, there)}")
    old = {f.key: f for f in baseline["figures"]}
    width = max((len(f.key) for f in figures), default=0)
    for figure in figures:
        before = old.get(figure.key)
        now = f"{figure.value:,.2f} {figure.unit}"
        if before is None or before.unit != figure.unit:
            lines.append(f"  {figure.key:<{width}}  {now:>22}  (not in the baseline)")
            continue
        then = f"{before.value:,.2f} {before.unit}"
        lines.append(
            f"  {figure.key:<{width}}  {now:>22}  baseline {then:>22}  "
            f"x{figure.speedup(before.value):.2f}"
        )
    missing = [key for key in old if key not in {f.key for f in figures}]
    if missing:
        lines.append(f"  not measured this time: {', '.join(missing)}")
    return lines


MATMUL_SIDE = 1024
"""Side of the square float32 matrices whose product measures one core's arithmetic rate."""


@dataclass(frozen=True)
class CPUBenchResult:
    """One CPU thread's float32 arithmetic rate, the yardstick of the network figures.

    Attributes:
        gflops: Billions of floating-point operations per second of a 1024 x 1024 matrix
            product on one torch thread (the median of ``repeats``).
        repeats: Timed products.
    """

    gflops: float
    repeats: int

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        return [
            f"cpu: {self.gflops:.1f} GFLOP/s float32 on 1 thread "
            f"({MATMUL_SIDE} x {MATMUL_SIDE} matrix product, median of {self.repeats})"
        ]

    def figures(self) -> list[Figure]:
        """The figures ``bench --json`` saves."""
        return [Figure("cpu/matmul/1thread", self.gflops, "GFLOP/s", True)]


def bench_cpu(repeats: int = 10, seed: int = 0) -> CPUBenchResult:
    """Time a float32 matrix product on one torch thread."""
    import torch

    generator = torch.Generator().manual_seed(seed)
    a = torch.rand(MATMUL_SIDE, MATMUL_SIDE, generator=generator)
    b = torch.rand(MATMUL_SIDE, MATMUL_SIDE, generator=generator)
    with one_torch_thread():
        a @ b
        samples = []
        for _ in range(repeats):
            start = time.perf_counter()
            a @ b
            samples.append(time.perf_counter() - start)
    return CPUBenchResult(2 * MATMUL_SIDE**3 / statistics.median(samples) / 1e9, repeats)
