"""Why a planner lost its isolated trials: each lost grasp, varied in its rebuilt scene.

Every lost trial's scene is rebuilt from its seed (the same objects, pose and noisy depth
the planner saw) and the planner's grasp is varied at its own centre, each variant
executed from the saved state with the labeller's sweep, screen and full confirmation.
The first cause that applies is the trial's:

- ``no_depth``: the centre had no depth reading;
- ``collided``: the gripper touched something before it closed (``trials.csv``'s flag);
- ``too_narrow``: the same centre and angle, opened fully, succeeds;
- ``misrotated``: the same centre at another angle (ROTATIONS steps over 180 degrees),
  opened fully, succeeds;
- ``misplaced``: no angle at that centre succeeds, or the centre is off the object.

Rows go to ``causes.csv`` in the run's folder as each trial is analysed, so a cut
analysis resumes; :func:`cause_table` joins them with the planner's and, given an oracle
run of the same protocol, the oracle's wins per object. No torch: protocol code.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from graspbench.dataset.labeller import LabelConfig, Labeller, max_width_px
from graspbench.errors import GraspbenchError
from graspbench.grasp import Grasp, wrap_angle
from graspbench.parallel import Executor, Worker, map_shipped
from graspbench.protocols.runner import protocol_env
from graspbench.protocols.spec import Protocol
from graspbench.protocols.tables import CAUSES_FILE, CONFIG, read_trials

CAUSES = ("no_depth", "collided", "too_narrow", "misrotated", "misplaced")
"""Causes of a lost trial, in the order they are tested."""
ROTATIONS = 12
"""Angles tried at a lost grasp's centre (15 degree steps), the planner's own first."""
CAUSE_COLUMNS = ("trial", "seed", "object", "cause")


class FailureAnalysisError(GraspbenchError, ValueError):
    """A run whose failures cannot be analysed (not isolated, no run in the folder)."""


@dataclass(frozen=True)
class LostTrial:
    """A trial the planner lost, as ``trials.csv`` records it.

    Attributes:
        trial: The trial's index.
        seed: Its scene seed.
        object: Its object.
        grasp: The executed image-space grasp (px, rad).
        collision: The gripper touched something before closing.
        no_depth: The centre had no depth reading.
    """

    trial: int
    seed: int
    object: str
    grasp: Grasp
    collision: bool
    no_depth: bool


class CauseWorker(Worker):
    """Rebuilds lost trials' scenes and varies their grasps.

    Args:
        protocol: The run's protocol fields (``Protocol.as_dict()``).
    """

    def __init__(self, protocol: dict) -> None:
        self.protocol = Protocol(**protocol)
        self.env = protocol_env(self.protocol, observation_keys=("depth", "segmentation"))

    def __call__(self, lost: LostTrial) -> dict:
        """The trial's ``causes.csv`` row."""
        cause = self._cause(lost)
        return {"trial": lost.trial, "seed": lost.seed, "object": lost.object, "cause": cause}

    def _cause(self, lost: LostTrial) -> str:
        if lost.no_depth:
            return "no_depth"
        if lost.collision:
            return "collided"
        obs, _ = self.env.reset(seed=lost.seed, options={"object": lost.object})
        scene = self.env.scene
        labeller = Labeller.for_scene(scene, obs)
        config = LabelConfig(attempts=1, max_labels=1, confirm=True)
        grasp = lost.grasp
        try:
            row, col = scene.camera.pixel_index(grasp.u, grasp.v)
            full = max_width_px(scene.camera, float(obs["depth"][row, col]))
            for k in range(ROTATIONS):
                angle = wrap_angle(grasp.angle + k * math.pi / ROTATIONS)
                if labeller.attempt(Grasp(grasp.u, grasp.v, angle, full), config):
                    return "too_narrow" if k == 0 else "misrotated"
        finally:
            labeller.gripper.park()
            labeller.restore()
            labeller.release()
        return "misplaced"

    def close(self) -> None:
        """Close the environment."""
        self.env.close()


def lost_trials(run: Path) -> tuple[Protocol, list[LostTrial]]:
    """The run's protocol and the trials it lost.

    Raises:
        FailureAnalysisError: The folder holds no run, or a run of a clutter-type protocol
            (whose scenes depend on the attempts before).
    """
    config_path = run / CONFIG
    if not config_path.is_file():
        raise FailureAnalysisError(f"{run}: no config.json here (not a graspbench run folder)")
    protocol = Protocol(**json.loads(config_path.read_text())["protocol"])
    if protocol.kind != "isolated":
        raise FailureAnalysisError(
            f"{run} ran '{protocol.name}', a {protocol.kind} protocol: causes are analysed for "
            "isolated runs only (a clutter scene depends on the attempts before it)"
        )
    lost = [
        LostTrial(
            trial=int(row["round"]),
            seed=int(row["seed"]),
            object=row["object"],
            grasp=Grasp(
                float(row["u"]), float(row["v"]), float(row["angle"]), float(row["width_px"])
            ),
            collision=row["collision"] == "1",
            no_depth=row["no_depth"] == "1",
        )
        for row in read_trials(run)
        if row["end"] == "failure"
    ]
    return protocol, lost


def analyse_failures(run: Path, workers: int | Executor = 1) -> list[dict]:
    """Find each lost trial's cause and write ``causes.csv`` in ``run`` (resumed if cut).

    Args:
        run: An isolated run's folder.
        workers: Worker processes, or an executor.

    Returns:
        One row per lost trial (trial, seed, object, cause), in trial order.

    Raises:
        FailureAnalysisError: See :func:`lost_trials`.
    """
    protocol, lost = lost_trials(run)
    path = run / CAUSES_FILE
    done: list[dict] = []
    if path.is_file():
        with open(path, newline="") as handle:
            done = list(csv.DictReader(handle))
    finished = {int(row["trial"]) for row in done}
    todo = [t for t in lost if t.trial not in finished]
    executor = workers if isinstance(workers, Executor) else Executor(workers=workers)
    results = map_shipped(CauseWorker, protocol.as_dict(), todo, executor)
    new_file = not path.is_file()
    with open(path, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CAUSE_COLUMNS, lineterminator="\n")
        if new_file:
            writer.writeheader()
        for row in results:
            writer.writerow(row)
            handle.flush()
            done.append({k: str(v) for k, v in row.items()})
    return sorted(done, key=lambda r: int(r["trial"]))


def cause_table(run: Path, causes: list[dict], oracle: Path | None = None) -> str:
    """Per object: trials, the planner's wins, the oracle's, and each loss's cause.

    With an oracle run, the losses on trials the oracle lost too are counted apart (no
    grasp among its candidates won them); they are among the causes as well, mostly
    ``misplaced``.

    Args:
        run: The analysed run.
        causes: Its ``causes.csv`` rows (:func:`analyse_failures`).
        oracle: An oracle run of the same protocol, or None.
    """
    rows = read_trials(run)
    won_by_oracle: set[int] = set()
    if oracle is not None:
        won_by_oracle = {int(r["round"]) for r in read_trials(oracle) if r["end"] == "success"}
    names = sorted({r["object"] for r in rows})
    extra = " oracle wins | losses the oracle lost too |" if oracle else ""
    head = "| object | trials | planner wins |" + extra
    head += "".join(f" {c.replace('_', ' ')} |" for c in CAUSES)
    lines = [head, "| --- " * (3 + 2 * bool(oracle) + len(CAUSES)) + "|"]
    for name in [*names, "all"]:
        mine = [r for r in rows if name in ("all", r["object"])]
        counts = Counter(c["cause"] for c in causes if name in ("all", c["object"]))
        wins = sum(r["end"] == "success" for r in mine)
        line = f"| {name} | {len(mine)} | {wins} |"
        if oracle is not None:
            oracle_won = sum(int(r["round"]) in won_by_oracle for r in mine)
            hopeless = sum(
                r["end"] == "failure" and int(r["round"]) not in won_by_oracle for r in mine
            )
            line += f" {oracle_won} | {hopeless} |"
        line += "".join(f" {counts[c]} |" for c in CAUSES)
        lines.append(line)
    return "\n".join(lines) + "\n"
