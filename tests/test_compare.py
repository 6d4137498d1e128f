"""Paired comparisons, their statistics, the run summary and the progress lines."""

import io
import json
import math

import pytest
from conftest import TINY_CLUTTER, TINY_ISOLATED

from graspbench.protocols.compare import ReportError, markdown_report, paired_comparison
from graspbench.protocols.metrics import (
    mcnemar_exact,
    mean_interval,
    paired_difference_interval,
    signed_rank_p,
)
from graspbench.protocols.progress import Progress
from graspbench.protocols.runner import run_protocol
from graspbench.protocols.spec import ProtocolError, load_protocol
from graspbench.protocols.tables import format_summary, read_trials, summarise


def test_mcnemar_exact_against_hand_computed_tables():
    assert mcnemar_exact(0, 0) == 1.0  # all ties: nothing to tell the arms apart
    assert mcnemar_exact(5, 0) == pytest.approx(2 / 2**5)  # one-sided table
    assert mcnemar_exact(0, 6) == pytest.approx(2 / 2**6)
    assert mcnemar_exact(3, 1) == pytest.approx(2 * (1 + 4) / 16)
    assert mcnemar_exact(1, 3) == mcnemar_exact(3, 1)
    assert mcnemar_exact(4, 4) == 1.0  # 2 * P(X <= 4) for Binomial(8, 1/2) exceeds 1


def test_paired_interval_against_hand_computed_tables():
    # All ties over 10 pairs: each discordant cell gets 1 of 12, so the half width is
    # 1.96 * sqrt((2 / 12) / 12).
    low, high = paired_difference_interval(0, 0, 10)
    assert high == pytest.approx(1.959964 * math.sqrt(2 / 12 / 12), abs=1e-6)
    assert low == pytest.approx(-high)
    # 2 pairs only A won, 6 only B won, 50 pairs: (7 - 3) / 52 +- 1.96 sqrt((10/52 -
    # (4/52)^2) / 52).
    half = 1.959964 * math.sqrt((10 / 52 - (4 / 52) ** 2) / 52)
    low, high = paired_difference_interval(2, 6, 50)
    assert (low, high) == pytest.approx((4 / 52 - half, 4 / 52 + half), abs=1e-6)
    # A one-sided table cannot leave [-1, 1].
    assert paired_difference_interval(0, 3, 3)[1] <= 1.0
    assert paired_difference_interval(0, 0, 0) == (-1.0, 1.0)


def test_signed_rank_and_mean_interval_against_hand_computed_cases():
    assert signed_rank_p([0.0, 0.0, 0.0]) == 1.0
    assert signed_rank_p([1.0, 2.0, 3.0, 4.0, 5.0]) == pytest.approx(2 / 32)
    # W- = 2: the sign patterns with a negative rank sum <= 2 are {}, {1}, {2}.
    assert signed_rank_p([1.0, -2.0, 3.0, 4.0, 5.0]) == pytest.approx(2 * 3 / 32)
    mean, low, high = mean_interval([1.0, 2.0, 3.0])
    assert mean == 2.0 and high - mean == pytest.approx(4.302653 * 1 / math.sqrt(3), abs=1e-5)
    mean, low, high = mean_interval([2.0])
    assert mean == 2.0 and math.isnan(low) and math.isnan(high)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("paired")
    (folder / "iso.toml").write_text(
        TINY_ISOLATED.replace("trials_per_object = 1", "trials_per_object = 2")
    )
    (folder / "clutter.toml").write_text(TINY_CLUTTER)
    isolated = load_protocol(str(folder / "iso.toml"))
    clutter = load_protocol(str(folder / "clutter.toml"))
    for planner in ("random", f"{__name__}:CentrePlanner"):
        label = planner.rsplit(":", 1)[-1]
        run_protocol(isolated, planner, folder / f"iso-{label}", progress=False)
        run_protocol(clutter, planner, folder / f"clutter-{label}", progress=False)
    run_protocol(isolated.with_overrides(seed=9), "random", folder / "iso-seed9", progress=False)
    coarse = isolated.with_overrides(solver_residual=1e-3)
    run_protocol(coarse, "random", folder / "iso-coarse-solver", progress=False)
    return folder


class CentrePlanner:
    """Aims at the image centre across the columns: another planner on the same scenes."""

    def plan(self, observation, rng):
        from graspbench.grasp import Grasp

        h, w = observation.depth.shape
        return [Grasp((w - 1) / 2, (h - 1) / 2, 0.0, w / 4)]


def _count(rows, key):
    return {r["round"]: int(r[key]) for r in rows}


def test_isolated_runs_are_paired_trial_by_trial(runs):
    c = paired_comparison(runs / "iso-random", runs / "iso-CentrePlanner")
    a = _count(read_trials(runs / "iso-random"), "success")
    b = _count(read_trials(runs / "iso-CentrePlanner"), "success")
    assert c.kind == "isolated" and c.units == len(a) == len(b)
    assert c.only_a == sum(a[k] and not b[k] for k in a)
    assert c.only_b == sum(b[k] and not a[k] for k in a)
    assert c.difference == pytest.approx((sum(b.values()) - sum(a.values())) / len(a))
    assert c.p_value == mcnemar_exact(c.only_a, c.only_b)
    assert c.describe()[-1].startswith("verdict: ")
    same = paired_comparison(runs / "iso-random", runs / "iso-random")
    assert (same.only_a, same.only_b, same.p_value, same.verdict) == (0, 0, 1.0, "none")


def test_clutter_runs_are_paired_round_by_round(runs):
    c = paired_comparison(runs / "clutter-random", runs / "clutter-CentrePlanner")
    a, b = read_trials(runs / "clutter-random"), read_trials(runs / "clutter-CentrePlanner")
    removed_a = [sum(int(r["success"]) for r in a if r["round"] == str(i)) for i in range(3)]
    removed_b = [sum(int(r["success"]) for r in b if r["round"] == str(i)) for i in range(3)]
    assert c.kind == "clutter" and c.units == 3
    assert (c.a_score, c.b_score) == (sum(removed_a), sum(removed_b))
    assert c.difference == pytest.approx((sum(removed_b) - sum(removed_a)) / 3)
    report = markdown_report([runs / "clutter-random", runs / "clutter-CentrePlanner"])
    assert "| - |" in report.splitlines()[2] and "obj/round" in report.splitlines()[3]
    assert "collided before closing" in report.splitlines()[0]


def test_runs_of_different_protocols_or_seeds_are_not_paired(runs):
    with pytest.raises(ReportError, match=r"'tiny_isolated' \(seed 3\).*\(seed 9\)"):
        paired_comparison(runs / "iso-random", runs / "iso-seed9")
    with pytest.raises(ReportError, match="only runs of one protocol and seed"):
        paired_comparison(runs / "iso-random", runs / "clutter-random")


def test_runs_that_differ_in_physics_only_are_paired_and_say_so(runs):
    c = paired_comparison(runs / "iso-random", runs / "iso-coarse-solver")
    assert c.kind == "isolated" and c.units == len(read_trials(runs / "iso-random"))
    assert c.physics == "solver_residual 1e-07 vs 0.001"
    assert c.describe()[0].endswith(": solver_residual 1e-07 vs 0.001")
    config = json.loads((runs / "iso-coarse-solver" / "config.json").read_text())
    assert config["protocol"]["solver_residual"] == 1e-3
    default = json.loads((runs / "iso-random" / "config.json").read_text())
    assert "solver_residual" not in default["protocol"]  # older configs keep matching
    assert paired_comparison(runs / "iso-random", runs / "iso-random").physics == ""


def test_overrides_that_do_not_apply_to_the_kind_are_refused():
    with pytest.raises(ProtocolError, match="--trials does not apply"):
        load_protocol("clutter").with_overrides(trials_per_object=3)
    with pytest.raises(ProtocolError, match="--rounds does not apply"):
        load_protocol("isolated").with_overrides(rounds=3)
    assert load_protocol("isolated").with_overrides(trials_per_object=2).trials_per_object == 2
    with pytest.raises(ProtocolError, match=r"solver_residual must be in \(0, 1\)"):
        load_protocol("isolated").with_overrides(solver_residual=2.0)


def test_summary_is_an_aligned_table_in_percent(runs):
    rows = read_trials(runs / "clutter-random")
    s = summarise(rows)
    text = format_summary(s, load_protocol(str(runs / "clutter.toml")).as_dict())
    lines = text.splitlines()
    assert "a round ends when the table is empty or after 2 consecutive failures" in lines[0]
    assert lines[1].lstrip().startswith("grasp success rate (GSR)")
    assert lines[2].lstrip().startswith("declutter rate (DR)")
    assert f"{100 * s['success_rate']:.1f} %" in lines[1]
    # The values are right-aligned in one column.
    assert len({line.index(" %") for line in lines[1:4]}) == 1


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_progress_writes_a_line_every_interval_when_not_a_terminal():
    stream, clock = io.StringIO(), FakeClock()
    progress = Progress(total=5, unit="round", label="p", stream=stream, clock=clock)
    for step in range(5):
        clock.now = 20.0 * step  # 0, 20, 40, 60, 80 s
        progress.update(attempts=2, successes=1, placed=4)
    progress.close()
    lines = stream.getvalue().splitlines()
    # The first update, then >= 30 s after the last line (40 s, 80 s); close adds nothing new.
    assert [line.split(":")[1].split(",")[0].strip() for line in lines] == [
        "1/5 rounds",
        "3/5 rounds",
        "5/5 rounds",
    ]
    assert lines[-1] == "p: 5/5 rounds, success 50.0 %, removal 25.0 %, 80 s elapsed"
    quiet = io.StringIO()
    off = Progress(total=1, stream=quiet, enabled=False)
    off.update(1, 1)
    off.close()
    assert quiet.getvalue() == ""


def test_cli_compare_of_unpairable_runs_is_one_line_and_exit_2(runs, capsys):
    from graspbench.cli import main

    assert main(["compare", str(runs / "iso-random"), str(runs / "iso-seed9")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "iso-random ran 'tiny_isolated' (seed 3)" in err[0]
    assert "iso-seed9 ran 'tiny_isolated' (seed 9)" in err[0]
    assert main(["compare", str(runs / "iso-random"), str(runs / "iso-CentrePlanner")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1].startswith("verdict: ") and "McNemar exact p = " in out[1]


@pytest.mark.parametrize(
    "args,message",
    [
        (["--protocol", "clutter", "--trials", "2"], "--trials does not apply"),
        (["--protocol", "isolated", "--rounds", "2"], "--rounds does not apply"),
    ],
)
def test_cli_overrides_of_the_wrong_kind_are_refused_before_anything_runs(
    tmp_path, capsys, args, message
):
    from graspbench.cli import main

    out = tmp_path / "never"
    assert main(["run", "--planner", "random", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not out.exists()


def test_a_data_root_without_protocols_is_one_line(tmp_path, monkeypatch, run_cli):
    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "nowhere"))
    result = run_cli("run", "--planner", "random", "--protocol", "ci", "--out", tmp_path / "r")
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and "no protocols folder at" in lines[0]
    assert not (tmp_path / "r").exists()


def test_cli_compare_pools_pairs_of_runs_into_one_test(runs, tmp_path, capsys):
    import shutil

    from graspbench.cli import main
    from graspbench.protocols.compare import pooled_comparison

    a, b = runs / "iso-random", runs / "iso-CentrePlanner"
    # Stand-ins for a second seed's runs: other folders (here with the same units).
    a2, b2 = tmp_path / "a2", tmp_path / "b2"
    shutil.copytree(a, a2)
    shutil.copytree(b, b2)
    assert main(["compare", str(a), str(b), "--pair", str(a2), str(b2)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"pooled over 2 pairs: A = {a}, {a2}; B = {b}, {b2}"
    pooled = pooled_comparison([(a, b), (a2, b2)])
    single = paired_comparison(a, b)
    assert pooled.units == 2 * single.units and pooled.b_score == 2 * single.b_score
    assert f"B {pooled.b_score}/{pooled.total}" in out[1]
    # The same run on one side of two pairs would count its units twice.
    assert main(["compare", str(a), str(b), "--pair", str(a), str(b2)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"graspbench: error: {a} is run A of two pairs; pooled pairs need distinct runs"]
    assert main(["compare", str(a), str(b), "--pair", str(a2), str(b2), "--exact"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["graspbench: error: --exact compares two runs, not pooled pairs"]
