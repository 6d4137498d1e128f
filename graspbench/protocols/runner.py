"""Running a protocol with any planner.

Trials or rounds run in worker processes; their rows stream into ``trials.csv`` in index
order, then ``summary.csv`` and ``per_object.csv`` are written.

Every unit of work (an isolated trial or a clutter round) is a pure function of the
protocol's seed and the unit's index, so the tables are the same for any number of
workers; only the ``*_ms`` timing columns differ between runs.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspbench.determinism import describe_difference, platform_fingerprint
from graspbench.errors import GraspbenchError
from graspbench.grasp import Grasp
from graspbench.outputs import prepare_folder, replaced_on_success
from graspbench.parallel import Executor, Worker, map_workers, shipment, unit_seed
from graspbench.planners import (
    Observation,
    Outcome,
    attach_simulation,
    is_privileged,
    load_planner,
    reset_planner,
    tell_outcome,
)
from graspbench.planners.check import check_planner, synthetic_observation
from graspbench.protocols.progress import Progress
from graspbench.protocols.spec import Protocol
from graspbench.protocols.tables import (
    CAUSES_FILE,
    CONFIG,
    PER_OBJECT,
    SUMMARY,
    TRIALS,
    write_tables,
)
from graspbench.provenance import package_versions
from graspbench.sim.objectsets import object_set, object_set_digest

COLUMNS = (
    "protocol",
    "objects",
    "planner",
    "seed",
    "round",
    "attempt",
    "object",
    "target",
    "success",
    "collision",
    "no_depth",
    "plan_ms",
    "u",
    "v",
    "angle",
    "width_px",
    "x_m",
    "y_m",
    "z_m",
    "yaw",
    "opening_m",
    "lift_height_m",
    "steps",
    "scene_objects",
    "objects_left",
    "end",
)
"""``trials.csv`` columns. Only ``plan_ms`` depends on timing. ``round`` is the unit index
(trial or round), ``seed`` the unit's own seed; ``end`` is set on a unit's last row:
``success``/``failure`` (isolated), ``cleared`` or ``failure_limit`` (clutter)."""
PLANNER_STREAM = 1
"""Spawn key separating the planner's random stream from the scene's."""
CANDIDATE_STREAM = 3
"""Spawn key of the candidate grasps that the ceiling and the oracle execute."""
FLOAT_DIGITS = 6
"""Decimals of floats in ``trials.csv`` (micrometres, microradians, nanoseconds)."""


class RunError(GraspbenchError, ValueError):
    """A run that cannot start (refused output folder, mismatched resume, bad planner)."""


class ResumeRefused(RunError):
    """A refused resume: the folder holds another protocol, planner, checkpoint or platform."""


@dataclass(frozen=True)
class Unit:
    """One isolated trial or clutter round.

    Attributes:
        index: Position in the protocol (the ``round`` column).
        seed: Seed of its scene, derived from (protocol seed, index).
        object: The isolated trial's object, else None.
    """

    index: int
    seed: int
    object: str | None


def units_of(protocol: Protocol) -> list[Unit]:
    """Every unit of a protocol, in index order."""
    if protocol.kind == "isolated":
        names = [spec.name for spec in object_set(protocol.objects)]
        plan: list[str | None] = [name for name in names for _ in range(protocol.trials_per_object)]
    else:
        plan = [None] * protocol.rounds
    return [Unit(i, unit_seed(protocol.seed, i), name) for i, name in enumerate(plan)]


# --- worker side --------------------------------------------------------------------------


def protocol_env(protocol: Protocol, **options):
    """The environment a protocol's trials are played in (``options``: more env arguments)."""
    from graspbench.envs.planar_grasp import PlanarGraspEnv

    return PlanarGraspEnv(
        objects=protocol.objects,
        scene=protocol.scene,
        num_objects=protocol.num_objects,
        image_size=protocol.image_size,
        noise=protocol.noise,
        max_consecutive_failures=protocol.max_consecutive_failures,
        object_scale=protocol.object_scale(),
        solver_residual=protocol.solver_residual,
        **options,
    )


class ProtocolWorker(Worker):
    """Plays units of a protocol: one environment and one planner per worker process.

    Args:
        protocol: The protocol's fields (``Protocol.as_dict()``).
        planner_name: Planner name or ``package.module:ClassName``.
        planner_options: Keyword arguments of the planner.
    """

    def __init__(
        self, protocol: dict, planner_name: str, planner_options: dict | None = None
    ) -> None:
        self.protocol = Protocol(**protocol)
        self.planner_name = planner_name
        self.planner = load_planner(planner_name, planner_options)
        self.env = protocol_env(self.protocol)

    def __call__(self, unit: Unit) -> list[dict]:
        """Play one unit and return its rows.

        Raises:
            RunError: Whatever went wrong, with the unit's index and seed to replay it.
        """
        try:
            return self._play(unit)
        except Exception as exc:
            raise RunError(
                f"trial/round {unit.index} (seed {unit.seed}) failed: {type(exc).__name__}: {exc}"
            ) from None

    def _play(self, unit: Unit) -> list[dict]:
        return play_unit(self.env, self.planner, self.planner_name, self.protocol, unit)

    def close(self) -> None:
        """Close the environment."""
        self.env.close()


def play_unit(
    env,
    planner,
    planner_name: str,
    protocol: Protocol,
    unit: Unit,
    before_step: Callable[[int, Grasp], None] | None = None,
    stop_after: int | None = None,
) -> list[dict]:
    """Play one unit of a protocol in ``env`` with ``planner``; its ``trials.csv`` rows.

    Args:
        env: The protocol's environment (``protocol_env``).
        planner: The planner (its generator is derived from the protocol seed and unit).
        planner_name: Its name, as the rows record it.
        protocol: The protocol.
        unit: The trial or round.
        before_step: Called with (attempt index, grasp) before each attempt is executed
            (a replay renders with it).
        stop_after: End the unit after this many attempts (a replay of one attempt).
    """
    rng = np.random.default_rng(np.random.SeedSequence([protocol.seed, unit.index, PLANNER_STREAM]))
    options = {"object": unit.object} if unit.object else None
    obs, info = env.reset(seed=unit.seed, options=options)
    scene_objects = len(info["objects"])
    reset_planner(planner)
    attach_simulation(
        planner, env, np.random.SeedSequence([protocol.seed, unit.index, CANDIDATE_STREAM])
    )
    rows: list[dict] = []
    done = False
    while not done:
        observation = Observation(depth=obs["depth"], intrinsics=info["intrinsics"])
        start = time.perf_counter()
        grasps = planner.plan(observation, rng)
        plan_ms = 1000.0 * (time.perf_counter() - start)
        grasp = _first_grasp(grasps, planner_name, info["intrinsics"])
        if before_step is not None:
            before_step(len(rows), grasp)
        action = np.array([grasp.u, grasp.v, grasp.angle, grasp.width], dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        outcome = Outcome(bool(reward > 0), bool(info["collision"]), float(info["lift_height"]))
        tell_outcome(planner, grasp, outcome)
        done = terminated or truncated or protocol.kind == "isolated"
        end = ""
        if done and protocol.kind == "isolated":
            end = "success" if reward else "failure"
        elif done:
            end = "cleared" if terminated else "failure_limit"
        rows.append(
            {
                "protocol": protocol.name,
                "objects": protocol.objects,
                "planner": planner_name,
                "seed": unit.seed,
                "round": unit.index,
                "attempt": len(rows),
                "object": unit.object or info["object"] or info["target"] or "",
                "target": info["target"] or "",
                "success": int(reward > 0),
                "collision": int(info["collision"]),
                "no_depth": int(info["no_depth"]),
                "plan_ms": plan_ms,
                "u": grasp.u,
                "v": grasp.v,
                "angle": grasp.angle,
                "width_px": grasp.width,
                "x_m": info["x"],
                "y_m": info["y"],
                "z_m": info["z"],
                "yaw": info["yaw"],
                "opening_m": info["opening"],
                "lift_height_m": info["lift_height"],
                "steps": info["steps"],
                "scene_objects": scene_objects,
                "objects_left": len(info["objects"]),
                "end": end,
            }
        )
        if stop_after is not None and len(rows) >= stop_after:
            break
    return rows


def _first_grasp(grasps, name: str, intrinsics: dict) -> Grasp:
    if not grasps or not isinstance(grasps[0], Grasp):
        raise RunError(f"planner '{name}' returned no Grasp (got {grasps!r:.80})")
    grasp = grasps[0]
    if not (0 <= grasp.u <= intrinsics["width"] - 1 and 0 <= grasp.v <= intrinsics["height"] - 1):
        raise RunError(f"planner '{name}' returned a grasp outside the image: {grasp}")
    return grasp


# --- driver side --------------------------------------------------------------------------


def format_value(value) -> str:
    """A ``trials.csv`` cell: floats with FLOAT_DIGITS decimals, the rest as text."""
    if isinstance(value, float | np.floating):
        return "nan" if math.isnan(value) else f"{float(value):.{FLOAT_DIGITS}f}"
    return str(value)


def config_of(
    protocol: Protocol,
    planner: str,
    planner_options: dict | None = None,
    planner_files: dict | None = None,
) -> dict:
    """What ``config.json`` records: protocol, planner, options, objects, versions, platform.

    ``planner_files`` is what a planner's optional ``files()`` reports (a checkpoint's
    digest), recorded only when it reports something.
    """
    return {
        "protocol": protocol.as_dict(),
        "objects_digest": object_set_digest(protocol.objects),
        "planner": planner,
        "planner_options": planner_options or {},
        **({"planner_files": planner_files} if planner_files else {}),
        "versions": package_versions(),
        "platform": platform_fingerprint(),
    }


def planner_files(planner) -> dict:
    """The files a built planner's outcomes depend on, by digest (its optional ``files()``)."""
    files = getattr(planner, "files", None)
    return dict(files()) if callable(files) else {}


def _completed_rows(path: Path) -> list[dict]:
    """The rows of the units that finished (a unit's last row carries ``end``)."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    finished = {row["round"] for row in rows if row["end"]}
    return [row for row in rows if row["round"] in finished]


def _has_rows(path: Path) -> bool:
    with open(path, newline="") as handle:
        return sum(1 for _ in handle) > 1


def prepare_output(
    out: Path, config: dict, resume: bool, overwrite: bool, units: int | None = None
) -> set[int]:
    """Create or reopen the output folder; the indices of units already done.

    Args:
        out: The run's folder.
        config: What ``config.json`` is to record (see :func:`config_of`).
        resume: Continue the run in ``out``.
        overwrite: Replace the run in ``out``.
        units: The protocol's number of units; a run that recorded no planner files is
            reused only when it has them all (None: never).

    Raises:
        RunError: If the folder holds another run and neither flag allows it.
        ResumeRefused: If a resume does not match the stored configuration.
    """
    trials = out / TRIALS
    if trials.is_file() and not _has_rows(trials):
        trials.unlink()  # a run that failed before its first row left only a header
    resuming = prepare_folder(
        out,
        marker=TRIALS,
        owned=(TRIALS, SUMMARY, PER_OBJECT, CONFIG, CAUSES_FILE),
        what="run's tables",
        resume=resume,
        overwrite=overwrite,
        error=RunError,
    )
    done: set[int] = set()
    if resuming:
        stored = json.loads((out / CONFIG).read_text()) if (out / CONFIG).exists() else {}
        if (
            stored.get("protocol") != config["protocol"]
            or stored.get("planner") != config["planner"]
            or stored.get("planner_options", {}) != config["planner_options"]
        ):
            raise ResumeRefused(
                f"{out} holds a run of another protocol or planner; cannot resume it"
            )
        # A run made before planner files were recorded cannot say which checkpoint made
        # it: it may be reused when finished, never continued.
        unrecorded = "planner_files" not in stored and "planner_files" in config
        if not unrecorded and stored.get("planner_files", {}) != config.get("planner_files", {}):
            raise ResumeRefused(
                f"{out} holds a run made with other planner files (another checkpoint); "
                "resuming it would mix two models: use --overwrite"
            )
        stored_platform = stored.get("platform")
        if stored_platform and stored_platform.get("key") != config["platform"]["key"]:
            raise ResumeRefused(
                f"{out} holds a run made on another platform ("
                f"{describe_difference(stored_platform, config['platform'])}); resuming it "
                "here would mix rows of two platforms: use --overwrite"
            )
        rows = _completed_rows(trials)
        # Rewrite without the rows of a unit that was cut off mid-way.
        with replaced_on_success(trials) as partial, open(partial, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS, lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        done = {int(row["round"]) for row in rows}
        if unrecorded:
            if units is None or len(done) < units:
                raise ResumeRefused(
                    f"{out} holds an unfinished run that recorded no planner files (made "
                    "before checkpoints were recorded); finishing it might mix two models: "
                    "use --overwrite"
                )
            return done  # finished: reused as it is, its record left as it was
    (out / CONFIG).write_text(json.dumps(config, indent=2) + "\n")
    return done


def run_protocol(
    protocol: Protocol,
    planner: str,
    out: Path,
    workers: int = 1,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    planner_options: dict | None = None,
    executor: Executor | None = None,
) -> Path:
    """Run every unit of ``protocol`` with ``planner`` and write the tables into ``out``.

    Args:
        protocol: The resolved protocol.
        planner: Planner name or ``package.module:ClassName``.
        out: Output folder.
        workers: Worker processes (spawned; each loads the planner once).
        resume: Continue a run in ``out``, skipping finished units.
        overwrite: Replace a run in ``out``.
        progress: Show a progress bar.
        planner_options: Keyword arguments of the planner (e.g. ``{"model": path}``),
            recorded in ``config.json``.
        executor: Where the units run (default: ``workers`` local processes). A Ray
            executor gives the same tables; the files the workers need travel with it.

    Returns:
        The path of ``summary.csv``.
    """
    # Fail fast, before any file is written: an unknown or unbuildable planner (a missing
    # or corrupt checkpoint), one that breaks the planner contract, or a bad object set.
    built = load_planner(planner, planner_options)
    if not is_privileged(built):
        # A privileged planner (the oracle) plans only on a simulated scene.
        check_planner(built, synthetic_observation(protocol.image_size), name=planner)
    object_set(protocol.objects)
    executor = executor or Executor(workers=workers)
    executor.require()
    units = units_of(protocol)
    config = config_of(protocol, planner, planner_options, planner_files(built))
    done = prepare_output(out, config, resume, overwrite, units=len(units))
    todo = [unit for unit in units if unit.index not in done]
    trials = out / TRIALS
    new_file = not trials.exists()
    with open(trials, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS, lineterminator="\n")
        if new_file:
            writer.writeheader()
            handle.flush()
        bar = Progress(
            total=len(units),
            done=len(done),
            unit="trial" if protocol.kind == "isolated" else "round",
            label=f"{protocol.name} / {planner}",
            enabled=progress,
        )
        for rows in _results(protocol, planner, todo, executor, planner_options):
            writer.writerows({k: format_value(v) for k, v in row.items()} for row in rows)
            handle.flush()
            clutter = protocol.kind != "isolated"
            bar.update(
                attempts=len(rows),
                successes=sum(int(row["success"]) for row in rows),
                placed=rows[0]["scene_objects"] if clutter else 0,
            )
        bar.close()
    return write_tables(out)


def _results(
    protocol: Protocol,
    planner: str,
    todo: list[Unit],
    executor: Executor,
    planner_options: dict | None = None,
):
    """Rows of each unit, in index order, from the executor's workers (or this process)."""
    ship = shipment(executor, protocol.objects, planner_options)
    return map_workers(
        ProtocolWorker,
        ({**protocol.as_dict(), "objects": ship.objects}, planner, ship.options),
        todo,
        executor,
        files=ship.files,
        env_vars=ship.env_vars,
    )
