import csv
import subprocess
import sys
from dataclasses import dataclass

import pytest

from graspbench.dataset.generate import DatasetOptions, generate_dataset
from graspbench.sim.gripper import Gripper
from graspbench.sim.world import World

SMALL_IMAGE_PX = 64
ISOLATED = DatasetOptions(
    scenes="isolated",
    images=4,
    objects="primitives",
    seed=3,
    image_size=SMALL_IMAGE_PX,
    attempts=24,
    max_labels=12,
    shard_size=2,
)
"""A 4-image single-object dataset small enough to generate in a second."""

TIMING_COLUMNS = ("plan_ms",)
HANG_TIMEOUT_S = 600
"""Only a guard against a hung command: a loaded 2-core machine ran the bench smoke test
past 120 s."""
TINY_CLUTTER = """
name = "tiny_clutter"
kind = "clutter"
scene = "pile"
objects = "primitives"
num_objects = 3
rounds = 3
max_consecutive_failures = 2
image_size = 48
noise = true
seed = 5
"""
TINY_ISOLATED = """
name = "tiny_isolated"
kind = "isolated"
scene = "isolated"
objects = "primitives"
trials_per_object = 1
max_consecutive_failures = 1
image_size = 48
seed = 3
"""


def rows_without_timing(folder):
    with open(folder / "trials.csv", newline="") as handle:
        return [
            {k: v for k, v in row.items() if k not in TIMING_COLUMNS}
            for row in csv.DictReader(handle)
        ]


def tiny_experiment(data, runs, **changes):
    """Experiment settings for the tiny dataset: one epoch, little physics, the ci protocol."""
    from graspbench.experiments.grid import ExperimentSettings

    options = dict(
        data=data,
        runs=runs,
        epochs=1,
        physical_images=1,
        scale_images=1,
        protocol="ci",
        objects="primitives",
        widths=(1.0, 2.0),
        patience=None,
    )
    return ExperimentSettings(**{**options, **changes})


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """The ISOLATED dataset, generated once per test session (do not modify it)."""
    out = tmp_path_factory.mktemp("isolated")
    generate_dataset(ISOLATED, out, workers=1, progress=False)
    return out


@pytest.fixture
def world():
    w = World()
    yield w
    w.close()


@pytest.fixture
def gripper(world):
    return Gripper(world.p)


@dataclass(frozen=True)
class CliResult:
    """What a command printed and returned, like ``subprocess.CompletedProcess``."""

    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def run_cli(capsys):
    """Run ``graspbench ARGS...`` in this process through ``main(argv)``.

    Subprocesses stay for the few tests that need a real process (signals, the console
    script's re-execution, the C libraries' own output).
    """
    from graspbench.cli import main

    def run(*args) -> CliResult:
        capsys.readouterr()
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's usage errors, --help and --version
            code = exc.code if isinstance(exc.code, int) else 1
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return run


def run_process(*args, **options) -> subprocess.CompletedProcess:
    """``graspbench ARGS...`` in a real process, as the console script runs (libm pinned by
    re-execution; the C libraries' own output on the real streams). ``options`` go to
    ``subprocess.run`` (``env``, ``cwd``)."""
    return subprocess.run(
        [sys.executable, "-m", "graspbench.cli", *(str(a) for a in args)],
        capture_output=True,
        text=True,
        timeout=HANG_TIMEOUT_S,
        **options,
    )
