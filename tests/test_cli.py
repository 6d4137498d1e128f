import subprocess
import sys

import pytest
from conftest import run_process


def test_version(run_cli):
    result = run_cli("--version")
    assert result.returncode == 0 and result.stdout.startswith("graspbench ")


def test_bench_prints_measured_figures():
    result = run_process(
        "bench",
        *("--attempts", "2", "--image-size", "32", "--label-images", "2", "--workers", "1"),
        *("--planners", "random,mlgsl", "--plan-calls", "3"),
        *("--protocols", "ci_clutter", "--protocol-units", "1"),
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 9 and lines[0].startswith("physics: ")
    assert "ms at 32x32 px" in lines[1] and "/2 aimed grasps" in lines[2]
    assert "labelling (isolated, 2 images, 1 worker)" in lines[3] and "attempts/s" in lines[3]
    assert lines[5].startswith("CTPG random: ") and "(3 calls, 32 px)" in lines[5]
    assert lines[6].startswith("CTPG mlgsl: ")
    assert lines[7].startswith("protocol ci_clutter with random, 1 worker: ")
    assert "rounds/min" in lines[7] and "(1 units, " in lines[7]
    assert lines[8].startswith("protocol ci_clutter with random, 2 workers: ")
    assert result.stderr == ""  # PyBullet's banners are kept out of the output


@pytest.mark.parametrize(
    "args,message",
    [
        (("bench", "--image-size", "1"), "below the minimum 2"),
        (("bench", "--attempts", "many"), "'many' is not a whole number"),
        (("launch",), "invalid choice: 'launch'"),
    ],
)
def test_bad_arguments_are_one_line_errors(args, message, run_cli):
    result = run_cli(*args)
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in lines[0]


def test_sigterm_stops_a_run_like_ctrl_c(tmp_path):
    """A killed run ends with the one-line interrupt message, its rows intact."""
    import signal
    import time

    out = tmp_path / "run"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "graspbench.cli",
            "run",
            "--planner",
            "random",
            "--protocol",
            "isolated",
            "--workers",
            "2",
            "--out",
            str(out),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not (out / "trials.csv").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert (out / "trials.csv").read_text().startswith("protocol,")


def test_a_signal_while_workers_start_stops_the_pool_with_no_worker_left(monkeypatch):
    """The race behind a worker traceback on SIGTERM: a signal during the pool's start-up."""
    import multiprocessing
    import multiprocessing.pool
    import os
    import signal

    from graspbench.parallel import ordered_map

    start_workers = multiprocessing.pool.Pool._repopulate_pool

    def start_then_interrupt(pool):
        started = start_workers(pool)
        os.kill(os.getpid(), signal.SIGINT)  # once workers are starting, as a user might
        return started

    monkeypatch.setattr(multiprocessing.pool.Pool, "_repopulate_pool", start_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        list(ordered_map(int, (), abs, [-1, -2, -3], 2))
    assert multiprocessing.active_children() == []


def test_options_come_from_the_settings_dataclasses_and_their_docstrings():
    import argparse
    from pathlib import Path

    from graspbench.cli.dataset import DATASET_FIELDS
    from graspbench.cli.fields import add_fields, field_docs, from_args
    from graspbench.cli.train import TRAIN_FIELDS, TRAIN_FLAGS
    from graspbench.dataset.generate import DatasetOptions
    from graspbench.learning.config import TrainArgs

    docs = field_docs(TrainArgs)
    assert docs["epochs"] == "Passes over the training images."
    assert docs["width_weight"].endswith("leaves the width error almost unweighted.")
    parser = argparse.ArgumentParser()
    add_fields(parser, TrainArgs, TRAIN_FIELDS, TRAIN_FLAGS, TrainArgs(Path("."), Path(".")))
    plain = from_args(TrainArgs, parser.parse_args(["--data", "d", "--out", "m.pt"]), TRAIN_FIELDS)
    assert plain == TrainArgs(data=Path("d"), out=Path("m.pt"))
    changed = parser.parse_args(
        ["--data", "d", "--out", "m.pt", "--no-augment", "--physical-val", "3", "--lr", "0.01"]
    )
    args = from_args(TrainArgs, changed, TRAIN_FIELDS)
    assert (args.augment, args.physical_val_images, args.lr) == (False, 3, 0.01)
    assert "Passes over the training images (default: 20)" in parser.format_help()
    with pytest.raises(SystemExit):
        parser.parse_args(["--data", "d", "--out", "m.pt", "--epochs", "0"])
    dataset = argparse.ArgumentParser()
    add_fields(dataset, DatasetOptions, DATASET_FIELDS)
    assert from_args(DatasetOptions, dataset.parse_args([]), DATASET_FIELDS) == DatasetOptions()
