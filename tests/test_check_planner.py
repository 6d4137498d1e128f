"""graspbench.check_planner and the example planner."""

import random
from pathlib import Path

import numpy as np
import pytest
from conftest import run_process

import graspbench
from graspbench.grasp import Grasp
from graspbench.planners import PlannerError, load_planner
from graspbench.planners.check import synthetic_observation

ROOT = Path(__file__).resolve().parents[1]


class GlobalRandomPlanner:
    def plan(self, observation, rng):
        return [Grasp(float(np.random.randint(10)), 5.0, 0.0, 10.0)]  # noqa: NPY002


class PythonRandomPlanner:
    def plan(self, observation, rng):
        return [Grasp(float(random.randint(0, 10)), 5.0, 0.0, 10.0)]


class UnseededPlanner:
    def __init__(self):
        self.rng = np.random.default_rng()

    # A continuous draw: two calls agreeing by chance (1 in 100 with integers(100)) would
    # let the planner pass the same-seed rule.
    def plan(self, observation, rng):
        return [Grasp(float(self.rng.uniform(0.0, 100.0)), 5.0, 0.0, 10.0)]


class ScribblingPlanner:
    def plan(self, observation, rng):
        observation.depth[0, 0] = 0.0
        return [Grasp(5.0, 5.0, 0.0, 10.0)]


class EmptyPlanner:
    def plan(self, observation, rng):
        return []


class TuplePlanner:
    def plan(self, observation, rng):
        return [(5.0, 5.0, 0.0, 10.0)]


class OutsidePlanner:
    def plan(self, observation, rng):
        return [Grasp(500.0, 5.0, 0.0, 10.0)]


@pytest.mark.parametrize(
    "planner,message",
    [
        (GlobalRandomPlanner(), "global random generator"),
        (PythonRandomPlanner(), "global random generator"),
        (UnseededPlanner(), "other grasps for the same seed"),
        (ScribblingPlanner(), "modified the observation"),
        (EmptyPlanner(), "returned no grasp"),
        (TuplePlanner(), "returned a tuple, not a Grasp"),
        (OutsidePlanner(), "outside the 128 x 128 px image"),
    ],
)
def test_check_planner_names_the_broken_rule(planner, message):
    with pytest.raises(PlannerError, match=message):
        graspbench.check_planner(planner)


@pytest.mark.parametrize(
    "name", ["random", "mlgsl", "ggcnn2", "examples.my_planner:HighestPointPlanner"]
)
def test_shipped_and_example_planners_keep_the_contract(name, monkeypatch):
    monkeypatch.chdir(ROOT)
    graspbench.check_planner(load_planner(name))
    graspbench.check_planner(load_planner(name), synthetic_observation(48))


def test_the_example_planner_runs_a_protocol(tmp_path):
    result = run_process(
        "run",
        "--planner",
        "examples.my_planner:HighestPointPlanner",
        "--protocol",
        "ci",
        "--objects",
        "primitives",
        "--out",
        tmp_path / "run",
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr
    assert "success rate" in result.stdout
    lines = (tmp_path / "run" / "trials.csv").read_text().splitlines()
    assert len(lines) > 1 and ",examples.my_planner:HighestPointPlanner," in lines[1]


def test_planner_options_reach_any_planner(tmp_path, capsys):
    from graspbench.cli import main

    argv = [
        "run",
        "--planner",
        "mlgsl",
        "--protocol",
        "ci",
        "--objects",
        "primitives",
        "--planner-option",
        "top=2",
        "--planner-option",
        'selection="sample"',
        "--out",
        str(tmp_path / "run"),
    ]
    assert main(argv) == 0
    config = (tmp_path / "run" / "config.json").read_text()
    assert '"top": 2' in config and '"selection": "sample"' in config
    bad = [
        "run",
        "--planner",
        "random",
        "--protocol",
        "ci",
        "--planner-option",
        "top=2",
        "--out",
        str(tmp_path / "bad"),
    ]
    assert main(bad) == 2
    assert "does not take the options top" in capsys.readouterr().err
