"""Summary rows over seeds and the claims' verdict rules, on hand-made tables."""

import csv
import json
import statistics
from dataclasses import replace
from pathlib import Path

import pytest

from graspbench.experiments import paper
from graspbench.experiments.claims import (
    CLAIMS,
    CLUTTER,
    COLLAPSE_FRACTION,
    LABELS,
    LOSS_NAMES,
    MIN_SEEDS,
    ONCE,
    SAM,
    SAM_LAYERS,
    SIZE,
    SIZE_DATA,
    SIZE_DATA_128,
    VERDICT_COLUMNS,
    Claim,
    ClaimError,
    claims_markdown,
    claims_table,
    decide,
    summary_rows,
)
from graspbench.experiments.grid import RunSpec
from graspbench.learning.config import LOSSES, SAM_PLACEMENTS
from graspbench.protocols.runner import COLUMNS
from graspbench.protocols.tables import summarise

PROTOCOL = {"name": "hand", "kind": "isolated", "seed": 1}


def _run(folder, wins):
    """A hand-made isolated run: trial i won iff wins[i]."""
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"protocol": PROTOCOL, "planner": "x"}))
    with open(folder / "trials.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        for i, won in enumerate(wins):
            row = dict.fromkeys(COLUMNS, "0")
            row.update(
                protocol="hand",
                objects="set",
                planner="x",
                seed=str(100 + i),
                round=str(i),
                object="cube",
                target="cube",
                success=str(int(won)),
                scene_objects="1",
                objects_left=str(1 - int(won)),
                end="success" if won else "failure",
            )
            writer.writerow(row)
    assert summarise(list(csv.DictReader(open(folder / "trials.csv"))))["attempts"] == len(wins)
    return folder


def _rows(tmp_path, name, top1s, wins_per_seed):
    rows = []
    for seed, (top1, wins) in enumerate(zip(top1s, wins_per_seed, strict=True)):
        folder = _run(tmp_path / f"{name}-s{seed}" / "sim", wins).parent
        rows.append(
            {
                "run": name,
                "seed": str(seed),
                "init": "kaiming",
                "sim_protocol": "hand",
                "sim_objects": "set",
                "top1": str(top1),
                "top5": str(top1 + 0.05),
                "physical_top1": str(top1 - 0.1),
                "sim_success_rate": str(sum(wins) / len(wins)),
                "sim_removal_rate": "",
                "folder": str(folder),
            }
        )
    return rows


def test_summary_rows_are_the_mean_and_sd_of_the_seed_rows(tmp_path):
    rows = _rows(tmp_path, "a", [0.80, 0.84, 0.86], [[1, 0], [1, 1], [0, 0]])
    rows += _rows(tmp_path, "b", [0.5], [[1, 1]])
    a, b = summary_rows(rows)
    assert (a["run"], a["seeds"], a["seed_list"]) == ("a", 3, "0 1 2")
    assert a["top1_mean"] == pytest.approx(statistics.fmean([0.80, 0.84, 0.86]))
    assert a["top1_sd"] == pytest.approx(statistics.stdev([0.80, 0.84, 0.86]))
    assert a["sim_success_rate_mean"] == pytest.approx(0.5)
    assert a["sim_removal_rate_mean"] is None and a["sim_removal_rate_sd"] is None
    assert b["seeds"] == 1 and b["top1_sd"] is None and b["top1_mean"] == 0.5


def _claim(rule):
    return Claim("hand-made", "table.csv", "a", "b", rule)


def test_each_rule_gives_its_verdict_on_hand_made_tables(tmp_path):
    same = [[1, 0] * 20] * 3  # 40 trials a seed, half won
    better = [[1, 1] * 20] * 3
    # matches: the same outcomes, Top-1 within 0.03.
    rows = _rows(tmp_path / "m", "a", [0.80, 0.82, 0.81], same)
    rows += _rows(tmp_path / "m", "b", [0.82, 0.83, 0.80], same)
    assert decide(_claim("matches"), rows)["verdict"] == "reproduced"
    # Same outcomes, but Top-1 4 points apart: not a match.
    far = _rows(tmp_path / "f", "a", [0.77, 0.78, 0.77], same) + rows[3:]
    assert decide(_claim("matches"), far)["verdict"] == "not reproduced"
    # A wins 60 more of 120 pooled trials than B: better, and B is worse than A.
    rows = _rows(tmp_path / "b", "a", [0.8] * 3, better) + _rows(
        tmp_path / "b", "b", [0.8] * 3, same
    )
    verdict = decide(_claim("better"), rows)
    assert verdict["verdict"] == "reproduced" and verdict["seeds"] == 3
    assert "+50.00 points" in verdict["paired"] and "120 units" in verdict["paired"]
    assert decide(_claim("matches"), rows)["verdict"] == "not reproduced"
    assert decide(_claim("not_worse"), rows)["verdict"] == "reproduced"
    swapped = [{**r, "run": {"a": "b", "b": "a"}[r["run"]]} for r in rows]
    assert decide(_claim("not_worse"), swapped)["verdict"] == "not reproduced"
    assert decide(_claim("better"), swapped)["verdict"] == "not reproduced"
    # collapses: Top-1 against the fraction of B's.
    low = [
        {**r, "top1": str(0.8 * COLLAPSE_FRACTION - 0.01)} if r["run"] == "a" else r for r in rows
    ]
    assert decide(_claim("collapses"), low)["verdict"] == "reproduced"
    assert decide(_claim("collapses"), rows)["verdict"] == "not reproduced"


def test_missing_runs_leave_a_claim_undecided_and_unknown_rules_are_refused(tmp_path):
    rows = _rows(tmp_path, "a", [0.8], [[1, 0]])
    verdict = decide(_claim("matches"), rows)
    assert verdict["verdict"] == "undecided" and "b is not in the table" in verdict["why"]
    with pytest.raises(ClaimError, match="unknown rule"):
        _claim("wins")


def test_verdicts_on_fewer_seeds_than_the_rule_needs_are_provisional(tmp_path):
    same = [[1, 0] * 20] * MIN_SEEDS
    rows = _rows(tmp_path / "m", "a", [0.80, 0.82, 0.81], same)
    rows += _rows(tmp_path / "m", "b", [0.82, 0.83, 0.80], same)
    final = decide(_claim("matches"), rows)
    assert (final["verdict"], final["seeds"], final["provisional"]) == ("reproduced", 3, "no")
    one_seed = [r for r in rows if r["seed"] == "0"]
    early = decide(_claim("matches"), one_seed)
    assert (early["verdict"], early["seeds"], early["provisional"]) == ("reproduced", 1, "yes")
    # Seeds count only where both runs have them: B's third seed is missing.
    assert decide(_claim("collapses"), rows[:-1])["provisional"] == "yes"
    assert decide(_claim("matches"), rows[:3])["provisional"] == ""  # undecided
    assert set(final) == set(VERDICT_COLUMNS)
    text = claims_markdown([final, early])
    assert f"reproduced, provisional: 1 of {MIN_SEEDS} seeds" in text
    assert text.count("provisional") == 1


def test_a_claim_checked_once_is_final_on_one_seed(tmp_path):
    rows = _rows(tmp_path, "a", [0.80], [[1, 0] * 20]) + _rows(tmp_path, "b", [0.81], [[1, 0] * 20])
    once = Claim("hand-made", "table.csv", "a", "b", "not_worse", ONCE)
    verdict = decide(once, rows)
    assert (verdict["verdict"], verdict["seeds"], verdict["seeds_needed"]) == ("reproduced", 1, 1)
    assert verdict["provisional"] == "no"
    assert "provisional" not in claims_markdown([verdict])
    twice = decide(Claim("hand-made", "table.csv", "a", "b", "not_worse", 2), rows)
    assert twice["provisional"] == "yes"
    assert "provisional: 1 of 2 seeds" in claims_markdown([twice])
    # The image-size check is the only one the issue asks for once.
    assert {c.seeds_needed for c in CLAIMS if c.table == SIZE} == {ONCE}
    assert {c.seeds_needed for c in CLAIMS if c.table != SIZE} == {MIN_SEEDS}
    with pytest.raises(ClaimError, match="at least one seed"):
        Claim("hand-made", "table.csv", "a", "b", "matches", 0)


def _write(path, rows):
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return path


def test_a_claim_is_read_from_the_table_given_in_place_of_its_own(tmp_path):
    rows = _rows(tmp_path / "m", "a", [0.2], [[1, 0]]) + _rows(tmp_path / "m", "b", [0.8], [[1, 1]])
    subset = _write(tmp_path / "subset.csv", rows)
    claim = Claim("hand-made", tmp_path / "whole.csv", "a", "b", "collapses")
    (own,) = claims_table([claim], runs=tmp_path)
    assert own["verdict"] == "undecided" and own["table"] == str(tmp_path / "whole.csv")
    (read,) = claims_table([claim], runs=tmp_path, tables={tmp_path / "whole.csv": subset})
    assert (read["verdict"], read["table"]) == ("reproduced", str(subset))


def test_several_tables_are_read_as_one_and_a_seed_in_two_is_refused(tmp_path):
    # Seeds 0 and 1 of both runs in one table, seed 2 of A alone in another: the claim
    # rests on the seeds both runs have, whichever table holds them.
    wins = [[1, 0] * 20] * 3
    a = _rows(tmp_path, "a", [0.80, 0.81, 0.82], wins)
    b = _rows(tmp_path, "b", [0.81, 0.80, 0.83], wins)
    early = _write(tmp_path / "early.csv", a[:2] + b[:2])
    late = _write(tmp_path / "late.csv", a[2:])
    claim = _claim("matches")
    whole = {Path(claim.table): (early, late)}
    (two,) = claims_table([claim], runs=tmp_path, tables=whole)
    assert (two["seeds"], two["provisional"]) == (2, "yes")
    assert two["table"] == f"{early} + {late}"
    assert two == {**decide(claim, a + b[:2], runs=tmp_path), "table": two["table"]}
    # B's seed 2 as a third table completes the three seeds.
    third = _write(tmp_path / "third.csv", b[2:])
    (three,) = claims_table(
        [claim], runs=tmp_path, tables={Path(claim.table): (early, late, third)}
    )
    assert (three["seeds"], three["provisional"]) == (3, "no")
    again = _write(tmp_path / "again.csv", a[1:2])
    with pytest.raises(ClaimError, match=r"^a seed 1 is in both .*early.csv and .*again.csv$"):
        claims_table([claim], runs=tmp_path, tables={Path(claim.table): (early, again)})


def _record(folder, epochs, best_epoch, cap, patience):
    """A finished run's result.json: trained ``epochs``, best at ``best_epoch``."""
    record = {
        "key": {"epochs": cap, "patience": patience},
        "row": {"epochs": epochs, "best_epoch": best_epoch},
    }
    (folder / "result.json").write_text(json.dumps(record))


def test_verdicts_name_the_runs_that_stopped_at_their_epoch_cap(tmp_path):
    same = [[1, 0] * 20] * 2
    rows = _rows(tmp_path, "a", [0.80, 0.81], same) + _rows(tmp_path, "b", [0.81, 0.80], same)
    folders = {(r["run"], r["seed"]): r["folder"] for r in rows}
    for (run, seed), folder in folders.items():
        # B's seed 1 reached the cap of 50 at its best epoch; every other run ran out of
        # patience (A seed 1 at the cap too, but 10 epochs after its best).
        best = 48 if (run, seed) == ("b", "1") else 40
        _record(tmp_path / folder, 50 if seed == "1" else best + 10, best, 50, 10)
    verdict = decide(_claim("matches"), rows, runs=tmp_path)
    assert verdict["verdict"] == "reproduced" and verdict["capped"] == "B seed 1"
    assert "stopped by the epoch cap: B seed 1)" in claims_markdown([verdict])
    # An undecided claim names no run, though B seed 1 stopped at its cap.
    (tmp_path / folders[("a", "0")] / "sim").rename(tmp_path / "elsewhere")
    undecided = decide(_claim("matches"), rows, runs=tmp_path)
    assert (undecided["verdict"], undecided["capped"]) == ("undecided", "")
    (tmp_path / "elsewhere").rename(tmp_path / folders[("a", "0")] / "sim")
    # Without a patience rule every run stops by the cap; without records, none is named.
    for (_, _), folder in folders.items():
        _record(tmp_path / folder, 3, 3, 3, None)
    assert decide(_claim("matches"), rows)["capped"] == "A seed 0, A seed 1, B seed 0, B seed 1"
    for folder in folders.values():
        (tmp_path / folder / "result.json").unlink()
    assert decide(_claim("matches"), rows)["capped"] == ""


def test_each_claim_names_runs_of_the_grid_that_writes_its_table():
    assert set(SAM_LAYERS) == set(SAM_PLACEMENTS) - {"none"}
    assert set(LOSS_NAMES) == set(LOSSES)
    single = RunSpec("mlgsl", paper.SAM_LABELS)
    grids = {
        LABELS: paper.labels_grid(),
        SAM: paper.sam_grid(),
        # The clutter and size grids name runs after their datasets' folders.
        CLUTTER: [
            replace(single, images=450),
            replace(single, data="data/clutter-500"),
        ],
        SIZE: [
            replace(spec, data=f"data/{data}")
            for data in (SIZE_DATA_128, SIZE_DATA)
            for spec in (single, RunSpec("imgmse", paper.DENSE_LABELS))
        ],
    }
    for claim in CLAIMS:
        names = {spec.name for spec in grids[claim.table]}
        assert {claim.a, claim.b} <= names, claim.name
