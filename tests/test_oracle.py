"""The oracle and the planners' filters: what a privileged planner wins, what a real one skips."""

import csv
import math

import numpy as np
import pytest
from conftest import TINY_CLUTTER, TINY_ISOLATED

from graspbench.grasp import Grasp
from graspbench.planners import Observation, Outcome, load_planner
from graspbench.planners.check import TABLE_DEPTH_M, synthetic_observation
from graspbench.planners.filters import (
    MEMORY_RADIUS_PX,
    FailureMemory,
    footprint_blocked,
    footprints_blocked,
)
from graspbench.planners.oracle import OracleError, OraclePlanner
from graspbench.protocols.ceiling import measure_ceiling
from graspbench.protocols.runner import play_unit, protocol_env, run_protocol, units_of
from graspbench.protocols.spec import load_protocol
from graspbench.sim.camera import CameraIntrinsics


@pytest.fixture
def tiny(tmp_path):
    (tmp_path / "tiny_clutter.toml").write_text(TINY_CLUTTER)
    (tmp_path / "tiny_isolated.toml").write_text(TINY_ISOLATED)
    return tmp_path


def test_the_oracle_wins_exactly_the_ceilings_trials_on_an_isolated_protocol(tiny):
    protocol = load_protocol(str(tiny / "tiny_isolated.toml"))
    ceiling = measure_ceiling(protocol, tiny / "ceiling", candidates=12, progress=False)
    run_protocol(
        protocol, "oracle", tiny / "oracle", progress=False, planner_options={"candidates": 12}
    )
    with open(tiny / "oracle" / "trials.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["seed"]) for r in rows] == [c.seed for c in ceiling]
    assert [r["success"] == "1" for r in rows] == [c.solvable for c in ceiling]
    assert any(c.solvable for c in ceiling) and not all(c.solvable for c in ceiling)


def test_the_oracle_never_does_worse_than_its_best_candidate_in_clutter(tiny):
    protocol = load_protocol(str(tiny / "tiny_clutter.toml"))
    oracle = OraclePlanner(candidates=16)
    env = protocol_env(protocol)
    found: list[bool] = []
    try:
        rows = play_unit(
            env,
            oracle,
            "oracle",
            protocol,
            units_of(protocol)[0],
            before_step=lambda i, grasp: found.append(any(t.success for t in oracle.last_trials)),
        )
    finally:
        env.close()
    assert len(rows) == len(found) >= 2
    for row, some_candidate_won in zip(rows, found, strict=True):
        if some_candidate_won:
            assert row["success"] == 1
    assert sum(found) >= 1


def test_the_oracle_prefers_the_success_that_disturbs_least(tiny):
    protocol = load_protocol(str(tiny / "tiny_clutter.toml"))
    oracle = OraclePlanner(candidates=24, choices=24)
    env = protocol_env(protocol)
    try:
        obs, info = env.reset(seed=units_of(protocol)[0].seed)
        oracle.attach(env, np.random.SeedSequence([1, 2, 3]))
        grasps = oracle.plan(Observation(obs["depth"], info["intrinsics"]), None)
    finally:
        env.close()
    wins = [t for t in oracle.last_trials if t.success]
    assert wins, "the scene has a winning candidate"
    least = min(t.disturbance_m for t in wins)
    assert grasps[0] in [t.grasp for t in wins if t.disturbance_m == least]


def test_the_oracle_refuses_to_plan_without_the_simulator():
    with pytest.raises(OracleError, match="needs the simulator"):
        OraclePlanner().plan(synthetic_observation(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="at least 1"):
        OraclePlanner(candidates=0)


@pytest.mark.parametrize(
    "args,message",
    [
        (("--candidates", "0"), "below the minimum 1"),
        (("--model", "models/mlgsl.pt"), "does not take the options model"),
        (("--planner-option", "choices=0"), "choices must be at least 1"),
    ],
)
def test_bad_oracle_options_are_one_line_errors(tiny, run_cli, args, message):
    out = tiny / "bad"
    result = run_cli(
        "run",
        "--planner",
        "oracle",
        "--protocol",
        str(tiny / "tiny_isolated.toml"),
        "--out",
        str(out),
        *args,
    )
    assert result.returncode == 2 and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()
    other = run_cli("run", "--planner", "random", "--protocol", "ci", "--candidates", "4")
    assert other.returncode == 2 and "oracle's option" in other.stderr


# --- the filters of a real planner ---------------------------------------------------------


def _scene_with_neighbour() -> tuple[np.ndarray, float, Grasp]:
    """A 4 cm block in the middle of a 96 px image, a 10 cm box 1 cm to its right."""
    size = 96
    fx = CameraIntrinsics.for_view(size).fx
    depth = np.full((size, size), TABLE_DEPTH_M, dtype=np.float32)
    px = TABLE_DEPTH_M / fx  # metres per pixel at the table
    half_block = round(0.015 / px)
    c = size // 2
    depth[c - half_block : c + half_block + 1, c - half_block : c + half_block + 1] -= 0.04
    gap = round(0.01 / px)
    left = c + half_block + gap
    depth[c - 3 * half_block : c + 3 * half_block, left : left + round(0.03 / px)] -= 0.10
    width = 2 * half_block + 2 * round(0.005 / px)  # 5 mm clearance each side
    across = Grasp(float(c), float(c), 0.0, float(width))  # closing along u: towards the box
    return depth, fx, across


def test_the_footprint_filter_rejects_a_finger_landing_on_the_box_beside_the_target():
    depth, fx, towards_box = _scene_with_neighbour()
    assert footprint_blocked(towards_box, depth, fx)
    along_box = Grasp(towards_box.u, towards_box.v, math.pi / 2, towards_box.width)
    assert not footprint_blocked(along_box, depth, fx)
    table_only = depth.copy()
    table_only[depth < TABLE_DEPTH_M - 0.05] = TABLE_DEPTH_M
    assert not footprint_blocked(towards_box, table_only, fx)
    # One batch of grasps at several depths (pads of several sizes) decides as one by one.
    on_box = Grasp(towards_box.u + 10, towards_box.v, 0.3, 8.0)
    batch = [towards_box, along_box, on_box, Grasp(2.0, 2.0, 1.0, 30.0)]
    assert footprints_blocked(batch, depth, fx) == [footprint_blocked(g, depth, fx) for g in batch]


def test_failure_memory_forgets_a_place_only_when_it_changes():
    depth, _, grasp = _scene_with_neighbour()
    memory = FailureMemory()
    memory.seen(depth)
    memory.record(grasp, success=False)
    near = Grasp(grasp.u + MEMORY_RADIUS_PX - 1, grasp.v, 0.3, grasp.width)
    far = Grasp(grasp.u, grasp.v + MEMORY_RADIUS_PX + 1, 0.3, grasp.width)
    centres = memory.unchanged(depth + np.float32(0.001))  # sensor noise: unchanged
    assert FailureMemory.repeats(near, centres) and not FailureMemory.repeats(far, centres)
    moved = depth.copy()
    moved[depth < TABLE_DEPTH_M - 0.03] = TABLE_DEPTH_M  # the block went away
    assert memory.unchanged(moved) == []
    memory.clear()
    assert memory.unchanged(depth) == []


def test_failure_memory_stops_a_learned_planner_repeating_a_failed_grasp():
    observation = synthetic_observation()
    rng = np.random.default_rng(0)
    plain = load_planner("mlgsl", {"avoid_repeats": False})
    remembering = load_planner("mlgsl")  # on by default
    first = remembering.plan(observation, rng)[0]
    assert first == plain.plan(observation, rng)[0]  # the filter changes nothing before a failure
    remembering.observe(first, Outcome(success=False, collision=False, lift_height_m=0.0))
    second = remembering.plan(observation, rng)[0]
    assert math.hypot(second.u - first.u, second.v - first.v) >= MEMORY_RADIUS_PX
    assert plain.plan(observation, rng)[0] == first  # without memory: the same grasp again
    remembering.reset()
    assert remembering.plan(observation, rng)[0] == first


def test_report_shows_each_planners_share_of_the_oracle_on_the_same_units(tiny):
    from graspbench.protocols.compare import markdown_report, oracle_share

    protocol = load_protocol(str(tiny / "tiny_isolated.toml")).with_overrides(trials_per_object=2)
    run_protocol(protocol, "oracle", tiny / "oracle", progress=False)
    run_protocol(protocol, "random", tiny / "random", progress=False)
    with open(tiny / "oracle" / "trials.csv", newline="") as handle:
        oracle_wins = sum(int(r["success"]) for r in csv.DictReader(handle))
    with open(tiny / "random" / "trials.csv", newline="") as handle:
        random_wins = sum(int(r["success"]) for r in csv.DictReader(handle))
    share = oracle_share(tiny / "oracle", tiny / "random")
    assert (share.planner_score, share.oracle_score) == (random_wins, oracle_wins) != (0, 0)
    assert share.units == len(units_of(protocol))
    assert share.low <= share.share == random_wins / oracle_wins <= share.high
    report = markdown_report([tiny / "random", tiny / "oracle"])
    assert "share of the oracle" in report.splitlines()[0]
    assert f"({random_wins}/{oracle_wins})" in report.splitlines()[2]
    assert "share of the oracle" not in markdown_report([tiny / "random"])


def test_failure_causes_find_a_grasp_that_was_only_too_narrow_and_resume(tiny):
    from graspbench.protocols.failures import FailureAnalysisError, analyse_failures, cause_table
    from graspbench.protocols.tables import CAUSES_FILE

    protocol = load_protocol(str(tiny / "tiny_isolated.toml")).with_overrides(trials_per_object=2)
    run_protocol(protocol, "oracle", tiny / "oracle", progress=False)
    # The oracle's winning grasps closed to 1 px: a run that lost only by its width.
    narrow = tiny / "narrow"
    narrow.mkdir()
    (narrow / "config.json").write_text((tiny / "oracle" / "config.json").read_text())
    with open(tiny / "oracle" / "trials.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    won = [r["round"] for r in rows if r["success"] == "1"]
    for row in rows:
        if row["success"] == "1":
            row.update(success="0", width_px="1.0", end="failure", collision="0")
    with open(narrow / "trials.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    causes = analyse_failures(narrow)
    assert [c["trial"] for c in causes] == [r["round"] for r in rows if r["end"] == "failure"]
    narrowed = {c["trial"]: c["cause"] for c in causes if c["trial"] in won}
    # A grasp works at each of those centres (the oracle's): never misplaced; opened fully
    # at the oracle's angle it mostly works again (a full opening is not the oracle's).
    assert set(narrowed.values()) <= {"too_narrow", "misrotated"} and len(won) >= 4
    assert list(narrowed.values()).count("too_narrow") > len(won) / 2
    text = (narrow / CAUSES_FILE).read_text()
    (narrow / CAUSES_FILE).write_text("".join(text.splitlines(keepends=True)[:2]))  # cut
    assert analyse_failures(narrow) == causes
    assert (narrow / CAUSES_FILE).read_text() == text
    table = cause_table(narrow, causes, tiny / "oracle")
    assert f"| all | {len(rows)} | 0 | {len(won)} | {len(rows) - len(won)} |" in table
    # Causes belong to the trials they were found in: replacing the run deletes them.
    run_protocol(protocol, "random", narrow, overwrite=True, progress=False)
    assert not (narrow / CAUSES_FILE).exists()
    clutter = load_protocol(str(tiny / "tiny_clutter.toml"))
    run_protocol(clutter, "random", tiny / "clutter", progress=False)
    with pytest.raises(FailureAnalysisError, match="isolated runs only"):
        analyse_failures(tiny / "clutter")
