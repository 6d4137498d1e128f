import csv
import subprocess
import sys

import numpy as np
import pytest
from conftest import TINY_CLUTTER, TINY_ISOLATED, rows_without_timing

from graspbench.planners import (
    BUILTIN_PLANNERS,
    Observation,
    PlannerError,
    load_planner,
    planner_factory,
    planner_names,
)
from graspbench.protocols.ceiling import CeilingError, measure_ceiling
from graspbench.protocols.compare import ReportError, compare_runs, markdown_report
from graspbench.protocols.metrics import wilson_interval
from graspbench.protocols.runner import RunError, run_protocol, units_of
from graspbench.protocols.spec import ProtocolError, load_protocol, protocol_names
from graspbench.protocols.tables import failure_causes, read_trials
from graspbench.sim.gripper import MAX_OPENING_M


@pytest.fixture
def tiny(tmp_path):
    (tmp_path / "tiny_clutter.toml").write_text(TINY_CLUTTER)
    (tmp_path / "tiny_isolated.toml").write_text(TINY_ISOLATED)
    return tmp_path


def test_shipped_protocols_load_with_their_sizes():
    names = {"isolated", "isolated-paper", "clutter", "clutter-paper", "pile", "packed"}
    assert names <= set(protocol_names())
    isolated = load_protocol("isolated")
    assert (isolated.kind, isolated.trials_per_object, isolated.objects) == (
        "isolated",
        30,
        "household",
    )
    # 540 attempts: a 95 % interval at 70 % success is at most about +-4 points.
    assert len(units_of(isolated)) == 540
    assert 1.96 * (0.7 * 0.3 / 540) ** 0.5 < 0.04
    assert len(units_of(load_protocol("isolated-paper"))) == 108  # the paper's 18 x 6
    clutter = load_protocol("clutter")
    assert (clutter.num_objects, clutter.rounds, clutter.max_consecutive_failures) == (10, 100, 5)
    assert load_protocol("clutter-paper").rounds == 10
    for name in ("pile", "packed"):
        vgn = load_protocol(name)
        assert (vgn.num_objects, vgn.rounds, vgn.max_consecutive_failures) == (5, 100, 2)


@pytest.mark.parametrize(
    "text,message",
    [
        ("name = 'x'\nkind = 'isolated'\nscene = ", "malformed protocol file"),
        ("name = 'x'\nkind = 'isolated'\nscene = 'isolated'\ncolour = 1\n", "unknown keys colour"),
        ("name = 'x'\nkind = 'isolated'\n", "missing keys scene"),
        (
            "name = 'x'\nkind = 'isolated'\nscene = 'isolated'\nrounds = '3'\n",
            "'rounds' must be int",
        ),
        ("name = 'x'\nkind = 'heap'\nscene = 'isolated'\n", "kind must be one of"),
        ("name = 'x'\nkind = 'clutter'\nscene = 'pile'\nrounds = 0\n", "rounds must be at least 1"),
        ("name = 'x'\nkind = 'clutter'\nscene = 'isolated'\n", "goes with scene 'isolated'"),
        ("name = 'x'\nkind = 'clutter'\nscene = 'pile'\nnum_objects = 500\n", "at most 64"),
    ],
)
def test_malformed_protocol_files_are_named_errors(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ProtocolError, match=message) as error:
        load_protocol(str(path))
    assert "bad.toml" in str(error.value)


def test_unknown_protocol_lists_the_valid_ones():
    with pytest.raises(ProtocolError, match="valid protocols are .*clutter.*isolated"):
        load_protocol("marathon")


def test_planner_registry():
    assert "random" in planner_names()
    assert load_planner("graspbench.planners.random_planner:RandomPlanner").name == "random"
    with pytest.raises(PlannerError, match="valid planners are .*random"):
        load_planner("psychic")
    with pytest.raises(PlannerError, match="cannot import planner"):
        load_planner("no_such_module:Planner")


@pytest.mark.parametrize("name", sorted(BUILTIN_PLANNERS))
def test_every_registry_name_resolves_to_its_class(name):
    assert planner_factory(name).__name__ == BUILTIN_PLANNERS[name].rpartition(":")[2]


def test_a_random_run_imports_neither_scipy_nor_torch(tmp_path):
    # Each process and spawned worker pays for its imports; the learned planners' libraries
    # are loaded only by the processes that run one.
    (tmp_path / "tiny.toml").write_text(TINY_ISOLATED)
    argv = ["run", "--planner", "random", "--protocol", str(tmp_path / "tiny.toml")]
    argv += ["--trials", "1", "--objects", "household", "--out", str(tmp_path / "run")]
    code = (
        "import sys; from graspbench.cli import main; "
        f"assert main({argv!r}) == 0; "
        "print(sorted(m for m in ('scipy', 'torch', 'trimesh') if m in sys.modules))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600
    )  # the timeout is a hang guard
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "[]"


def test_random_planner_aims_above_the_table_within_the_opening():
    depth = np.full((40, 40), 0.5, dtype=np.float32)
    depth[10:15, 20:30] = 0.45
    observation = Observation(depth, {"fx": 100.0, "fy": 100.0, "cx": 19.5, "cy": 19.5})
    planner = load_planner("random")
    for seed in range(20):
        (grasp,) = planner.plan(observation, np.random.default_rng(seed))
        assert 10 <= grasp.v < 15 and 20 <= grasp.u < 30
        assert 0 <= grasp.width <= MAX_OPENING_M * 100 / 0.45 + 1e-9


def test_wilson_interval():
    low, high = wilson_interval(81, 100)
    assert (round(low, 3), round(high, 3)) == (0.722, 0.875)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_same_seed_same_tables_for_any_worker_count_and_compare_passes(tiny):
    protocol = load_protocol(str(tiny / "tiny_clutter.toml"))
    run_protocol(protocol, "random", tiny / "a", workers=1, progress=False)
    run_protocol(protocol, "random", tiny / "b", workers=2, progress=False)
    a, b = rows_without_timing(tiny / "a"), rows_without_timing(tiny / "b")
    assert a == b and len({row["round"] for row in a}) == 3
    ends = [row["end"] for row in a]
    assert ends.count("") == len(a) - 3 and set(ends) - {""} <= {"cleared", "failure_limit"}
    regressed, lines = compare_runs(tiny / "a", tiny / "b")
    assert not regressed and len(lines) == 3 and lines[-1].endswith("-> ok")
    summary = (tiny / "a" / "summary.csv").read_text().splitlines()
    assert summary[0].startswith("protocol,objects,planner,attempts,successes,success_rate")
    report = markdown_report([tiny / "a"])
    assert "| random | tiny_clutter | primitives |" in report
    f = failure_causes(read_trials(tiny / "a"))
    assert report.rstrip().endswith(f"| {f['failures']} | {f['collision']} | {f['repeated']} | - |")
    assert f["failures"] == len(a) - sum(int(row["success"]) for row in a)


def test_failures_are_broken_down_into_collisions_and_repeats():
    def row(round_, success, collision, u, v):
        return {"round": round_, "success": success, "collision": collision, "u": u, "v": v}

    rows = [
        row("0", "0", "0", "40", "40"),
        row("0", "0", "0", "43", "44"),  # within 5 px of a failure: a repeat
        row("0", "0", "1", "60", "40"),  # moved on, and collided
        row("0", "1", "0", "61", "40"),  # a success never counts
        row("0", "0", "0", "61", "41"),  # after a success: not a repeat
        row("1", "0", "0", "61", "41"),  # a new round starts afresh
    ]
    assert failure_causes(rows) == {"failures": 5, "collision": 1, "repeated": 1}
    assert failure_causes([]) == {"failures": 0, "collision": 0, "repeated": 0}


def test_compare_flags_an_injected_regression(tiny):
    protocol = load_protocol(str(tiny / "tiny_isolated.toml")).with_overrides(trials_per_object=4)
    run_protocol(protocol, "random", tiny / "base", progress=False)
    rows = list(csv.DictReader(open(tiny / "base" / "trials.csv", newline="")))
    (tiny / "worse").mkdir()
    (tiny / "worse" / "config.json").write_text((tiny / "base" / "config.json").read_text())
    with open(tiny / "worse" / "trials.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=rows[0].keys(), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "success": 0})
    base_successes = sum(int(r["success"]) for r in rows)
    if base_successes < 5:  # inject successes into the baseline so a drop is detectable
        with open(tiny / "base" / "trials.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=rows[0].keys(), lineterminator="\n")
            writer.writeheader()
            for i, row in enumerate(rows):
                writer.writerow({**row, "success": int(i % 2 == 0)})
    regressed, lines = compare_runs(tiny / "base", tiny / "worse")
    assert regressed and f"verdict: {tiny / 'base'} is better" in lines[-1]
    assert lines[-1].endswith("-> REGRESSION")


def test_interrupted_run_resumes_to_the_same_table(tiny):
    protocol = load_protocol(str(tiny / "tiny_clutter.toml"))
    run_protocol(protocol, "random", tiny / "full", progress=False)
    full = rows_without_timing(tiny / "full")
    cut = tiny / "cut"
    run_protocol(protocol, "random", cut, progress=False)
    lines = (cut / "trials.csv").read_text().splitlines(keepends=True)
    # Keep the header, the first round and half of the next: as if killed mid-round.
    first_round = [line for line in lines[1:] if line.split(",")[4] == "0"]
    second_round = [line for line in lines[1:] if line.split(",")[4] == "1"]
    kept = [lines[0], *first_round, *second_round[: max(1, len(second_round) // 2)]]
    if len(second_round) == 1:
        kept[-1] = kept[-1].rsplit(",", 1)[0] + ",\n"  # its end marker not yet written
    (cut / "trials.csv").write_text("".join(kept))
    with pytest.raises(RunError, match="--resume"):
        run_protocol(protocol, "random", cut, progress=False)
    run_protocol(protocol, "random", cut, resume=True, progress=False)
    assert rows_without_timing(cut) == full


def test_resume_refuses_another_protocol(tiny):
    protocol = load_protocol(str(tiny / "tiny_isolated.toml"))
    run_protocol(protocol, "random", tiny / "run", progress=False)
    with pytest.raises(RunError, match="another protocol"):
        run_protocol(protocol.with_overrides(seed=9), "random", tiny / "run", resume=True)


def test_cli_run_smoke(tiny, run_cli):
    out = tiny / "smoke"
    result = run_cli(
        "run",
        "--planner",
        "random",
        "--protocol",
        str(tiny / "tiny_isolated.toml"),
        "--trials",
        "1",
        "--workers",
        "2",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    assert "tables written to" in result.stdout
    assert {p.name for p in out.iterdir()} == {
        "trials.csv",
        "summary.csv",
        "per_object.csv",
        "config.json",
    }
    again = run_cli(
        "run",
        "--planner",
        "random",
        "--protocol",
        str(tiny / "tiny_isolated.toml"),
        "--out",
        str(out),
    )
    assert again.returncode == 2 and "--resume" in again.stderr
    assert run_cli("compare", str(out), str(out)).returncode == 0


@pytest.mark.parametrize(
    "args,message",
    [
        (("run", "--planner", "psychic", "--protocol", "isolated"), "valid planners are"),
        (("run", "--planner", "random", "--protocol", "marathon"), "valid protocols are"),
        (
            ("run", "--planner", "random", "--protocol", "isolated", "--workers", "0"),
            "below the minimum 1",
        ),
        (
            ("run", "--planner", "random", "--protocol", "isolated", "--objects", "kitchen"),
            "unknown object set",
        ),
        (("compare", "/nonexistent/a", "/nonexistent/b"), "no trials.csv here"),
    ],
)
def test_cli_run_errors_are_one_line(args, message, run_cli):
    result = run_cli(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]


class NaNPlanner:
    """A planner whose network produces NaNs on real scenes (noisy depth), not on the check's."""

    name = "nan"

    def plan(self, observation, rng):
        from graspbench.grasp import Grasp

        if len(np.unique(observation.depth)) > 2:
            return [Grasp(float("nan"), 3.0, 0.0, 10.0)]
        return [Grasp(3.0, 3.0, 0.0, 10.0)]


def test_a_failing_planner_is_reported_with_the_trial_and_seed(tiny):
    protocol = load_protocol(str(tiny / "tiny_isolated.toml"))
    with pytest.raises(
        RunError, match=r"trial/round 0 \(seed \d+\) failed: ValueError: .*non-finite"
    ):
        run_protocol(protocol, f"{__name__}:NaNPlanner", tiny / "nan", progress=False)


class OffImagePlanner:
    name = "off"

    def plan(self, observation, rng):
        from graspbench.grasp import Grasp

        return [Grasp(1e6, -5.0, 0.0, 10.0)]


class BrokenPlanner:
    def __init__(self):
        raise RuntimeError("cuda missing")


def test_planner_bugs_are_clear_errors_and_leave_no_run_behind(tiny):
    protocol = load_protocol(str(tiny / "tiny_isolated.toml"))
    with pytest.raises(PlannerError, match="grasp outside the 48 x 48 px image"):
        run_protocol(protocol, f"{__name__}:OffImagePlanner", tiny / "off", progress=False)
    with pytest.raises(PlannerError, match="could not be built: RuntimeError: cuda missing"):
        run_protocol(protocol, f"{__name__}:BrokenPlanner", tiny / "broken", progress=False)
    # The failed runs wrote at most a header, which does not block a fresh run.
    run_protocol(protocol, "random", tiny / "off", progress=False)
    (tiny / "a_file").write_text("")
    with pytest.raises(RunError, match="is a file"):
        run_protocol(protocol, "random", tiny / "a_file", progress=False)


def test_compare_refuses_runs_of_different_protocols_and_exact_spots_changes(tiny):
    isolated = load_protocol(str(tiny / "tiny_isolated.toml"))
    run_protocol(isolated, "random", tiny / "one", progress=False)
    run_protocol(isolated.with_overrides(seed=4), "random", tiny / "other_seed", progress=False)
    with pytest.raises(ReportError, match=r"\(seed 3\).*\(seed 4\).*one protocol and seed"):
        compare_runs(tiny / "one", tiny / "other_seed")
    run_protocol(isolated, "random", tiny / "again", progress=False)
    assert compare_runs(tiny / "one", tiny / "again", exact=True)[0] is False
    trials = tiny / "again" / "trials.csv"
    lines = trials.read_text().splitlines(keepends=True)
    cells = lines[3].split(",")
    cells[12] = "1.000000"  # the u of the third attempt
    lines[3] = ",".join(cells)
    trials.write_text("".join(lines))
    regressed, report = compare_runs(tiny / "one", tiny / "again", exact=True)
    assert regressed and "DIFFERS from the baseline from line 4" in report[-1]


def test_ceiling_counts_trials_some_grasp_wins_for_any_worker_count(tiny, tmp_path):
    protocol = load_protocol(str(tiny / "tiny_isolated.toml"))
    one = measure_ceiling(protocol, tmp_path / "one", candidates=12, workers=1, progress=False)
    two = measure_ceiling(protocol, tmp_path / "two", candidates=12, workers=2, progress=False)
    assert one == two
    assert [r.trial for r in one] == list(range(len(units_of(protocol))))
    assert [(r.seed, r.object) for r in one] == [(u.seed, u.object) for u in units_of(protocol)]
    for r in one:
        assert r.successes <= r.screened <= r.candidates == 12
        assert r.solvable == (r.successes > 0)
    assert any(r.solvable for r in one)
    for name in ("per_trial.csv", "per_object.csv"):
        assert (tmp_path / "one" / name).read_text() == (tmp_path / "two" / name).read_text()
    with open(tmp_path / "one" / "per_object.csv", newline="") as handle:
        rows = {row["object"]: row for row in csv.DictReader(handle)}
    assert int(rows["all"]["trials"]) == len(one)
    assert int(rows["all"]["solvable"]) == sum(r.solvable for r in one)


def test_ceiling_refuses_a_full_folder_and_resumes_a_cut_one(tiny, tmp_path):
    protocol = load_protocol(str(tiny / "tiny_isolated.toml"))
    whole = measure_ceiling(protocol, tmp_path, candidates=6, progress=False)
    expected = {n: (tmp_path / n).read_text() for n in ("per_trial.csv", "per_object.csv")}
    with pytest.raises(CeilingError, match="--resume"):
        measure_ceiling(protocol, tmp_path, candidates=6, progress=False)
    with pytest.raises(CeilingError, match="another protocol"):
        measure_ceiling(protocol, tmp_path, candidates=7, progress=False, resume=True)
    lines = expected["per_trial.csv"].splitlines(keepends=True)
    (tmp_path / "per_trial.csv").write_text("".join(lines[:3]))  # cut after two trials
    assert measure_ceiling(protocol, tmp_path, candidates=6, progress=False, resume=True) == whole
    for name, text in expected.items():
        assert (tmp_path / name).read_text() == text


def test_ceiling_of_a_clutter_protocol_is_a_clear_error(tiny, tmp_path):
    with pytest.raises(CeilingError, match="isolated protocols only"):
        measure_ceiling(load_protocol(str(tiny / "tiny_clutter.toml")), tmp_path, progress=False)
    result = subprocess.run(
        [sys.executable, "-m", "graspbench.cli", "ceiling", "--protocol", "clutter"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "isolated protocols only" in result.stderr
    assert not (tmp_path / "runs").exists()


class RecordingPlanner:
    """Aims at the image centre and records the optional hooks it is called with."""

    name = "recording"

    def __init__(self):
        self.events = []

    def reset(self):
        self.events.append(("reset",))

    def plan(self, observation, rng):
        from graspbench.grasp import Grasp

        h, w = observation.depth.shape
        self.events.append(("plan",))
        return [Grasp((w - 1) / 2, (h - 1) / 2, 0.0, w / 4)]

    def observe(self, grasp, outcome):
        self.events.append(("observe", grasp, outcome))


def test_planner_hooks_are_called_in_order_with_each_attempts_outcome(tiny):
    from graspbench.protocols.runner import play_unit, protocol_env

    protocol = load_protocol(str(tiny / "tiny_clutter.toml"))
    planner = RecordingPlanner()
    env = protocol_env(protocol)
    try:
        rows = [
            row
            for unit in units_of(protocol)[:2]
            for row in play_unit(env, planner, "recording", protocol, unit)
        ]
    finally:
        env.close()
    kinds = [event[0] for event in planner.events]
    per_round = [sum(1 for r in rows if r["round"] == i) for i in (0, 1)]
    assert min(per_round) >= 1 and sum(per_round) > 2  # two rounds, several attempts
    assert kinds == [
        kind for attempts in per_round for kind in ["reset", *["plan", "observe"] * attempts]
    ]
    observed = [event for event in planner.events if event[0] == "observe"]
    for (_, grasp, outcome), row in zip(observed, rows, strict=True):
        assert (grasp.u, grasp.v) == (row["u"], row["v"])
        assert outcome.success == bool(row["success"])
        assert outcome.collision == bool(row["collision"])
        assert outcome.lift_height_m == row["lift_height_m"]


class ObserveFails(RecordingPlanner):
    def observe(self, grasp, outcome):
        raise KeyError("no memory")


def test_a_planner_whose_observe_raises_stops_the_run_with_the_trial_and_seed(tiny):
    protocol = load_protocol(str(tiny / "tiny_isolated.toml"))
    with pytest.raises(RunError, match=r"trial/round 0 \(seed \d+\) failed: KeyError: 'no memory'"):
        run_protocol(protocol, f"{__name__}:ObserveFails", tiny / "observe", progress=False)
