"""``graspbench replay`` and ``report --gallery`` on a tiny clutter run."""

import json

import pytest
from conftest import TINY_CLUTTER
from PIL import Image

from graspbench.protocols.runner import run_protocol
from graspbench.protocols.spec import load_protocol
from graspbench.protocols.tables import read_trials
from graspbench.replay import (
    FRAME_EVERY_STEPS,
    GIF_FRAME_MS,
    VIEW_SIZE_PX,
    ReplayError,
    failure_kind,
    gallery_rows,
    replay,
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay")
    (folder / "tiny.toml").write_text(TINY_CLUTTER.replace("rounds = 3", "rounds = 2"))
    out = folder / "run"
    run_protocol(load_protocol(str(folder / "tiny.toml")), "random", out, progress=False)
    return out


def test_an_attempt_replays_with_its_rows_outcome_and_steps(tiny_run):
    rows = [r for r in read_trials(tiny_run) if r["round"] == "1"]
    recording, source = replay(tiny_run, 1, attempt=len(rows) - 1)
    assert source == "planner"
    assert [str(r["steps"]) for r in recording.attempts.values()] == [r["steps"] for r in rows]
    # A frame as each attempt starts and one per FRAME_EVERY_STEPS simulated steps, the
    # settling after each attempt included.
    steps = sum(int(r["steps"]) for r in rows)
    assert len(recording.frames) >= len(rows) + steps // FRAME_EVERY_STEPS
    width, height = VIEW_SIZE_PX
    assert recording.frames[0].shape[1] == width + height
    assert set(recording.closing_frames) == set(range(len(rows)))


def test_replay_cli_writes_a_gif_and_a_still(tiny_run, tmp_path, run_cli):
    result = run_cli(
        "replay", tiny_run, "--round", "0", "--attempt", "0", "--out", tmp_path / "a.gif"
    )
    assert result.returncode == 0, result.stderr
    assert "outcomes and steps match the run" in result.stdout
    frames = int(result.stdout.split(" frame")[-2].rsplit(" ", 1)[1])
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.size[0] == sum(VIEW_SIZE_PX)
        # Pillow merges identical consecutive frames into one that shows for longer.
        shown = 0
        for index in range(gif.n_frames):
            gif.seek(index)
            shown += gif.info["duration"]
        assert shown == frames * GIF_FRAME_MS
    still = run_cli(
        "replay", tiny_run, "--round", "0", "--attempt", "0", "--out", tmp_path / "a.png"
    )
    assert still.returncode == 0, still.stderr
    with Image.open(tmp_path / "a.png") as png:
        assert png.n_frames == 1


def test_a_replay_that_does_not_reproduce_its_row_is_an_error(tiny_run, tmp_path):
    import shutil

    copy = tmp_path / "edited"
    shutil.copytree(tiny_run, copy)
    lines = (copy / "trials.csv").read_text().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    cells = lines[1].rstrip("\n").split(",")
    cells[header.index("steps")] = str(int(cells[header.index("steps")]) + 1)
    lines[1] = ",".join(cells) + "\n"
    (copy / "trials.csv").write_text("".join(lines))
    with pytest.raises(ReplayError, match="replayed with steps"):
        replay(copy, 0, attempt=0, frames="none")


def test_bad_replay_input_is_one_line(tiny_run, tmp_path, run_cli, monkeypatch):
    cases = [
        ((tmp_path, "--round", "0", "--out", tmp_path / "x.gif"), "no config.json"),
        ((tiny_run, "--round", "9", "--out", tmp_path / "x.gif"), "no round 9"),
        ((tiny_run, "--round", "0", "--attempt", "40", "--out", tmp_path / "x.gif"), "attempts 0-"),
        ((tiny_run, "--round", "0", "--out", tmp_path / "x.avi"), "unsupported output"),
    ]
    for args, message in cases:
        result = run_cli("replay", *args)
        assert result.returncode == 2 and message in result.stderr, (args, result.stderr)
        assert result.stderr.count("\n") == 1
    assert not list(tmp_path.glob("x.*"))
    monkeypatch.delenv("DISPLAY", raising=False)
    result = run_cli("replay", tiny_run, "--round", "0", "--gui")
    assert result.returncode == 2 and "needs a display" in result.stderr
    config = json.loads((tiny_run / "config.json").read_text())
    other = tmp_path / "other"
    other.mkdir()
    (other / "trials.csv").write_text((tiny_run / "trials.csv").read_text())
    config["versions"]["graspbench"] = "0.0.1"
    (other / "config.json").write_text(json.dumps(config))
    result = run_cli("replay", other, "--round", "0", "--out", tmp_path / "x.gif")
    assert result.returncode == 2 and "made with graspbench 0.0.1" in result.stderr
    config = json.loads((tiny_run / "config.json").read_text())
    config["objects_digest"] = "0" * 16
    (other / "config.json").write_text(json.dumps(config))
    result = run_cli("replay", other, "--round", "0", "--out", tmp_path / "x.gif")
    assert result.returncode == 2 and "another 'primitives' object set" in result.stderr


def test_gallery_holds_one_still_per_failure_up_to_n(tiny_run, tmp_path, run_cli):
    rows = read_trials(tiny_run)
    chosen = list(gallery_rows(rows, 1, successes=False))
    kinds = [k for k, _ in chosen]
    assert len(kinds) == len(set(kinds))
    previous = None
    for row in rows:
        kind = failure_kind(row, previous)
        assert (kind is None) == bool(int(row["success"]))
        previous = row
    result = run_cli("report", tiny_run, "--gallery", tmp_path / "g", "--gallery-count", "1")
    assert result.returncode == 0, result.stderr
    with Image.open(tmp_path / "g" / "run-failures.png") as sheet:
        width, height = sheet.size
    still_height = VIEW_SIZE_PX[1] + 22
    rows_of_stills = sum(1 for _ in chosen)
    assert width == 3 * sum(VIEW_SIZE_PX)
    assert height == 26 * 5 + rows_of_stills * still_height
