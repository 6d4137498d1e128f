"""The Ray executor: the same tables and arrays as the local one, errors with their seeds.

Needs the optional extra (``pip install -e '.[ray]'``, which CI installs); skipped without
it. One local Ray instance with 2 CPUs serves the whole module.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ISOLATED, TINY_CLUTTER, TINY_ISOLATED, rows_without_timing, tiny_experiment

from graspbench.dataset.generate import generate_dataset
from graspbench.dataset.storage import load_dataset
from graspbench.parallel import Executor, ExecutorError, completed_map, ordered_map
from graspbench.protocols.runner import RunError, run_protocol
from graspbench.protocols.spec import load_protocol

ray = pytest.importorskip("ray")

RAY = Executor(kind="ray", workers=2)


@pytest.fixture(scope="module", autouse=True)
def ray_instance():
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    yield
    ray.shutdown()


def _both(protocol, planner, tmp_path, options=None):
    local, remote = tmp_path / "local", tmp_path / "ray"
    run_protocol(protocol, planner, local, workers=2, progress=False, planner_options=options)
    run_protocol(protocol, planner, remote, progress=False, planner_options=options, executor=RAY)
    return local, remote


def test_clutter_run_on_ray_equals_the_local_run(tmp_path):
    (tmp_path / "tiny_clutter.toml").write_text(TINY_CLUTTER)
    local, remote = _both(load_protocol(tmp_path / "tiny_clutter.toml"), "random", tmp_path)
    assert rows_without_timing(local) == rows_without_timing(remote)
    # The summary's data row up to its timing columns (CTPG): counts, rates and intervals.
    summary_local = (local / "summary.csv").read_text().splitlines()
    summary_remote = (remote / "summary.csv").read_text().splitlines()
    assert summary_local[0] == summary_remote[0]
    assert summary_local[1].split(",")[:12] == summary_remote[1].split(",")[:12]


def test_shipped_objects_and_checkpoint_reach_the_ray_workers(tmp_path):
    # The household meshes and the default mlgsl checkpoint travel with the job.
    protocol = load_protocol("ci").with_overrides(trials_per_object=1)
    local, remote = _both(protocol, "mlgsl", tmp_path)
    rows = rows_without_timing(remote)
    assert len(rows) == 18 and rows == rows_without_timing(local)


NAN_PLANNER = """
from graspbench.grasp import Grasp
import numpy as np


class NaNPlanner:
    # Keeps the contract on check_planner's synthetic scene, fails on real (noisy) depth.
    def plan(self, observation, rng):
        if len(np.unique(observation.depth)) > 2:
            return [Grasp(float("nan"), 3.0, 0.0, 10.0)]
        return [Grasp(3.0, 3.0, 0.0, 10.0)]
"""


def test_a_failing_ray_task_names_its_trial_and_seed(tmp_path, monkeypatch):
    (tmp_path / "nan_planner.py").write_text(NAN_PLANNER)
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "tiny_isolated.toml").write_text(TINY_ISOLATED)
    protocol = load_protocol(tmp_path / "tiny_isolated.toml")
    # The workers find the planner's module through the job's environment: a Ray instance
    # of its own for this test, the module's instance again afterwards.
    ray.shutdown()
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        logging_level="ERROR",
        runtime_env={"env_vars": {"PYTHONPATH": str(tmp_path)}},
    )
    try:
        with pytest.raises(
            RunError, match=r"trial/round 0 \(seed \d+\) failed: ValueError: .*non-finite"
        ):
            run_protocol(
                protocol, "nan_planner:NaNPlanner", tmp_path / "run", progress=False, executor=RAY
            )
    finally:
        ray.shutdown()
        ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")


def test_dataset_on_ray_equals_the_local_dataset(tmp_path):
    generate_dataset(ISOLATED, tmp_path / "local", workers=1, progress=False)
    generate_dataset(ISOLATED, tmp_path / "ray", progress=False, executor=RAY)
    one, two = load_dataset(tmp_path / "local"), load_dataset(tmp_path / "ray")
    for name, array in one.arrays.items():
        np.testing.assert_array_equal(array, two.arrays[name], err_msg=name)


def test_items_come_back_in_order_from_ray_actors():
    # Builtins, so that the workers can unpickle them without importing this test module.
    results = list(ordered_map(int, (), abs, range(-5, 6), RAY))
    assert results == [abs(i) for i in range(-5, 6)]


def _die_once(folder: str, item: int) -> int:
    """Kill this worker process the first time item 3 comes, as a lost node would."""
    marker = Path(folder) / "died"
    if item == 3 and not marker.exists():
        marker.write_text("once")
        os._exit(1)
    return 2 * item


def test_a_lost_worker_is_restarted_and_its_task_retried(tmp_path):
    import ray.cloudpickle

    # This module is not importable on the workers: send the function by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    work = functools.partial(_die_once, str(tmp_path))
    assert list(ordered_map(int, (), work, range(8), RAY)) == [2 * i for i in range(8)]
    assert (tmp_path / "died").exists()


def test_without_ray_the_executor_says_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ExecutorError, match=r"pip install 'graspbench\[ray\]'"):
        list(ordered_map(int, (), abs, range(2), RAY))
    # Before any file is written.
    with pytest.raises(ExecutorError, match="not installed"):
        run_protocol(load_protocol("ci"), "random", tmp_path / "run", executor=RAY)
    with pytest.raises(ExecutorError, match="not installed"):
        generate_dataset(ISOLATED, tmp_path / "data", progress=False, executor=RAY)
    assert not (tmp_path / "run").exists() and not (tmp_path / "data").exists()


def test_bad_executor_settings_are_refused():
    with pytest.raises(ExecutorError, match="unknown executor"):
        Executor(kind="dask")
    with pytest.raises(ExecutorError, match="needs --executor ray"):
        Executor(kind="local", ray_address="auto")


def test_an_unreachable_cluster_is_refused_before_any_file(tmp_path):
    unreachable = Executor(kind="ray", ray_address="127.0.0.1:1")
    # The module's instance is running; a run that names another cluster must not use it.
    ray.shutdown()
    try:
        with pytest.raises(ExecutorError, match="cannot reach the Ray cluster at 127.0.0.1:1"):
            run_protocol(load_protocol("ci"), "random", tmp_path / "run", executor=unreachable)
        with pytest.raises(ExecutorError, match="not 'auto' or HOST:PORT"):
            Executor(kind="ray", ray_address="nowhere").require()
        assert not (tmp_path / "run").exists()
    finally:
        ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")


def _comparable(rows):
    """Rows without their timings and folders, NaN made comparable (JSON text)."""
    import json

    timing = ("train_seconds", "run_seconds", "folder")
    return [json.dumps({k: v for k, v in r.items() if k not in timing}) for r in rows]


def test_an_experiment_run_on_ray_is_the_local_run(tmp_path, small_dataset):
    import json

    from graspbench.experiments.grid import RESULT, RunSpec, run_folder, run_grid

    # Its own dataset path: the worker's copy is elsewhere, the record keeps this one.
    spec = RunSpec("mlgsl", 1, data=str(small_dataset))
    here = tiny_experiment(small_dataset, tmp_path / "local", physical_images=0)
    there = tiny_experiment(small_dataset, tmp_path / "ray", physical_images=0)
    local = list(run_grid([spec], here, progress=False))
    remote = list(run_grid([spec], there, progress=False, executor=RAY))
    assert _comparable(remote) == _comparable(local)
    record = json.loads((run_folder(spec, there) / RESULT).read_text())
    assert record["key"]["spec"]["data"] == str(small_dataset)
    again = list(run_grid([spec], there, progress=False))  # reused here, not retrained
    assert _comparable(again) == _comparable(remote)
    assert again[0]["run_seconds"] == remote[0]["run_seconds"]


@pytest.mark.slow
def test_an_experiment_on_ray_equals_the_local_one_and_resumes_a_cut_off_run(
    tmp_path, small_dataset, monkeypatch
):
    import json
    import shutil
    from dataclasses import replace

    from graspbench.experiments.grid import (
        RESULT,
        ExperimentError,
        RunSpec,
        run_folder,
        run_grid,
        train_args,
    )
    from graspbench.experiments.paper import run_table
    from graspbench.learning.train import train
    from graspbench.protocols.spec import protocols_root
    from graspbench.sim.objectsets import objects_root

    # What a user's own files look like to the workers: a protocol file and an object
    # folder relative to the working directory, a second dataset by its absolute path.
    monkeypatch.chdir(tmp_path)
    shutil.copytree(objects_root() / "household", "mine")
    Path("tiny.toml").write_text((protocols_root() / "ci.toml").read_text())
    specs = [RunSpec("mlgsl", 1), RunSpec("imgmse", 2, data=str(small_dataset))]
    options = dict(epochs=2, protocol="tiny.toml", objects="mine", physical_images=0, workers=2)
    here = tiny_experiment(small_dataset, Path("local"), **options)
    there = tiny_experiment(small_dataset, Path("ray"), **options)
    # What an interruption during epoch 2 leaves of the first run, before the Ray sitting.
    train(replace(train_args(specs[0], there), epochs=1), progress=False)
    first_epoch = (run_folder(specs[0], there) / "model.csv").read_text().splitlines()[1]
    local = run_table(specs, here, Path("local.csv"), "x", progress=False, seeds=[0, 1])
    remote = run_table(
        specs, there, Path("ray.csv"), "x", progress=False, seeds=[0, 1], executor=RAY
    )
    assert _comparable(remote) == _comparable(local)
    assert {r["sim_objects"] for r in remote} == {"mine"} and len(remote) == 4
    for row in local:
        spec = specs[0] if row["run"] == specs[0].name else specs[1]
        seeded = replace(there, seed=int(row["seed"]))
        folder = run_folder(spec, seeded)
        assert (folder / "model.pt").is_file() and (folder / "sim" / "trials.csv").is_file()
        # The record holds this machine's key (its dataset path), so the run is reused here.
        key = json.loads((folder / RESULT).read_text())["key"]
        mine = run_folder(spec, replace(here, seed=int(row["seed"]))) / RESULT
        assert key == json.loads(mine.read_text())["key"]
        assert rows_without_timing(folder / "sim") == rows_without_timing(mine.parent / "sim")
    log = (run_folder(specs[0], there) / "model.csv").read_text().splitlines()
    assert len(log) == 3 and log[1] == first_epoch  # epoch 1 came from here, not retrained
    stamp = (run_folder(specs[1], there) / "model.pt").stat().st_mtime_ns
    again = list(run_grid(specs, there, progress=False, executor=RAY))
    assert _comparable(again) == _comparable(remote[:2])
    assert (run_folder(specs[1], there) / "model.pt").stat().st_mtime_ns == stamp
    # A path the workers could not resolve is refused before anything trains.
    absolute = replace(there, objects=str(tmp_path / "mine"), runs=Path("other"))
    with pytest.raises(ExperimentError, match="on Ray, give it relative"):
        run_grid(specs, absolute, progress=False, executor=RAY)
    assert not Path("other").exists()


def test_completed_items_come_back_with_their_index():
    assert sorted(completed_map(int, (), abs, range(-3, 3), RAY)) == [
        (i, abs(i - 3)) for i in range(6)
    ]
