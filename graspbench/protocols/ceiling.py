"""The ceiling of an isolated protocol: how many of its trials any top-down planner could win.

Every trial scene is rebuilt from its seed exactly as the runner builds it, and
``candidates`` grasps (the dataset labeller's depth sampler plus uniform draws) are
executed in it, each from the scene's saved state, and confirmed by the benchmark's full
execution. A trial with at least one success is one that some planner could have won with
its single attempt, so the share of such trials bounds every planner's success rate on
the protocol from above, up to the candidates' coverage (more candidates can only raise
it). Success here is the benchmark's: the object is lifted, whether or not the descent
touched the table.

Results go to ``per_trial.csv`` (one row per trial, written as it finishes, so an
interrupted measurement resumes with ``resume``), ``per_object.csv`` with Wilson 95 %
intervals, and ``config.json``. No torch: this is protocol code.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from graspbench.dataset.labeller import LabelConfig, Labeller, draw_candidates
from graspbench.determinism import platform_fingerprint
from graspbench.errors import GraspbenchError
from graspbench.outputs import prepare_folder, replaced_on_success, write_text_atomically
from graspbench.parallel import Executor, Worker, map_shipped
from graspbench.planners.oracle import DEFAULT_CANDIDATES as ORACLE_CANDIDATES
from graspbench.protocols.metrics import wilson_interval
from graspbench.protocols.runner import CANDIDATE_STREAM, Unit, protocol_env, units_of
from graspbench.protocols.spec import Protocol
from graspbench.provenance import package_versions

DEFAULT_CANDIDATES = ORACLE_CANDIDATES
"""Candidate grasps executed per trial scene (the oracle's default too)."""
PER_TRIAL = "per_trial.csv"
PER_OBJECT = "per_object.csv"
CONFIG = "config.json"
TRIAL_COLUMNS = ("trial", "seed", "object", "candidates", "screened", "successes", "solvable")
OBJECT_COLUMNS = ("object", "trials", "solvable", "solvable_rate", "ci_low", "ci_high")


class CeilingError(GraspbenchError, ValueError):
    """A protocol whose ceiling cannot be measured (not isolated, bad options)."""


@dataclass(frozen=True)
class TrialCeiling:
    """What the candidates found in one trial scene.

    Attributes:
        trial: The trial's index in the protocol.
        seed: Its scene seed (as in the protocol's ``trials.csv``).
        object: The object of the scene.
        candidates: Candidates tried.
        screened: Candidates physically executed (the rest were centred off the object).
        successes: Candidates that succeeded under the benchmark's full execution.
        solvable: At least one succeeded.
    """

    trial: int
    seed: int
    object: str
    candidates: int
    screened: int
    successes: int
    solvable: bool


class CeilingWorker(Worker):
    """Rebuilds trial scenes of a protocol and executes candidate grasps in them.

    Args:
        protocol: The protocol's fields (``Protocol.as_dict()``).
        candidates: Candidate grasps executed per trial scene.
    """

    def __init__(self, protocol: dict, candidates: int) -> None:
        self.protocol = Protocol(**protocol)
        self.candidates = candidates
        self.env = protocol_env(self.protocol, observation_keys=("depth", "segmentation"))

    def __call__(self, unit: Unit) -> TrialCeiling:
        """How many candidates win the trial's scene.

        Raises:
            CeilingError: Whatever went wrong, with the trial's index and seed.
        """
        try:
            return self._measure(unit)
        except Exception as exc:
            raise CeilingError(
                f"trial {unit.index} (seed {unit.seed}) failed: {type(exc).__name__}: {exc}"
            ) from None

    def _measure(self, unit: Unit) -> TrialCeiling:
        env, n = self.env, self.candidates
        obs, _ = env.reset(seed=unit.seed, options={"object": unit.object})
        config = LabelConfig(attempts=n, max_labels=n, confirm=True)
        seeds = np.random.SeedSequence([self.protocol.seed, unit.index, CANDIDATE_STREAM])
        grasps = draw_candidates(
            obs["depth"], env.scene.camera, np.random.default_rng(seeds), config
        )
        labeller = Labeller.for_scene(env.scene, obs)
        try:
            labels, stats = labeller.label(grasps, config)
        finally:
            labeller.release()
        return TrialCeiling(
            trial=unit.index,
            seed=unit.seed,
            object=unit.object or "",
            candidates=stats.attempts,
            screened=stats.screened,
            successes=len(labels),
            solvable=bool(labels),
        )

    def close(self) -> None:
        """Close the environment."""
        self.env.close()


def measure_ceiling(
    protocol: Protocol,
    out: Path,
    candidates: int = DEFAULT_CANDIDATES,
    workers: int | Executor = 1,
    progress: bool = True,
    resume: bool = False,
    overwrite: bool = False,
) -> list[TrialCeiling]:
    """Measure the ceiling of an isolated protocol and write its tables to ``out``.

    Args:
        protocol: An isolated protocol (its objects, trials, image size, noise and seed).
        out: Output folder; one that holds a ceiling needs ``resume`` or ``overwrite``.
        candidates: Candidate grasps executed per trial scene.
        workers: Worker processes, or an executor.
        progress: Show a progress bar.
        resume: Continue a ceiling in ``out``, skipping its finished trials.
        overwrite: Replace a ceiling in ``out``.

    Returns:
        One record per trial, in trial order.

    Raises:
        CeilingError: The protocol is not isolated, ``candidates`` is below 1, or ``out``
            holds a ceiling that neither flag allows (or of another protocol, to resume).
    """
    if protocol.kind != "isolated":
        raise CeilingError(
            f"protocol '{protocol.name}' is {protocol.kind}: a ceiling is measured on "
            "isolated protocols only (a clutter round's scenes depend on the planner)"
        )
    if candidates < 1:
        raise CeilingError(f"candidates must be at least 1, got {candidates}")
    config = {
        "protocol": protocol.as_dict(),
        "candidates": candidates,
        "versions": package_versions(),
        "platform": platform_fingerprint(),
    }
    records = _resumed(out, config, resume, overwrite)
    done = {r.trial for r in records}
    units = [u for u in units_of(protocol) if u.index not in done]
    executor = workers if isinstance(workers, Executor) else Executor(workers=workers)
    results = map_shipped(CeilingWorker, protocol.as_dict(), units, executor, candidates)
    if progress:
        results = tqdm(results, total=len(units), desc=f"ceiling {protocol.name}", unit="trial")
    with open(out / PER_TRIAL, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=TRIAL_COLUMNS, lineterminator="\n")
        for record in results:
            writer.writerow({**asdict(record), "solvable": int(record.solvable)})
            handle.flush()
            records.append(record)
    records.sort(key=lambda r: r.trial)
    write_per_object(records, out / PER_OBJECT)
    return records


def _resumed(out: Path, config: dict, resume: bool, overwrite: bool) -> list[TrialCeiling]:
    """Open the output folder (see ``outputs.prepare_folder``); the trials already measured.

    A fresh or overwritten folder gets a header-only ``per_trial.csv`` and ``config.json``.
    """
    per_trial = out / PER_TRIAL
    resuming = prepare_folder(
        out,
        marker=PER_TRIAL,
        owned=(PER_TRIAL, PER_OBJECT, CONFIG),
        what="ceiling",
        resume=resume,
        overwrite=overwrite,
        error=CeilingError,
    )
    if not resuming:
        with open(per_trial, "w", newline="") as handle:
            csv.DictWriter(handle, TRIAL_COLUMNS, lineterminator="\n").writeheader()
        write_text_atomically(out / CONFIG, json.dumps(config, indent=2) + "\n")
        return []
    stored = json.loads((out / CONFIG).read_text()) if (out / CONFIG).is_file() else {}
    if (stored.get("protocol"), stored.get("candidates")) != (
        config["protocol"],
        config["candidates"],
    ):
        raise CeilingError(f"{out} holds a ceiling of another protocol or candidate count")
    if stored.get("platform", {}).get("key") != config["platform"]["key"]:
        raise CeilingError(f"{out} holds a ceiling measured on another platform: use --overwrite")
    with open(per_trial, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return [
        TrialCeiling(
            trial=int(r["trial"]),
            seed=int(r["seed"]),
            object=r["object"],
            candidates=int(r["candidates"]),
            screened=int(r["screened"]),
            successes=int(r["successes"]),
            solvable=r["solvable"] == "1",
        )
        for r in rows
    ]


def write_per_object(records: list[TrialCeiling], path: Path) -> None:
    """Solvable trials per object, and over all (object ``all``), with Wilson intervals."""
    names = sorted({r.object for r in records})
    with replaced_on_success(path) as partial, open(partial, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=OBJECT_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for name in [*names, "all"]:
            rows = [r for r in records if name in ("all", r.object)]
            solvable = sum(r.solvable for r in rows)
            low, high = wilson_interval(solvable, len(rows))
            writer.writerow(
                {
                    "object": name,
                    "trials": len(rows),
                    "solvable": solvable,
                    "solvable_rate": f"{solvable / len(rows):.4f}",
                    "ci_low": f"{low:.4f}",
                    "ci_high": f"{high:.4f}",
                }
            )
