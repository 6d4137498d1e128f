"""``graspbench replay``: watch one trial or round of a run as an animation."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from graspbench.cli.options import positive


def _replay(args: argparse.Namespace) -> int:
    from graspbench.protocols.tables import plural
    from graspbench.replay import SUFFIXES, ReplayError, replay, write_animation

    if args.out is None and not args.gui:
        raise ReplayError("replay needs --out FILE.gif|.mp4|.png, or --gui")
    if args.out is not None and args.out.suffix.lower() not in SUFFIXES:
        raise ReplayError(f"{args.out}: unsupported output; use one of {', '.join(SUFFIXES)}")
    start = time.perf_counter()
    mode = "all" if args.out is not None and args.out.suffix.lower() != ".png" else "closing"
    recording, source = replay(
        args.run, args.round, args.attempt, gui=args.gui, frames=mode if args.out else "none"
    )
    text = (
        f"replayed round {args.round}, {plural(len(recording.attempts), 'attempt')}, "
        f"with the run's {source}: outcomes and steps match the run"
    )
    if args.out is not None:
        write_animation(recording, args.out)
        size_kb = args.out.stat().st_size / 1024
        what = (
            "the last attempt's closing moment"
            if args.out.suffix.lower() == ".png"
            else plural(len(recording.frames), "frame")
        )
        text += (
            f"; {what} written to {args.out} ({size_kb:.0f} KB, "
            f"{time.perf_counter() - start:.1f} s)"
        )
    print(text)
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    replay = commands.add_parser(
        "replay",
        help="rebuild one trial or round of a run and watch it (GIF, MP4, PNG still, or GUI)",
        description="Rebuild a trial or round from a run folder and play it again with the "
        "run's planner; the replayed outcomes must equal the run's rows.",
    )
    replay.add_argument("run", type=Path, metavar="RUN", help="run folder")
    replay.add_argument(
        "--round", type=positive(0), required=True, help="trial or round index (trials.csv)"
    )
    replay.add_argument(
        "--attempt", type=positive(0), help="last attempt of the round to replay (default: all)"
    )
    replay.add_argument(
        "--out",
        type=Path,
        help="FILE.gif or FILE.mp4 (animation; MP4 needs imageio-ffmpeg) or FILE.png (the "
        "moment the gripper closes)",
    )
    replay.add_argument("--gui", action="store_true", help="also show it in PyBullet's window")
    replay.set_defaults(handler=_replay)
