"""``graspbench replay`` and ``report --gallery``: watch what a run's attempts did.

A trial or round is rebuilt from its run folder (``config.json`` and ``trials.csv``) and
played again with the run's planner, so the replay is the run itself (the same
determinism): its outcome and simulated steps must equal the rows', and a mismatch is an
error. A planner that cannot be loaded here (a plug-in that is not installed) is replaced
by the grasps the rows recorded, which are rounded to 6 decimals, and the replay says so.

Frames are rendered every FRAME_EVERY_STEPS simulation steps by PyBullet's TinyRenderer
(no display needed): a third-person colour view of the table and gripper beside the depth
image the planner saw with its grasp drawn on it, and the attempt's outcome as a caption.
Rendering only reads the simulation, so it cannot change what happens.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pybullet

from graspbench import __version__
from graspbench.errors import GraspbenchError
from graspbench.grasp import Grasp
from graspbench.outputs import replaced_on_success
from graspbench.planners import is_privileged
from graspbench.protocols.runner import format_value, play_unit, protocol_env, units_of
from graspbench.protocols.spec import Protocol
from graspbench.protocols.tables import (
    CONFIG,
    TRIALS,
    read_trials,
    repeats_previous,
)

FRAME_EVERY_STEPS = 12
"""Simulation steps (of 1/240 s) between frames: 20 frames per simulated second."""
GIF_COLOURS = 128
"""Palette size of GIF frames: enough for the view's shading, half the file of 256."""
GIF_FRAME_MS = 100
"""Display time of a GIF frame (ms): half speed, slow enough to watch a grasp close."""
VIEW_SIZE_PX = (320, 240)
"""Width and height of the third-person view."""
VIEW_EYE_M = (0.24, -0.27, 0.24)
VIEW_TARGET_M = (0.0, 0.0, 0.03)
"""Where the third-person camera stands and looks (world frame, m)."""
VIEW_FOV_DEG = 45.0
VIEW_NEAR_M, VIEW_FAR_M = 0.05, 3.0
CAPTION_HEIGHT_PX = 22
GUI_STEP_S = 1.0 / 240.0
"""Wall-clock pause per step in ``--gui`` mode, so the window shows real time."""
DROP_RISE_M = 0.02
"""A failed attempt whose best-lifted object rose at least this far (m) held it, then lost it."""
FAILURE_KINDS = ("collided", "repeated", "dropped", "lifted nothing")
"""How ``report --gallery`` sorts failures, first match wins: touched the table or another
object before closing; repeated the previous failed attempt of its round (within
REPEAT_RADIUS_PX); lifted an object DROP_RISE_M or more, then lost it; lifted nothing."""
OUTCOME_COLUMNS = ("success", "collision", "steps", "objects_left", "end")
"""Columns a replayed attempt must reproduce exactly."""
SUFFIXES = (".gif", ".png", ".mp4")
FRAME_MODES = ("all", "closing", "none")
GALLERY_COLUMNS = 3
"""Stills per row of a gallery sheet."""
GALLERY_HEADING_PX = 26
SUCCESS_BGR = (40, 170, 40)
FAILURE_BGR = (40, 40, 210)


class ReplayError(GraspbenchError, ValueError):
    """A run or attempt that cannot be replayed, or a replay that did not reproduce its row."""


@dataclass
class Recording:
    """Frames of a replay, and the moment each attempt began to close.

    Attributes:
        frames: RGB images (H, W, 3) uint8, in order.
        start_frames: Per attempt index, the index of the frame as it began.
        closing_frames: Per attempt index, the index of the first frame after the gripper
            began to close (attempts without depth never close).
        attempts: Per attempt index, its replayed row.
    """

    frames: list[np.ndarray] = field(default_factory=list)
    start_frames: dict[int, int] = field(default_factory=dict)
    closing_frames: dict[int, int] = field(default_factory=dict)
    attempts: dict[int, dict] = field(default_factory=dict)


def read_run(run: Path) -> tuple[dict, list[dict]]:
    """A run folder's ``config.json`` and ``trials.csv`` rows.

    Raises:
        ReplayError: If either is missing or unreadable, or the run was made by another
            graspbench version than the installed one.
    """
    for name in (CONFIG, TRIALS):
        if not (run / name).is_file():
            raise ReplayError(f"{run}: no {name} here (not a graspbench run folder)")
    try:
        config = json.loads((run / CONFIG).read_text())
        rows = read_trials(run)
    except (OSError, ValueError, csv.Error) as exc:
        raise ReplayError(f"{run}: unreadable run files ({exc})") from None
    made_with = config.get("versions", {}).get("graspbench")
    if made_with and made_with != __version__:
        raise ReplayError(
            f"{run} was made with graspbench {made_with}, this is {__version__}: its trials "
            "cannot be rebuilt exactly"
        )
    recorded = config.get("objects_digest")
    if recorded:
        from graspbench.sim.objectsets import object_set_digest

        objects = config.get("protocol", {}).get("objects", "")
        installed = object_set_digest(objects)
        if installed != recorded:
            raise ReplayError(
                f"{run} was made with another '{objects}' object set (digest {recorded}, "
                f"installed {installed}): its scenes cannot be rebuilt"
            )
    return config, rows


def unit_rows(rows: list[dict], round_index: int, attempt: int | None) -> list[dict]:
    """The rows of one round (or trial) up to ``attempt`` (None: all).

    Raises:
        ReplayError: If the round or the attempt is not in the run.
    """
    mine = [r for r in rows if int(r["round"]) == round_index]
    if not mine:
        rounds = sorted({int(r["round"]) for r in rows})
        last = f"0-{rounds[-1]}" if rounds else "none"
        raise ReplayError(f"no round {round_index} in this run (rounds: {last})")
    if attempt is not None:
        if not 0 <= attempt < len(mine):
            raise ReplayError(
                f"round {round_index} has attempts 0-{len(mine) - 1}, not attempt {attempt}"
            )
        mine = mine[: attempt + 1]
    return mine


class RowPlanner:
    """Plays back the grasps a run's rows recorded (when the run's planner is not at hand)."""

    def __init__(self, rows: list[dict]) -> None:
        self.grasps = iter(
            [
                Grasp(float(r["u"]), float(r["v"]), float(r["angle"]), float(r["width_px"]))
                for r in rows
            ]
        )

    def plan(self, observation, rng) -> list[Grasp]:
        """The next recorded grasp."""
        return [next(self.grasps)]


def _planner_for(config: dict, rows: list[dict]) -> tuple[object, str]:
    """The run's own planner, else the rows' grasps; and which it is.

    The planner is used only if it loads here and reads the files the run recorded (the
    same checkpoint).
    """
    from graspbench.planners import load_planner
    from graspbench.protocols.runner import planner_files

    try:
        planner = load_planner(config["planner"], config.get("planner_options") or None)
    except GraspbenchError:
        return RowPlanner(rows), "recorded grasps"
    if planner_files(planner) != config.get("planner_files", {}):
        return RowPlanner(rows), "recorded grasps"
    return planner, "planner"


class _Unrecorded:
    """A privileged planner whose own trial executions (the oracle's) are not filmed."""

    def __init__(self, planner: object, quiet: list[bool]) -> None:
        self._planner = planner
        self._quiet = quiet

    def __getattr__(self, name: str):
        return getattr(self._planner, name)

    def plan(self, observation, rng) -> list[Grasp]:
        """The planner's grasps, with frame recording paused while it tries candidates."""
        self._quiet[0] = True
        try:
            return self._planner.plan(observation, rng)  # type: ignore[attr-defined]
        finally:
            self._quiet[0] = False


class _View:
    """Renders the third-person view and composes frames."""

    def __init__(self, env) -> None:
        self.env = env
        width, height = VIEW_SIZE_PX
        self.view = pybullet.computeViewMatrix(VIEW_EYE_M, VIEW_TARGET_M, (0.0, 0.0, 1.0))
        self.projection = pybullet.computeProjectionMatrixFOV(
            VIEW_FOV_DEG, width / height, VIEW_NEAR_M, VIEW_FAR_M
        )
        self.panel: np.ndarray | None = None
        self.caption = ""
        self.colour = FAILURE_BGR

    def set_attempt(self, grasp: Grasp, caption: str) -> None:
        """The depth panel of the observation the planner saw, with its grasp drawn."""
        depth = self.env.depth
        valid = depth > 0
        low, high = (
            (float(depth[valid].min()), float(depth[valid].max())) if valid.any() else (0, 1)
        )
        scaled = np.clip((depth - low) / max(high - low, 1e-6), 0.0, 1.0)
        grey = (255 * (1.0 - scaled)).astype(np.uint8)
        panel = cv2.applyColorMap(grey, cv2.COLORMAP_VIRIDIS)
        corners = np.round(grasp.rectangle()).astype(np.int32)
        cv2.polylines(panel, [corners], isClosed=True, color=(255, 255, 255), thickness=1)
        height = VIEW_SIZE_PX[1]
        self.panel = cv2.resize(panel, (height, height), interpolation=cv2.INTER_NEAREST)
        self.caption = caption

    def frame(self) -> np.ndarray:
        """One RGB frame: the view, the depth panel, the caption bar."""
        width, height = VIEW_SIZE_PX
        _, _, rgba, _, _ = self.env.scene.world.p.getCameraImage(
            width,
            height,
            viewMatrix=self.view,
            projectionMatrix=self.projection,
            renderer=pybullet.ER_TINY_RENDERER,
        )
        view = cv2.cvtColor(
            np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4), cv2.COLOR_RGBA2BGR
        )
        panel = self.panel if self.panel is not None else np.zeros((height, height, 3), np.uint8)
        image = np.concatenate([view, panel], axis=1)
        bar = np.full((CAPTION_HEIGHT_PX, image.shape[1], 3), 245, np.uint8)
        cv2.putText(bar, self.caption, (6, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, self.colour, 1)
        return cv2.cvtColor(np.concatenate([image, bar], axis=0), cv2.COLOR_BGR2RGB)


def replay(
    run: Path,
    round_index: int,
    attempt: int | None = None,
    gui: bool = False,
    frames: str = "all",
) -> tuple[Recording, str]:
    """Replay one round (or trial) of a run up to ``attempt``, recording frames.

    Args:
        run: The run folder.
        round_index: The unit's index (``round`` in ``trials.csv``).
        attempt: The last attempt to replay (None: the whole round).
        gui: Show it in PyBullet's GUI (needs a display).
        frames: ``all`` (every FRAME_EVERY_STEPS steps), ``closing`` (one still per
            attempt, when its gripper begins to close) or ``none`` (only check outcomes).

    Returns:
        The recording and what drove the replay (``planner`` or ``recorded grasps``).

    Raises:
        ReplayError: For a bad run, round or attempt, a missing display with ``gui``, or
            a replayed attempt whose outcome differs from its row.
    """
    if frames not in FRAME_MODES:
        raise ValueError(f"frames must be one of {FRAME_MODES}, got '{frames}'")
    config, rows = read_run(run)
    wanted = unit_rows(rows, round_index, attempt)
    protocol = Protocol(**config["protocol"])
    units = units_of(protocol)
    if round_index >= len(units):
        raise ReplayError(f"round {round_index} is beyond the protocol's {len(units)} units")
    if gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        raise ReplayError("--gui needs a display, and DISPLAY is not set")
    planner, source = _planner_for(config, wanted)
    try:
        env = protocol_env(protocol, observation_keys=("depth",), gui=gui)
    except pybullet.error:
        raise ReplayError("--gui needs a display; PyBullet could not open its window") from None
    recording = Recording()
    view = _View(env)
    current = [-1]
    quiet = [False]
    if is_privileged(planner):
        planner = _Unrecorded(planner, quiet)

    def on_step(step: int) -> None:
        if quiet[0]:
            return
        if gui:
            time.sleep(GUI_STEP_S)
        closing = env.scene.gripper.closing and current[0] not in recording.closing_frames
        if (frames == "all" and step % FRAME_EVERY_STEPS == 0) or (frames == "closing" and closing):
            recording.frames.append(view.frame())
            if closing:
                recording.closing_frames[current[0]] = len(recording.frames) - 1

    def before_step(index: int, grasp: Grasp) -> None:
        current[0] = index
        row = wanted[index]
        success = bool(int(row["success"]))
        view.colour = SUCCESS_BGR if success else FAILURE_BGR
        view.set_attempt(
            grasp,
            f"round {round_index} attempt {index}: {row['object'] or '(table)'}, "
            + ("lifted" if success else "failed")
            + (", collided before closing" if int(row["collision"]) else "")
            + f" ({config['planner']})",
        )
        if frames != "none":
            recording.frames.append(view.frame())
            recording.start_frames[index] = len(recording.frames) - 1

    try:
        env.scene.world.observers.append(on_step)
        played = play_unit(
            env,
            planner,
            config["planner"],
            protocol,
            units[round_index],
            before_step,
            stop_after=len(wanted),
        )
    finally:
        env.close()
    check_outcomes(played, wanted)
    recording.attempts = dict(enumerate(played))
    return recording, source


def check_outcomes(played: list[dict], wanted: list[dict]) -> None:
    """Raise ReplayError if a replayed attempt differs from its row in OUTCOME_COLUMNS."""
    for row, expected in zip(played, wanted, strict=True):
        for column in OUTCOME_COLUMNS:
            mine = format_value(row[column])
            if mine != expected[column]:
                raise ReplayError(
                    f"round {expected['round']} attempt {expected['attempt']} replayed with "
                    f"{column} {mine}, the run recorded {expected[column]}: this installation "
                    "does not reproduce the run (another platform, object set or version)"
                )


def write_animation(recording: Recording, out: Path, still: int | None = None) -> Path:
    """Write the frames as a GIF, an MP4 (with imageio) or one PNG still.

    Args:
        recording: The replay's frames.
        out: ``.gif``, ``.mp4`` or ``.png``.
        still: For ``.png``: which frame (default: the last attempt's closing moment, or its
            start if it never closed).

    Raises:
        ReplayError: For an unsupported suffix, no frames, or MP4 without imageio.
    """
    from PIL import Image

    suffix = out.suffix.lower()
    if suffix not in SUFFIXES:
        raise ReplayError(f"{out}: unsupported output; use one of {', '.join(SUFFIXES)}")
    if not recording.frames:
        raise ReplayError("the replay rendered no frames")
    out.parent.mkdir(parents=True, exist_ok=True)
    with replaced_on_success(out, suffix=".tmp" + suffix) as partial:
        if suffix == ".png":
            if still is None:
                last = max(recording.start_frames, default=None)
                still = (
                    len(recording.frames) - 1
                    if last is None
                    else recording.closing_frames.get(last, recording.start_frames[last])
                )
            Image.fromarray(recording.frames[still]).save(partial, format="PNG")
        elif suffix == ".gif":
            images = [
                Image.fromarray(f).quantize(colors=128, dither=Image.Dither.NONE)
                for f in recording.frames
            ]
            images[0].save(
                partial,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=GIF_FRAME_MS,
                loop=0,
                optimize=True,
            )
        else:
            try:
                import imageio.v2 as imageio
            except ImportError:
                raise ReplayError(
                    "MP4 needs imageio with ffmpeg (pip install imageio imageio-ffmpeg); "
                    "use .gif or .png"
                ) from None
            imageio.mimsave(partial, recording.frames, fps=1000 // GIF_FRAME_MS, format="FFMPEG")
    return out


def failure_kind(row: dict, previous: dict | None) -> str | None:
    """Which of FAILURE_KINDS a failed attempt is (None for a success)."""
    if int(row["success"]):
        return None
    if int(row["collision"]):
        return "collided"
    if repeats_previous(row, previous):
        return "repeated"
    if float(row["lift_height_m"]) >= DROP_RISE_M:
        return "dropped"
    return "lifted nothing"


def gallery_rows(rows: list[dict], per_kind: int, successes: bool) -> Iterator[tuple[str, dict]]:
    """The first ``per_kind`` attempts of each failure kind (and of successes), in run order."""
    taken: dict[str, int] = {}
    previous = None
    for row in rows:
        kind = failure_kind(row, previous)
        if kind is None and successes:
            kind = "success"
        previous = row
        if kind is not None and taken.get(kind, 0) < per_kind:
            taken[kind] = taken.get(kind, 0) + 1
            yield kind, row


def gallery(run: Path, out: Path, per_kind: int = 3, successes: bool = False) -> list[Path]:
    """Contact sheets of a run's first failures of each kind (and successes), as PNGs.

    Each still is the moment the gripper began to close (the attempt's start for one that
    never closed: no depth under its centre), captioned with round, attempt, object and planner.

    Args:
        run: The run folder.
        out: Folder of the sheets (``<run>-failures.png``, ``<run>-successes.png``).
        per_kind: Stills per kind.
        successes: Also a sheet of the first ``per_kind`` successes.

    Returns:
        The sheets written.

    Raises:
        ReplayError: For a bad run, or a replay that does not reproduce its row.
    """
    from PIL import Image

    _, rows = read_run(run)
    chosen = list(gallery_rows(rows, per_kind, successes))
    last_attempt: dict[int, int] = {}
    for _, row in chosen:
        unit = int(row["round"])
        last_attempt[unit] = max(last_attempt.get(unit, 0), int(row["attempt"]))
    # One replay per round, up to its last chosen attempt, gives every still of the round.
    recordings = {u: replay(run, u, a, frames="closing")[0] for u, a in last_attempt.items()}
    stills: dict[str, list[np.ndarray]] = {}
    for kind, row in chosen:
        recording, attempt = recordings[int(row["round"])], int(row["attempt"])
        index = recording.closing_frames.get(attempt, recording.start_frames[attempt])
        stills.setdefault(kind, []).append(recording.frames[index])
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, kinds in (("failures", FAILURE_KINDS), ("successes", ("success",))):
        if name == "successes" and not successes:
            continue
        sheet = _sheet([(k, stills.get(k, [])) for k in kinds], f"{run.name}: {name}")
        path = out / f"{run.name}-{name}.png"
        with replaced_on_success(path, suffix=".tmp.png") as partial:
            Image.fromarray(sheet).save(partial, format="PNG")
        written.append(path)
    return written


def _sheet(groups: list[tuple[str, list[np.ndarray]]], title: str) -> np.ndarray:
    """Stills in rows of GALLERY_COLUMNS under a heading per group (RGB)."""
    width, height = VIEW_SIZE_PX[0] + VIEW_SIZE_PX[1], VIEW_SIZE_PX[1] + CAPTION_HEIGHT_PX
    blocks = [_heading(title, GALLERY_COLUMNS * width)]
    for kind, images in groups:
        blocks.append(_heading(f"{kind}: {len(images)}", GALLERY_COLUMNS * width))
        for start in range(0, len(images), GALLERY_COLUMNS):
            row = images[start : start + GALLERY_COLUMNS]
            row += [np.full((height, width, 3), 255, np.uint8)] * (GALLERY_COLUMNS - len(row))
            blocks.append(np.concatenate(row, axis=1))
    return np.concatenate(blocks, axis=0)


def _heading(text: str, width: int) -> np.ndarray:
    bar = np.full((GALLERY_HEADING_PX, width, 3), 255, np.uint8)
    cv2.putText(bar, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (20, 20, 20), 1)
    return bar
