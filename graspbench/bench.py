"""Performance benchmarks of the simulator, measured on the machine they run on.

Figures: physics steps per second, milliseconds per depth render, and milliseconds per
complete isolated grasp attempt (scene build + settle + render + execute + re-render).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np

from graspbench.envs.planar_grasp import PlanarGraspEnv
from graspbench.grasp import Grasp, wrap_angle
from graspbench.protocols.tables import plural
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX, Camera, CameraIntrinsics
from graspbench.sim.gripper import Gripper
from graspbench.sim.objectsets import object_set
from graspbench.sim.scenes import build_scene
from graspbench.sim.world import World

DEFAULT_OBJECTS = "household"
"""Object set of the benchmark scenes."""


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

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        return [
            f"physics: {self.steps_per_s:,.0f} steps/s "
            f"({self.step_objects} {self.objects} objects + gripper)",
            f"depth render: {self.render_ms:.2f} ms at {self.image_size}x{self.image_size} px",
            f"isolated attempt: {self.attempt_ms:.1f} ms median "
            f"(reset {self.reset_ms:.1f} ms; {self.attempt_steps:.0f} steps per execution; "
            f"{self.successes}/{self.attempts} aimed grasps succeeded)",
        ]


def _median_ms(samples: list[float]) -> float:
    return 1000.0 * statistics.median(samples)


def bench_steps(
    objects: str = DEFAULT_OBJECTS, n_steps: int = 2400, n_objects: int = 5, seed: int = 0
) -> float:
    """Physics steps per second in a settled pile of ``n_objects`` with the gripper parked."""
    world = World()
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
    objects: str = DEFAULT_OBJECTS, image_size: int = DEFAULT_IMAGE_SIZE_PX, attempts: int = 30
) -> SimBenchResult:
    """Run every simulator benchmark on one object set."""
    n_objects = 5
    steps_per_s = bench_steps(objects, n_objects=n_objects)
    render_ms = bench_render(objects, image_size)
    attempt_ms, reset_ms, attempt_steps, successes = bench_attempts(objects, attempts, image_size)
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
    """

    scenes: str
    images: int
    workers: int
    seconds: float
    candidates: int
    executed: int
    labels: int
    stage_seconds: dict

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


def bench_labelling(
    images: int = 40, workers: int = 2, scenes: str = "isolated", objects: str = "train"
) -> LabellingBenchResult:
    """Generate a throw-away dataset and report how fast grasps were labelled."""
    import tempfile
    from pathlib import Path

    from graspbench.dataset.generate import DatasetOptions, generate_dataset
    from graspbench.dataset.storage import load_dataset

    options = DatasetOptions(scenes=scenes, images=images, objects=objects, shard_size=images)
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

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        return [
            f"CTPG {self.planner}: {self.median_ms:.1f} ms median, {self.p95_ms:.1f} ms p95 "
            f"({self.calls} calls, {self.image_size} px)"
        ]


def bench_planner(
    planner: str,
    calls: int = 100,
    objects: str = DEFAULT_OBJECTS,
    image_size: int = DEFAULT_IMAGE_SIZE_PX,
    seed: int = 0,
) -> PlannerBenchResult:
    """Time ``plan`` on ``calls`` noisy isolated scenes, as the protocol runner times it.

    Raises:
        PlannerError: An unknown planner or a bad checkpoint.
    """
    from graspbench.planners import Observation, load_planner

    instance = load_planner(planner)
    env = PlanarGraspEnv(objects=objects, image_size=image_size, noise=True)
    rng = np.random.default_rng(seed)
    samples = []
    try:
        for i in range(calls):
            obs, info = env.reset(seed=seed + i)
            observation = Observation(depth=obs["depth"], intrinsics=info["intrinsics"])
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
    """

    protocol: str
    kind: str
    planner: str
    workers: int
    units: int
    attempts: int
    seconds: float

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


def bench_protocol(
    protocol: str, planner: str = "random", workers: int = 1, units: int | None = None
) -> ProtocolBenchResult:
    """Run a protocol into a throw-away folder and time it as a user's run would take.

    Args:
        protocol: Protocol name or ``.toml`` path.
        planner: Planner name.
        workers: Worker processes.
        units: Override the trials per object (isolated) or the rounds (clutter-type).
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
    )
