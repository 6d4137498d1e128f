import subprocess
import sys

import pytest
from conftest import run_process


def test_version(run_cli):
    result = run_cli("--version")
    assert result.returncode == 0 and result.stdout.startswith("graspbench ")


def test_bench_prints_measured_figures_and_compares_them_with_a_saved_run(tmp_path):
    saved = tmp_path / "bench.json"
    result = run_process(
        "bench",
        *("--attempts", "2", "--image-size", "32", "--label-images", "2", "--workers", "1"),
        *("--planners", "random,mlgsl:channels_last=true", "--plan-calls", "3"),
        *("--train-steps", "1", "--protocols", "ci_clutter", "--protocol-units", "1"),
        *("--json", saved),
    )
    assert result.returncode == 0, result.stderr
    cpu, *lines = result.stdout.splitlines()
    assert cpu.startswith("cpu: ") and "GFLOP/s float32 on 1 thread" in cpu
    assert len(lines) == 14 and lines[0].startswith("physics: ")
    assert "ms at 32x32 px" in lines[1] and "/2 aimed grasps" in lines[2]
    assert "labelling (isolated, 2 images, 1 worker)" in lines[3] and "attempts/s" in lines[3]
    assert lines[5].startswith("CTPG random: ") and "(3 calls, 32 px)" in lines[5]
    assert lines[6].startswith("CTPG mlgsl channels_last=true: ")
    assert lines[7].startswith("training fcn mlgsl K=2, default: ") and "images/s" in lines[7]
    assert lines[8].startswith("training fcn mlgsl K=2, channels-last: ")
    assert lines[10].startswith("training ggcnn2 imgmse K=16, channels-last: ")
    assert lines[11].startswith("protocol ci_clutter with random, 1 worker: ")
    assert "rounds/min" in lines[11] and "(1 units, " in lines[11]
    assert lines[12].startswith("protocol ci_clutter with random, 2 workers: ")
    assert lines[13] == f"figures written to {saved}"
    assert result.stderr == ""  # PyBullet's banners are kept out of the output

    from graspbench.bench import load_bench_report

    document = load_bench_report(saved)
    assert len(document["platform"]["key"]) == 12 and document["settings"]["train_steps"] == 1
    keys = [figure.key for figure in document["figures"]]
    assert "physics/household/5" in keys and "ctpg/mlgsl/channels_last=true/32px/median" in keys
    assert "training/ggcnn2/imgmse/channels-last/32px" in keys and len(keys) == len(set(keys))
    assert all(figure.value > 0 for figure in document["figures"])

    again = run_process(
        "bench", *("--attempts", "1", "--image-size", "32", "--label-images", "0"),
        *("--planners", "random", "--plan-calls", "2", "--train-steps", "0"),
        *("--protocols", "", "--baseline", saved),
    )  # fmt: skip
    assert again.returncode == 0, again.stderr
    tail = again.stdout.splitlines()[5:]
    assert tail[0].startswith("baseline: graspbench ")
    compared = {line.split()[0]: line for line in tail[1:] if "baseline " in line}
    assert set(compared) == {
        "cpu/matmul/1thread", "physics/household/5", "render/32px", "attempt/household/32px",
        "reset/household/32px", "ctpg/random/32px/median", "ctpg/random/32px/p95",
    }  # fmt: skip
    assert all(line.split()[-1].startswith("x") for line in compared.values())
    assert tail[-1].startswith("  not measured this time: labelling/isolated/1w/executed")


def test_figure_speedup_reads_rates_and_durations_the_right_way():
    from graspbench.bench import Figure

    assert Figure("a", 200.0, "steps/s", True).speedup(100.0) == 2.0
    assert Figure("b", 5.0, "ms", False).speedup(10.0) == 2.0
    assert Figure("c", 20.0, "ms", False).speedup(10.0) == 0.5


@pytest.mark.parametrize(
    "content,message",
    [
        (None, "no such file"),
        ("not json", "not a JSON file"),
        ('{"format": 7}', "not a format-1 'graspbench bench --json' file"),
        ('{"format": 1, "figures": [{"key": "x"}]}', "its figures lack key, value"),
    ],
)
def test_a_bad_baseline_is_a_one_line_error_before_anything_runs(
    tmp_path, run_cli, content, message
):
    path = tmp_path / "base.json"
    if content is not None:
        path.write_text(content)
    result = run_cli("bench", "--baseline", path)
    assert result.returncode == 2 and message in result.stderr
    assert result.stderr.count("\n") == 1 and result.stdout == ""


@pytest.mark.parametrize(
    "args,message",
    [
        (("bench", "--image-size", "1"), "below the minimum 2"),
        (("bench", "--attempts", "many"), "'many' is not a whole number"),
        (("launch",), "invalid choice: 'launch'"),
        (("experiment", "labels", "--widths", "1,1.5,1"), "'1,1.5,1' names a number twice"),
        (("experiment", "labels", "--widths", "1,0"), "0.0 is not positive"),
        (("experiment", "labels", "--widths", ","), "',' names no number"),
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


def test_bench_planner_specs_keep_a_module_class_name_and_read_options():
    from graspbench.cli.options import planner_specs

    assert planner_specs("random,examples.my_planner:HighestPointPlanner") == [
        ("random", {}),
        ("examples.my_planner:HighestPointPlanner", {}),
    ]
    assert planner_specs("mlgsl:channels_last=true:top=3,pkg.mod:Cls:width=0.5") == [
        ("mlgsl", {"channels_last": True, "top": 3}),
        ("pkg.mod:Cls", {"width": 0.5}),
    ]
    assert planner_specs("") == []


@pytest.mark.parametrize(
    "args,message",
    [
        (("bench", "--planners", "mlgsl:top"), "cannot import planner 'mlgsl:top'"),
        (("bench", "--planners", "mlgsl:top=3:deep"), "expected KEY=VALUE"),
        (("bench", "--planners", ":top=3"), "names no planner"),
        (("bench", "--solver-residual", "2"), "2.0 m/s is not below 1"),
        (
            ("run", "--planner", "random", "--protocol", "ci", "--solver-residual", "0"),
            "not positive",
        ),
    ],
)
def test_bad_bench_and_solver_arguments_are_one_line_errors(args, message, run_cli):
    result = run_cli(*args)
    assert result.returncode == 2 and message in result.stderr
    assert result.stderr.count("\n") == 1 and result.stdout == ""
