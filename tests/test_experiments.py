"""The experiment commands on a 4-image dataset: tables, caching, plots, errors."""

import csv
import sys
from contextlib import contextmanager
from dataclasses import replace

import pytest
from conftest import ISOLATED, tiny_experiment

from graspbench.cli.experiment import CLAIMS_TABLE_OPTIONS
from graspbench.dataset.generate import generate_dataset
from graspbench.dataset.storage import read_manifest
from graspbench.experiments.claims import LABELS
from graspbench.experiments.grid import (
    RESULT,
    ROW_COLUMNS,
    ExperimentError,
    ExperimentSettings,
    RunSpec,
    compute_hours,
    continue_lower_cap,
    execute_run,
    folder_stopped_by,
    lock_path,
    run_folder,
    run_grid,
    run_key,
    train_args,
    write_rows,
)
from graspbench.experiments.paper import (
    grid_status,
    init_grid,
    labels_grid,
    plot_labels,
    run_table,
    sam_grid,
    select_runs,
    series_label,
    status_markdown,
)
from graspbench.experiments.planners import COLUMNS as PLANNER_COLUMNS
from graspbench.experiments.planners import planner_table
from graspbench.protocols.compare import first_difference
from graspbench.protocols.runner import units_of
from graspbench.protocols.spec import load_protocol

TIMING = ("train_seconds", "run_seconds")
CLUTTER = replace(ISOLATED, scenes="clutter", min_objects=2, max_objects=3, images=3, seed=4)
"""Three clutter images of 2-3 primitives, each with labels (two train, one validation)."""
SPECS = [RunSpec("mlgsl", 1), RunSpec("imgmse", 2)]
SAM_UP = "fcn-mlgsl-k2-all-sam_up"
"""A run of the attention grid (``experiment sam --only``)."""


_settings = tiny_experiment


def _tiny_options(data, tmp_path, protocol):
    """Experiment options for the tiny dataset: one epoch, little physics, a short protocol."""
    return [
        "--data",
        str(data),
        "--runs",
        str(tmp_path / "runs"),
        "--epochs",
        "1",
        "--physical-images",
        "0",
        "--scale-images",
        "1",
        "--widths",
        "1,2",
        "--sim-protocol",
        protocol,
        "--sim-objects",
        "primitives",
        "--patience",
        "0",
        "--seeds",
        "0",
    ]


def _read(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _without_timing(rows):
    """Rows without the timing and the run folder (which names the --runs folder)."""
    return [{k: v for k, v in row.items() if k not in (*TIMING, "folder")} for row in rows]


def test_grids_follow_the_paper():
    runs = labels_grid()
    assert [(r.loss, r.labels_per_image, r.images) for r in runs] == [
        ("mlgsl", 2, None),
        ("imgmse", 2, None),
        ("mlgsl", 4, None),
        ("imgmse", 4, None),
        ("mlgsl", 16, None),
        ("imgmse", 16, None),
        ("mlgsl", 16, 1000),
        ("imgmse", 16, 1000),
        ("pixmse", 16, None),
        ("mlgsl_log", 16, None),
    ]
    assert {r.arch for r in runs} == {"fcn"}
    assert [r.sam for r in sam_grid()] == ["none", "down", "up", "all"]
    # The SAM ablation's first run is the data-efficiency MLGSL K = 2 run, so it is shared;
    # the init experiment's runs are all in labels or sam (so cached for PyTorch's init).
    assert sam_grid()[0] == runs[0]
    assert set(init_grid()) <= set(runs) | set(sam_grid())
    assert [(r.loss, r.labels_per_image, r.sam) for r in init_grid()] == [
        ("mlgsl", 4, "none"),
        ("mlgsl", 2, "down"),
        ("mlgsl", 2, "none"),
        ("mlgsl", 2, "all"),
    ]


def test_a_table_is_the_same_with_one_or_two_workers_and_reuses_its_runs(tmp_path, small_dataset):
    one = run_table(
        SPECS, _settings(small_dataset, tmp_path / "a"), tmp_path / "a.csv", "x", progress=False
    )
    two = run_table(
        SPECS,
        _settings(small_dataset, tmp_path / "b", workers=2),
        tmp_path / "b.csv",
        "x",
        progress=False,
    )
    table = _read(tmp_path / "a.csv")
    assert list(table[0]) == list(ROW_COLUMNS)
    assert [r["run"] for r in table] == [s.name for s in SPECS]
    assert _without_timing(table) == _without_timing(_read(tmp_path / "b.csv"))
    assert len(one) == len(two) == 2
    for row in table:
        assert int(row["sim_attempts"]) == 7  # the ci protocol: one trial per primitive
        for column in ("top1", "top5", "accuracy", "recall", "sim_success_rate"):
            assert 0.0 <= float(row[column]) <= 1.0
        assert float(row["sim_ci_low"]) <= float(row["sim_success_rate"])
        assert float(row["width_scale"]) in (1.0, 2.0)
        assert float(row["run_seconds"]) > float(row["train_seconds"]) > 0.0
    assert (tmp_path / "a.command").read_text() == "x\n"
    hours, missing = compute_hours(table)
    assert missing == 0
    assert hours == pytest.approx(sum(float(r["run_seconds"]) for r in table) / 3600, rel=1e-3)
    hours, missing = compute_hours([{"train_seconds": 7200.0, "run_seconds": ""}])
    assert (hours, missing) == (2.0, 1)  # a run cached before the record: its training only

    settings = _settings(small_dataset, tmp_path / "a")
    checkpoint = run_folder(SPECS[0], settings) / "model.pt"
    before = checkpoint.stat().st_mtime_ns
    again = list(run_grid(SPECS, settings, progress=False))
    assert checkpoint.stat().st_mtime_ns == before  # reused, not trained again
    assert _without_timing(again) == _without_timing(one)


def test_a_run_folder_with_other_settings_is_refused_unless_overwritten(tmp_path, small_dataset):
    import json
    import shutil

    from graspbench.learning.checkpoint import load_checkpoint

    settings = _settings(small_dataset, tmp_path)
    (first,) = run_grid(SPECS[:1], settings, progress=False)
    folder = run_folder(SPECS[0], settings)
    record = folder / RESULT
    other = _settings(small_dataset, tmp_path, physical_images=0, widths=(1.5,))
    with pytest.raises(ExperimentError, match="other settings"):
        list(run_grid(SPECS[:1], other, progress=False))
    # Only the evaluation differs: the checkpoint is evaluated again, not retrained, even
    # from a folder that kept no training state (as the committed runs).
    (folder / "model.state.pt").unlink()
    checkpoint = (folder / "model.pt").read_bytes()
    said = json.loads(record.read_text())
    record.write_text(json.dumps({**said, "continued_from": "a-lower-cap"}))
    (rows,) = run_grid(SPECS[:1], replace(other, overwrite=True), progress=False)
    assert (rows["physical_images"], rows["width_scale"]) == (0, 1.5)
    assert (folder / "model.pt").read_bytes() == checkpoint
    assert not (folder / "model.state.pt").exists()
    assert json.loads(record.read_text())["continued_from"] == "a-lower-cap"  # kept
    assert not (folder / ".sim.partial").exists()
    assert (folder / "sim" / "summary.csv").is_file()
    assert rows["train_seconds"] == first["train_seconds"]
    assert rows["epochs"] == first["epochs"]
    assert json.loads(record.read_text())["key"] == run_key(
        SPECS[0], other, json.loads(record.read_text())["key"]["data_hash"]
    )
    # A checkpoint that is not the one the record describes (another run's) is retrained.
    list(run_grid(SPECS[1:], settings, progress=False))
    shutil.copy(run_folder(SPECS[1], settings) / "model.pt", folder / "model.pt")
    foreign = replace(other, overwrite=True, widths=(2.0,))
    (retrained,) = run_grid(SPECS[:1], foreign, progress=False)
    assert (folder / "model.state.pt").exists()
    assert retrained["train_seconds"] != first["train_seconds"]
    assert load_checkpoint(folder / "model.pt")[1]["training"]["loss"] == SPECS[0].loss
    # Training settings that differ (another dataset under the same folder name) retrain.
    (folder / "model.state.pt").unlink()
    key = json.loads(record.read_text())
    key["key"]["data_hash"] = "another"
    record.write_text(json.dumps(key))
    (again,) = run_grid(SPECS[:1], replace(other, overwrite=True), progress=False)
    assert (folder / "model.state.pt").exists()
    assert again["train_seconds"] != retrained["train_seconds"]


def test_each_init_trains_its_own_runs_and_says_so(tmp_path, small_dataset):
    default = _settings(small_dataset, tmp_path)
    pytorch = _settings(small_dataset, tmp_path, init="pytorch")
    assert default.init == "kaiming"
    assert run_folder(SPECS[0], default).name.startswith(SPECS[0].name + "-init_kaiming-")
    # PyTorch's initialisation keeps the folder names of the runs cached before He's.
    assert run_folder(SPECS[0], pytorch).name.startswith(SPECS[0].name + "-e1-")
    rows = run_table(
        SPECS[:1], default, tmp_path / "i.csv", "x", progress=False, inits=["pytorch", "kaiming"]
    )
    assert [r["init"] for r in rows] == ["pytorch", "kaiming"]
    assert [r["init"] for r in _read(tmp_path / "i.csv")] == ["pytorch", "kaiming"]
    assert run_folder(SPECS[0], default).is_dir() and run_folder(SPECS[0], pytorch).is_dir()
    with pytest.raises(ExperimentError, match="unknown init"):
        _settings(small_dataset, tmp_path, init="xavier")


def test_an_interrupted_table_is_left_partial_and_never_complete(tmp_path, small_dataset):
    table = tmp_path / "t.csv"

    def rows():
        yield {"run": "first"}
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_rows(table, ROW_COLUMNS, rows())
    assert not table.exists()
    partial = _read(tmp_path / "t.csv.partial")
    assert [r["run"] for r in partial] == ["first"]


@contextmanager
def _locked_elsewhere(path):
    """Hold ``path``'s lock through another open file, as a second process would."""
    import fcntl

    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        yield


@pytest.mark.skipif(sys.platform == "win32", reason="outputs are locked on POSIX only")
def test_a_run_or_a_table_another_process_is_writing_is_refused_in_one_line(
    tmp_path, small_dataset, run_cli
):
    from graspbench.learning.checkpoint import manifest_hash

    settings = _settings(small_dataset, tmp_path / "runs", epochs=1)
    folder = run_folder(SPECS[0], settings)
    folder.parent.mkdir(parents=True)
    data_hash = manifest_hash(read_manifest(small_dataset))
    with _locked_elsewhere(lock_path(folder)):
        # Refused while the grid is planned (before a lower cap's run is copied in) and,
        # had it got that far, before its training began.
        with pytest.raises(ExperimentError, match="being planned, trained or evaluated by another"):
            list(run_grid(SPECS[:1], settings, progress=False))
        with pytest.raises(ExperimentError, match="being planned, trained or evaluated by another"):
            continue_lower_cap(SPECS[0], settings, data_hash)
        with pytest.raises(ExperimentError, match="being planned, trained or evaluated by another"):
            execute_run((SPECS[0], settings, data_hash))
    assert not folder.exists()
    (row,) = run_grid(SPECS[:1], settings, progress=False)  # once let go, it trains
    assert row["epochs"] == 1 and (folder / RESULT).is_file()

    table = tmp_path / "t.csv"
    partial = tmp_path / "t.csv.partial"
    partial.write_text("the other writer's rows\n")
    with _locked_elsewhere(lock_path(table)):
        with pytest.raises(ExperimentError, match="t.csv is being written by another"):
            write_rows(table, ROW_COLUMNS, [{"run": "mine"}])
        options = _tiny_options(small_dataset, tmp_path, "ci")
        busy = run_cli("experiment", "sam", *options, "--only", SAM_UP, "--table", table)
        assert busy.returncode == 2 and busy.stderr.count("\n") == 1, busy.stderr
        assert "is being written by another process" in busy.stderr
        assert partial.read_text() == "the other writer's rows\n" and not table.exists()
    assert not list((tmp_path / "runs").glob(f"{SAM_UP}*"))  # refused before it trained
    write_rows(table, ROW_COLUMNS, [{"run": "mine"}])
    assert [r["run"] for r in _read(table)] == ["mine"] and not partial.exists()


def test_the_labels_plot_draws_both_losses(tmp_path, small_dataset):
    specs = [
        RunSpec("mlgsl", 1),
        RunSpec("imgmse", 1),
        RunSpec("mlgsl", 2),
        RunSpec("imgmse", 2),
        RunSpec("mlgsl", 2, images=2),
    ]
    rows = run_table(
        specs, _settings(small_dataset, tmp_path), tmp_path / "d.csv", "x", progress=False
    )
    out = plot_labels(rows, tmp_path / "d.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Two seeds: a block of rows per seed, and the plot draws their means.
    rows = run_table(
        specs[:2],
        _settings(small_dataset, tmp_path),
        tmp_path / "s.csv",
        "x",
        progress=False,
        seeds=[0, 1],
    )
    assert [(r["run"], r["seed"]) for r in _read(tmp_path / "s.csv")] == [
        (s.name, str(seed)) for seed in (0, 1) for s in specs[:2]
    ]
    out = plot_labels(rows, tmp_path / "s.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 10_000


def test_a_plot_series_says_how_many_seeds_its_points_average():
    def rows(*ks_seeds):
        return [{"labels_per_image": k, "seed": s} for k, s in ks_seeds]

    assert series_label("MLGSL", rows((2, 0), (16, 0))) == "MLGSL"
    assert series_label("MLGSL", rows((2, 0), (16, 1))) == "MLGSL"  # one seed at each K
    assert series_label("MLGSL", []) == "MLGSL"
    assert series_label("MLGSL", rows((2, 0), (2, 1), (16, 0), (16, 1))) == (
        "MLGSL, mean of 2 seeds"
    )
    # A grid still training: K = 4 has one seed, the others three.
    mixed = rows((2, 0), (2, 1), (2, 2), (4, 0), (16, 0), (16, 1), (16, 2))
    assert series_label("MLGSL", mixed) == "MLGSL, mean of 1-3 seeds"


def test_the_planner_table_runs_shipped_and_trained_planners(tmp_path, small_dataset):
    settings = _settings(small_dataset, tmp_path / "runs")
    table = tmp_path / "planners.csv"
    rows = planner_table(
        ["random", "mlgsl-k2"],
        ["ci:primitives", "ci_clutter:primitives"],
        settings,
        table,
        progress=False,
    )
    read = _read(table)
    assert list(read[0]) == list(PLANNER_COLUMNS)
    assert [(r["planner"], r["protocol"]) for r in read] == [
        ("random", "ci"),
        ("random", "ci_clutter"),
        ("mlgsl-k2", "ci"),
        ("mlgsl-k2", "ci_clutter"),
    ]
    assert read[0]["removal_rate"] == "" and read[1]["removal_rate"] != ""
    assert read[2]["model"].endswith("model.pt") and read[2]["labels_per_image"] == "2"
    assert len(rows) == 4
    # A second call reuses every cell and gives the same figures.
    planner_table(
        ["random", "mlgsl-k2"],
        ["ci:primitives", "ci_clutter:primitives"],
        settings,
        table,
        progress=False,
    )
    keep = [c for c in PLANNER_COLUMNS if c != "ctpg_ms_median"]
    assert [{c: r[c] for c in keep} for r in _read(table)] == [
        {c: r[c] for c in keep} for r in read
    ]


def test_experiment_cli_writes_the_sam_table_and_rejects_an_unknown_planner(
    tmp_path, small_dataset, run_cli, monkeypatch
):
    import json

    common = _tiny_options(small_dataset, tmp_path, "ci")
    done = run_cli("experiment", "sam", *common, "--table", tmp_path / "sam.csv")
    assert done.returncode == 0, done.stderr
    assert len(_read(tmp_path / "sam.csv")) == 4
    assert "its 4 training runs took" in done.stdout and "CPU hours" in done.stdout
    assert "experiment sam" in (tmp_path / "sam.command").read_text()
    records = [json.loads(p.read_text()) for p in (tmp_path / "runs").glob("*/result.json")]
    assert len(records) == 4
    assert all(r["key"]["widths"] == [1.0, 2.0] for r in records)  # --widths 1,2
    assert all(r["key"]["scale_images"] == 1 for r in records)
    bad = run_cli("experiment", "planners", *common, "--planners", "random,nope")
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "unknown planner 'nope'" in bad.stderr
    other_init = run_cli("experiment", "init", *common, "--init", "pytorch")
    assert other_init.returncode == 2 and "under each --init" in other_init.stderr
    monkeypatch.chdir(tmp_path)
    missing = run_cli("experiment", "labels", "--data", tmp_path / "none")
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1
    # A bad protocol or object set is refused before anything trains.
    for option, value in (("--sim-protocol", "nope"), ("--sim-objects", "nope")):
        bad = run_cli("experiment", "sam", *common, option, value, "--table", tmp_path / "bad.csv")
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
        assert "nope" in bad.stderr and not (tmp_path / "bad.csv.partial").exists()
    assert not (tmp_path / "results").exists()  # nothing written, not even a partial table


def test_clutter_ablation_trains_on_each_dataset_and_runs_a_clutter_protocol(
    tmp_path, small_dataset, run_cli, monkeypatch
):
    clutter = tmp_path / "clutter"
    generate_dataset(CLUTTER, clutter, workers=1, progress=False)
    command = [
        "experiment",
        "clutter",
        *_tiny_options(small_dataset, tmp_path, "ci_clutter"),
        "--table",
        tmp_path / "ablation.csv",
    ]
    monkeypatch.chdir(tmp_path)
    no_data = run_cli(*command)
    assert no_data.returncode == 2 and "--clutter-data" in no_data.stderr
    done = run_cli(*command, "--clutter-data", clutter)
    assert done.returncode == 0, done.stderr
    rows = _read(tmp_path / "ablation.csv")
    assert [r["run"] for r in rows] == [
        "fcn-mlgsl-k2-n2-sam_none",  # as many single-object images as clutter ones
        f"fcn-mlgsl-k2-all-sam_none-data_{clutter.name}",
    ]
    for row in rows:
        assert row["sim_protocol"] == "ci_clutter" and row["sim_removal_rate"] != ""
        assert 0.0 <= float(row["sim_collision_free_ratio"]) <= 1.0


def test_a_two_seed_grid_with_patience_resumes_from_its_cache_to_identical_tables(
    tmp_path, small_dataset
):
    from graspbench.experiments.claims import SUMMARY_COLUMNS, summary_rows
    from graspbench.experiments.paper import summary_path

    settings = _settings(small_dataset, tmp_path / "runs", epochs=3, patience=1)
    table = tmp_path / "p.csv"
    rows = run_table(SPECS[:1], settings, table, "x", progress=False, seeds=[0, 1])
    first = _read(table)
    for row in first:
        folder = run_folder(SPECS[0], replace(settings, seed=int(row["seed"])))
        assert row["folder"] == str(folder) and f"-e3p1-s{row['seed']}-ci" in folder.name
        log = _read(folder / "model.csv")  # the epoch log stops at the patience rule
        assert int(row["epochs"]) == len(log) <= 3
        assert int(row["best_epoch"]) == max(int(r["epoch"]) for r in log if r["best"] == "1")
        assert int(row["epochs"]) == 3 or int(row["epochs"]) - int(row["best_epoch"]) == 1
    summary = _read(summary_path(table))
    assert list(summary[0]) == list(SUMMARY_COLUMNS) and summary[0]["seeds"] == "2"
    expected = summary_rows(rows)[0]
    assert float(summary[0]["top1_mean"]) == pytest.approx(expected["top1_mean"], abs=1e-4)
    # Cut the table after its first row: the rerun reuses both runs and writes it again.
    table.write_text("".join(table.read_text().splitlines(keepends=True)[:2]))
    stamps = [
        (run_folder(SPECS[0], replace(settings, seed=s)) / "model.pt").stat().st_mtime_ns
        for s in (0, 1)
    ]
    run_table(SPECS[:1], settings, table, "x", progress=False, seeds=[0, 1])
    assert _read(table) == first
    assert stamps == [
        (run_folder(SPECS[0], replace(settings, seed=s)) / "model.pt").stat().st_mtime_ns
        for s in (0, 1)
    ]


def test_a_run_interrupted_while_training_continues_from_its_last_epoch(tmp_path, small_dataset):
    from graspbench.learning.train import train

    settings = _settings(small_dataset, tmp_path / "runs", epochs=2)
    fresh = _settings(small_dataset, tmp_path / "fresh", epochs=2)
    # What an interruption during epoch 2 leaves: the run folder with epoch 1's state.
    train(replace(train_args(SPECS[0], settings), epochs=1), progress=False)
    first_epoch = _read(run_folder(SPECS[0], settings) / "model.csv")[0]
    resumed = next(run_grid(SPECS[:1], settings, progress=False))
    whole = next(run_grid(SPECS[:1], fresh, progress=False))
    log = _read(run_folder(SPECS[0], settings) / "model.csv")
    assert [r["epoch"] for r in log] == ["1", "2"]
    assert log[0] == first_epoch  # epoch 1 was kept, not trained again (its seconds too)
    assert _without_timing([resumed]) == _without_timing([whole])
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in log] == [
        {k: v for k, v in r.items() if k != "seconds"}
        for r in _read(run_folder(SPECS[0], fresh) / "model.csv")
    ]


def test_an_interrupted_evaluation_resumes_from_its_last_stage_to_identical_tables(
    tmp_path, small_dataset, monkeypatch
):
    import json

    import graspbench.experiments.grid as grid
    import graspbench.learning.evaluate as evaluate
    import graspbench.protocols.runner as runner

    reference = _settings(small_dataset, tmp_path / "whole")
    whole = next(run_grid(SPECS[:1], reference, progress=False))
    settings = _settings(small_dataset, tmp_path / "runs")
    folder = run_folder(SPECS[0], settings)
    results, physical_scores = runner._results, evaluate.physical_scores

    def measured_again(*args, **kwargs):
        raise AssertionError("a stage saved in .evaluation.json was measured again")

    def interrupted_physical(*args, samples=evaluate.PHYSICAL_SAMPLES, **kwargs):
        if samples:  # the physical stage, after the width-scale choice (samples=0)
            raise KeyboardInterrupt
        return physical_scores(*args, samples=samples, **kwargs)

    def cut_off(*args, **kwargs):  # after the protocol's first unit
        yield next(results(*args, **kwargs))
        raise KeyboardInterrupt

    units = []

    def rest(protocol, planner, todo, *args, **kwargs):
        units.extend(unit.index for unit in todo)
        return results(protocol, planner, todo, *args, **kwargs)

    def failing(*args, **kwargs):
        raise runner.RunError("a unit failed")

    # Interrupted in its physical stage: Top-k and the width scale are kept.
    monkeypatch.setattr(evaluate, "physical_scores", interrupted_physical)
    with pytest.raises(KeyboardInterrupt):
        next(run_grid(SPECS[:1], settings, progress=False))
    assert not (folder / RESULT).exists()
    saved = json.loads((folder / grid.EVALUATION).read_text())
    assert {"scores", "by_scale"} <= set(saved) and "physical" not in saved
    assert [s.state for s in grid_status(SPECS[:1], settings, seeds=[0])] == ["evaluating"]
    # Then in its protocol run, after the first unit.
    monkeypatch.setattr(evaluate, "physical_scores", physical_scores)
    monkeypatch.setattr(evaluate, "top_k", measured_again)
    monkeypatch.setattr(grid, "choose_width_scale", measured_again)
    monkeypatch.setattr(runner, "_results", cut_off)
    with pytest.raises(KeyboardInterrupt):
        next(run_grid(SPECS[:1], settings, progress=False))
    saved = json.loads((folder / grid.EVALUATION).read_text())
    assert "physical" in saved and saved["seconds"] > 0
    assert {r["round"] for r in _read(folder / grid.SIM_PARTIAL / "trials.csv")} == {"0"}
    # A unit that fails is an error, and what was run stays.
    monkeypatch.setattr(runner, "_results", failing)
    with pytest.raises(runner.RunError, match="a unit failed"):
        next(run_grid(SPECS[:1], settings, progress=False))
    assert {r["round"] for r in _read(folder / grid.SIM_PARTIAL / "trials.csv")} == {"0"}
    # Nothing saved is measured again; the protocol run goes on from its second unit.
    monkeypatch.setattr(evaluate, "physical_scores", measured_again)
    monkeypatch.setattr(runner, "_results", rest)
    resumed = next(run_grid(SPECS[:1], settings, progress=False))
    count = len({row["round"] for row in _read(run_folder(SPECS[0], reference) / "sim/trials.csv")})
    assert count > 1 and units == list(range(1, count))
    assert _without_timing([resumed]) == _without_timing([whole])
    assert resumed["run_seconds"] >= resumed["train_seconds"] + saved["seconds"]
    assert not (folder / grid.EVALUATION).exists() and not (folder / grid.SIM_PARTIAL).exists()
    sims = (folder / "sim", run_folder(SPECS[0], reference) / "sim")
    assert first_difference(*sims) is None
    for name in ("summary.csv", "per_object.csv"):
        mine, theirs = (
            [{k: v for k, v in row.items() if "_ms" not in k} for row in rows]
            for rows in (_read(sim / name) for sim in sims)
        )
        assert mine == theirs
    # Saved stages of another checkpoint are measured afresh, and a protocol run of another
    # width scale is made afresh.
    monkeypatch.undo()
    stale = {**saved, "key": {**saved["key"], "checkpoint_sha256": "0" * 64}}
    stale["scores"] = {**saved["scores"], "top1": 2.0}
    (folder / grid.EVALUATION).write_text(json.dumps(stale))
    (folder / RESULT).unlink()
    (folder / "sim").rename(folder / grid.SIM_PARTIAL)
    config = json.loads((folder / grid.SIM_PARTIAL / "config.json").read_text())
    config["planner_options"]["width_scale"] = 9.0
    (folder / grid.SIM_PARTIAL / "config.json").write_text(json.dumps(config))
    units.clear()
    monkeypatch.setattr(runner, "_results", rest)
    again = next(run_grid(SPECS[:1], settings, progress=False))
    assert units == list(range(count))
    assert _without_timing([again]) == _without_timing([whole])


def test_a_run_under_a_higher_cap_continues_the_same_run_under_a_lower_one(tmp_path, small_dataset):
    import json
    import shutil

    from graspbench.learning.checkpoint import manifest_hash

    def run(runs, epochs, patience):
        settings = _settings(small_dataset, tmp_path / runs, epochs=epochs, patience=patience)
        return next(run_grid(SPECS[:1], settings, progress=False)), run_folder(SPECS[0], settings)

    # Patience 1 stops the tiny run at epoch 2 (its best is epoch 1): a cap of 4 changes
    # nothing, so the run is the lower cap's, copied and not trained again.
    _, stopped = run("runs", 2, 1)
    assert folder_stopped_by(stopped) == "patience"
    (stopped / "model.state.pt").unlink()  # a finished run needs no state (none is committed)
    row, folder = run("runs", 4, 1)
    record = json.loads((folder / RESULT).read_text())
    assert record["continued_from"] == stopped.name and record["key"]["epochs"] == 4
    assert (folder / "model.pt").read_bytes() == (stopped / "model.pt").read_bytes()
    sim_config = json.loads((folder / "sim" / "config.json").read_text())
    assert sim_config["planner_options"]["model"] == str(folder / "model.pt")
    assert _read(folder / "model.csv") == _read(stopped / "model.csv")  # seconds too
    fresh, _ = run("fresh", 4, 1)
    assert _without_timing([row]) == _without_timing([fresh])
    # Patience 2 does not fire by epoch 2: the cap stopped it, and under a cap of 4 it
    # trains on from epoch 3, to the rows and log of a run trained under 4 from the start.
    _, capped = run("runs", 2, 2)
    assert folder_stopped_by(capped) == "cap"
    higher = _settings(small_dataset, tmp_path / "runs", epochs=4, patience=2)
    data_hash = manifest_hash(read_manifest(small_dataset))
    assert continue_lower_cap(SPECS[0], higher, data_hash) == capped
    assert continue_lower_cap(SPECS[0], higher, data_hash) is None  # its folder exists now
    row, folder = run("runs", 4, 2)
    fresh, fresh_folder = run("fresh", 4, 2)
    log = _read(folder / "model.csv")
    assert log[:2] == _read(capped / "model.csv") and len(log) == int(row["epochs"]) > 2
    assert _without_timing([row]) == _without_timing([fresh])
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in log] == [
        {k: v for k, v in r.items() if k != "seconds"} for r in _read(fresh_folder / "model.csv")
    ]
    assert "continued_from" not in json.loads((folder / RESULT).read_text())
    # A lower cap's run made with other data is not continued, nor a state of other data.
    other = _settings(small_dataset, tmp_path / "other", epochs=4, patience=1)
    foreign = run_folder(SPECS[0], replace(other, epochs=2))
    shutil.copytree(stopped, foreign)
    record = json.loads((foreign / RESULT).read_text())
    record["key"]["data_hash"] = "other data"
    (foreign / RESULT).write_text(json.dumps(record))
    assert continue_lower_cap(SPECS[0], other, data_hash) is None
    assert continue_lower_cap(SPECS[0], other, "other data") == foreign  # whole: no state
    cut = run_folder(SPECS[0], replace(higher, runs=tmp_path / "third", epochs=2))
    shutil.copytree(capped, cut)
    (cut / RESULT).unlink()  # cut off after its training: only the state speaks for it
    third = replace(higher, runs=tmp_path / "third")
    assert continue_lower_cap(SPECS[0], third, "other data") is None
    assert (
        not list((tmp_path / "third").glob(".*.partial"))
        and not run_folder(SPECS[0], third).exists()
    )
    assert continue_lower_cap(SPECS[0], third, data_hash) == cut


def test_experiments_default_to_the_converged_design_and_patience_0_turns_the_rule_off(
    tmp_path, small_dataset, run_cli
):
    from graspbench.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["experiment", "labels", "--data", str(small_dataset)])
    assert (args.epochs, args.patience, args.seeds, args.init) == (100, 10, "0,1,2", "kaiming")
    settings = ExperimentSettings(data=small_dataset)
    assert "-e100p10-s0-" in run_folder(SPECS[0], settings).name
    off = parser.parse_args(["experiment", "labels", "--patience", "0", "--epochs", "3"])
    assert off.patience is None
    old_budget = ExperimentSettings(
        data=small_dataset, epochs=3, patience=off.patience, protocol="isolated-paper"
    )
    assert run_folder(SPECS[0], old_budget).name.endswith("-e3-s0-isolated-paper")
    # Each run is evaluated on a powered protocol unless told otherwise.
    assert settings.protocol == "isolated" and len(units_of(load_protocol("isolated"))) == 540
    assert load_protocol("clutter").rounds == 100
    runs = tmp_path / "runs"
    bad = run_cli("experiment", "sam", "--data", small_dataset, "--patience", "-1", "--runs", runs)
    assert bad.returncode == 2 and "--patience" in bad.stderr
    assert len(bad.stderr.splitlines()) == 1
    assert not runs.exists()


def test_claims_read_the_clutter_and_attention_claims_from_the_tables_given(
    run_cli, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # no default tables here: the claims given none are undecided
    clutter, verdicts = tmp_path / "clutter.csv", tmp_path / "verdicts.csv"
    clutter.write_text(
        "run,seed,top1,sim_protocol\n"
        "fcn-mlgsl-k2-all-sam_none-data_clutter-500,0,0.4,clutter\n"
        "fcn-mlgsl-k2-n450-sam_none,0,0.8,clutter\n"
    )
    sam = tmp_path / "sam.csv"
    sam.write_text(
        "run,seed,top1,sim_protocol\n"
        "fcn-mlgsl-k2-all-sam_none,0,0.9,isolated\n"
        "fcn-mlgsl-k2-all-sam_up,0,0.7,isolated\n"
    )
    read = run_cli(
        "experiment", "claims", "--clutter-table", clutter, "--sam-table", sam, "--table", verdicts
    )
    assert read.returncode == 0, read.stderr
    with open(verdicts, newline="") as handle:
        rows = {row["claim"]: row for row in csv.DictReader(handle)}
    from_clutter = rows["Collision-free clutter images raise clutter removal"]
    assert from_clutter["table"] == str(clutter)
    assert (from_clutter["a_top1"], from_clutter["b_top1"]) == ("0.400", "0.800")
    assert rows["MLGSL with 2 labels per image matches 16"]["table"] == str(LABELS)
    attention = {name: row for name, row in rows.items() if name.startswith("Spatial attention")}
    assert len(attention) == 3 and {row["table"] for row in attention.values()} == {str(sam)}
    upsampling = next(row for name, row in attention.items() if "upsampling" in name)
    assert (upsampling["a_top1"], upsampling["b_top1"]) == ("0.700", "0.900")
    # Its run folders are not here: read from the table, undecided for want of the trials.
    assert upsampling["verdict"] == "undecided" and "run folder" in upsampling["why"]
    downsampling = next(row for name, row in attention.items() if "downsampling" in name)
    assert (
        downsampling["verdict"] == "undecided"
        and "sam_down is not in the table" in downsampling["why"]
    )
    for flag in CLAIMS_TABLE_OPTIONS:
        absent = run_cli("experiment", "claims", flag, tmp_path / "no.csv")
        assert absent.returncode == 2 and f"{flag} {tmp_path / 'no.csv'}" in absent.stderr
        assert absent.stderr.count("\n") == 1
        elsewhere = run_cli("experiment", "labels", "--data", tmp_path, flag, clutter)
        assert elsewhere.returncode == 2 and f"{flag} is for experiment claims" in elsewhere.stderr
    no_protocol = tmp_path / "no_protocol.csv"
    no_protocol.write_text("run,seed,top1\nfcn-mlgsl-k2-n450-sam_none,0,0.8\n")
    bad = run_cli("experiment", "claims", "--clutter-table", no_protocol, "--table", verdicts)
    assert bad.returncode == 2 and "it has no sim_protocol column" in bad.stderr
    assert bad.stderr.count("\n") == 1


def test_status_tells_done_evaluating_training_and_not_started_runs_and_only_selects_runs(
    tmp_path, small_dataset, run_cli
):
    settings = _settings(small_dataset, tmp_path / "runs", epochs=2)
    assert select_runs(SPECS, []) == SPECS
    assert select_runs(SPECS, [SPECS[1].name]) == SPECS[1:]
    with pytest.raises(ExperimentError, match="no run named nope"):
        select_runs(SPECS, ["nope"])
    run_table(SPECS[:1], settings, tmp_path / "one.csv", "x", progress=False, seeds=[0, 1])
    # Seed 1 as an interruption after its training leaves it: no result.json, the epoch log.
    (run_folder(SPECS[0], replace(settings, seed=1)) / RESULT).unlink()
    statuses = grid_status(SPECS, settings, seeds=[0, 1])
    assert [(s.run, s.seed, s.state) for s in statuses] == [
        (SPECS[0].name, 0, "done"),
        (SPECS[1].name, 0, "not started"),
        (SPECS[0].name, 1, "evaluating"),
        (SPECS[1].name, 1, "not started"),
    ]
    # Cut off after its first epoch of two, it is still training.
    log_file = run_folder(SPECS[0], replace(settings, seed=1)) / "model.csv"
    whole_log = log_file.read_text()
    log_file.write_text("".join(whole_log.splitlines(keepends=True)[:2]))
    (cut,) = grid_status(SPECS[:1], settings, seeds=[1])
    assert (cut.state, cut.stopped) == ("training", None)
    log_file.write_text(whole_log)
    done, evaluating = statuses[0], statuses[2]
    row = _read(tmp_path / "one.csv")[0]
    assert done.epochs == int(row["epochs"]) and done.val_top1 == pytest.approx(float(row["top1"]))
    assert done.sim == (int(row["sim_successes"]), int(row["sim_attempts"]))
    # Two epochs, no patience rule met in two: the cap stopped both (the status line counts
    # the done ones only).
    assert (done.stopped, evaluating.stopped) == ("cap", "cap")
    assert statuses[2].sim is None and f"| {done.sim[0]}/{done.sim[1]} |" in status_markdown(
        statuses
    )
    log = _read(run_folder(SPECS[0], replace(settings, seed=1)) / "model.csv")
    assert evaluating.epochs == len(log) and evaluating.seconds == float(log[-1]["seconds"])
    assert evaluating.best_epoch == max(int(r["epoch"]) for r in log if r["best"] == "1")
    assert (
        status_markdown(statuses)
        .splitlines()[-1]
        .startswith(
            "4 runs: 1 done, 1 evaluating, 0 training, 2 not started; 1 of the done stopped "
            "by the epoch cap; "
        )
    )

    options = _tiny_options(small_dataset, tmp_path, "ci")
    status = run_cli("experiment", "sam", *options, "--status")
    assert status.returncode == 0, status.stderr
    assert status.stdout.count("| not started |") == 4 and not (tmp_path / "results").exists()
    no_table = run_cli("experiment", "sam", *options, "--only", "fcn-mlgsl-k2-all-sam_up")
    assert no_table.returncode == 2 and "its own --table" in no_table.stderr, no_table.stderr
    unknown = run_cli(
        "experiment", "sam", *options, "--only", "nope", "--table", tmp_path / "u.csv"
    )
    assert unknown.returncode == 2 and unknown.stderr.count("\n") == 1
    claims = run_cli("experiment", "claims", "--status")
    assert claims.returncode == 2 and "--status, --only, --done and --executor" in claims.stderr
    verdicts, other = tmp_path / "verdicts.csv", tmp_path / "other.csv"
    other.write_text("trial,success\n0,1\n")
    for table, says in ((tmp_path / "absent.csv", "is not a file"), (other, "no run, seed, top1")):
        bad = run_cli("experiment", "claims", "--labels-table", table, "--table", verdicts)
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and says in bad.stderr
        assert not verdicts.exists()
    seed = tmp_path / "seed.csv"
    seed.write_text("run,seed,top1,sim_protocol\nfcn-mlgsl-k2-all-sam_none,0,0.9,isolated\n")
    twice = run_cli(
        "experiment", "claims", "--labels-table", seed, "--labels-table", seed, "--table", verdicts
    )
    assert twice.returncode == 2 and twice.stderr.count("\n") == 1, twice.stderr
    assert "seed 0 is in both" in twice.stderr and not verdicts.exists()
    elsewhere = run_cli("experiment", "sam", *options, "--labels-table", verdicts)
    assert elsewhere.returncode == 2 and "is for experiment claims" in elsewhere.stderr
    only = run_cli(
        "experiment",
        "sam",
        *options,
        "--only",
        "fcn-mlgsl-k2-all-sam_up",
        "--table",
        tmp_path / "o.csv",
    )
    assert only.returncode == 0, only.stderr
    assert [r["sam"] for r in _read(tmp_path / "o.csv")] == ["up"]

    # --done tabulates the one run done of the 8 (4 placements x 2 seeds) and names the rest.
    folders = sorted(path.name for path in (tmp_path / "runs").iterdir())
    done_table = tmp_path / "done.csv"
    done = run_cli("experiment", "sam", *options, "--seeds", "0,1", "--done", "--table", done_table)
    assert done.returncode == 0, done.stderr
    assert _read(done_table) == _read(tmp_path / "o.csv")
    assert "7 runs not done, left out: fcn-mlgsl-k2-all-sam_none s0, " in done.stdout
    assert "fcn-mlgsl-k2-all-sam_up s1" in done.stdout
    assert "fcn-mlgsl-k2-all-sam_up s0" not in done.stdout
    assert sorted(path.name for path in (tmp_path / "runs").iterdir()) == folders
    none_done = tmp_path / "none.csv"
    for extra, says in (
        (["--only", "fcn-mlgsl-k2-all-sam_all"], "no run of this table is done yet"),
        # Under a cap of 2 the experiment would continue the cap-1 run's state; --done not.
        (["--epochs", "2"], "no run of this table is done yet"),
        (["--status"], "--done trains nothing"),
        (["--overwrite"], "--done trains nothing"),
        (["--executor", "ray"], "--done trains nothing"),
    ):
        refused = run_cli("experiment", "sam", *options, "--done", *extra, "--table", none_done)
        assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
        assert says in refused.stderr and not none_done.exists()
    untabled = run_cli("experiment", "sam", *options, "--done")
    assert untabled.returncode == 2 and "its own --table" in untabled.stderr
    assert sorted(path.name for path in (tmp_path / "runs").iterdir()) == folders


def test_the_shipped_planners_epochs_are_those_their_epoch_logs_ran():
    from graspbench.experiments.planners import SHIPPED
    from graspbench.planners.learned import models_root

    for name in ("mlgsl", "ggcnn2"):
        log = _read(models_root() / f"{name}.csv")
        assert SHIPPED[name].epochs == len(log) == int(log[-1]["epoch"]), name


def test_a_run_on_its_own_dataset_is_reused_whatever_path_names_that_dataset(
    tmp_path, small_dataset, monkeypatch
):
    import os

    settings = _settings(small_dataset, tmp_path / "runs", physical_images=0)
    absolute = RunSpec("mlgsl", 1, data=str(small_dataset))
    first = next(run_grid([absolute], settings, progress=False))
    monkeypatch.chdir(tmp_path)
    relative = RunSpec("mlgsl", 1, data=os.path.relpath(small_dataset))
    assert run_folder(relative, settings) == run_folder(absolute, settings)
    again = next(run_grid([relative], settings, progress=False))  # its manifest hash decides
    assert again["run_seconds"] == first["run_seconds"]


def test_only_other_runs_of_labels_write_their_table_without_a_plot(
    tmp_path, small_dataset, run_cli
):
    options = _tiny_options(small_dataset, tmp_path, "ci")
    table = tmp_path / "pix.csv"
    done = run_cli(
        "experiment", "labels", *options, "--only", "fcn-pixmse-k16-all-sam_none", "--table", table
    )
    assert done.returncode == 0, done.stderr
    assert [r["loss"] for r in _read(table)] == ["pixmse"]
    assert not table.with_suffix(".png").exists() and "plot written" not in done.stdout


def test_the_size_experiment_trains_twins_and_evaluates_each_at_its_own_image_size(
    tmp_path, small_dataset, run_cli
):
    import json

    other = tmp_path / "size-48"
    generate_dataset(replace(ISOLATED, image_size=48), other, workers=1, progress=False)
    table = tmp_path / "size.csv"
    common = [*_tiny_options(small_dataset, tmp_path, "ci"), "--table", table]
    done = run_cli("experiment", "size", *common, "--size-data", other)
    assert done.returncode == 0, done.stderr
    rows = _read(table)
    assert [r["run"] for r in rows] == [
        f"fcn-mlgsl-k2-all-sam_none-data_{small_dataset.name}",
        f"fcn-imgmse-k16-all-sam_none-data_{small_dataset.name}",
        "fcn-mlgsl-k2-all-sam_none-data_size-48",
        "fcn-imgmse-k16-all-sam_none-data_size-48",
    ]
    for row, size in zip(rows, (64, 64, 48, 48), strict=True):
        config = json.loads((tmp_path / row["folder"] / "sim" / "config.json").read_text())
        assert config["protocol"]["image_size"] == size
    elsewhere = tmp_path / "elsewhere"
    generate_dataset(replace(ISOLATED, image_size=48, seed=9), elsewhere, progress=False)
    bad = run_cli("experiment", "size", *common, "--size-data", elsewhere)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "differ in seed" in bad.stderr
    missing = run_cli("experiment", "size", *common)
    assert missing.returncode == 2 and "--size-data" in missing.stderr
    same = run_cli("experiment", "size", *common, "--size-data", small_dataset)
    assert same.returncode == 2 and "the same image size" in same.stderr


def test_a_training_state_of_another_dataset_is_refused_unless_overwritten(tmp_path, small_dataset):
    from graspbench.learning.train import train

    other = tmp_path / "other"
    generate_dataset(replace(ISOLATED, seed=8), other, workers=1, progress=False)
    settings = _settings(small_dataset, tmp_path / "runs", physical_images=0)
    # A folder whose cut-off training used other images (another experiment's, say).
    train(replace(train_args(SPECS[0], settings), data=other), progress=False)
    log = run_folder(SPECS[0], settings) / "model.csv"
    before = log.read_text()
    with pytest.raises(ExperimentError, match="cannot continue"):
        list(run_grid(SPECS[:1], settings, progress=False))
    assert log.read_text() == before  # nothing deleted
    list(run_grid(SPECS[:1], replace(settings, overwrite=True), progress=False))
    assert (run_folder(SPECS[0], settings) / RESULT).is_file()
    with pytest.raises(ExperimentError, match="same run twice"):
        run_table(SPECS[:1], settings, tmp_path / "twice.csv", "x", progress=False, seeds=[0, 0])
    assert not (tmp_path / "twice.csv.partial").exists()


def test_runs_returned_out_of_order_are_written_at_once_and_yielded_in_order(
    tmp_path, small_dataset
):
    import json
    import stat

    from graspbench.experiments.grid import _in_order
    from graspbench.parallel import folder_archive

    settings = _settings(small_dataset, tmp_path / "runs")
    specs = [RunSpec("mlgsl", k) for k in (1, 2, 3)]
    todo = [(spec, replace(settings, seed=0), "hash") for spec in specs]

    def returned(k: int) -> bytes:
        made = tmp_path / f"made{k}"
        made.mkdir()
        (made / RESULT).write_text(json.dumps({"key": {"worker": k}, "row": {"k": k}}))
        (made / "model.csv").write_text(f"epochs of run {k}")
        return folder_archive(made)

    old = run_folder(specs[0], settings)  # what a cut-off run left here before
    old.mkdir(parents=True)
    (old / "stale.txt").write_text("before")

    def results():  # the third run finishes first, then the first, then the second
        for index in (2, 0, 1):
            yield index, ({"k": index + 1}, returned(index + 1))

    rows = _in_order(todo, results())
    assert next(rows) == {"k": 1}
    # Both runs that came back are on disk although the third row is not yet wanted.
    assert run_folder(specs[2], settings).is_dir() and run_folder(specs[0], settings).is_dir()
    assert [next(rows), next(rows)] == [{"k": 2}, {"k": 3}]
    folder = run_folder(specs[0], settings)
    assert not (folder / "stale.txt").exists() and (folder / "model.csv").read_text() == (
        "epochs of run 1"
    )
    record = json.loads((folder / RESULT).read_text())
    assert record["key"] == run_key(specs[0], settings, "hash")  # this machine's key
    assert stat.S_IMODE(folder.stat().st_mode) & stat.S_IRGRP  # not mkdtemp's 0700
    assert not [p for p in (tmp_path / "runs").iterdir() if p.name.startswith(".")]
