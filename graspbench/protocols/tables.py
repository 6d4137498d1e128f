"""Summary tables from ``trials.csv``: success and removal rates, CTPG, collision-free ratio."""

from __future__ import annotations

import csv
import statistics
from pathlib import Path

import numpy as np

from graspbench.outputs import replaced_on_success
from graspbench.protocols.metrics import wilson_interval

TRIALS = "trials.csv"
CONFIG = "config.json"
SUMMARY = "summary.csv"
PER_OBJECT = "per_object.csv"
CAUSES_FILE = "causes.csv"
"""Why each lost trial was lost (``report --causes``): derived from the run's trials, so
replacing the run deletes it."""
SUMMARY_COLUMNS = (
    "protocol",
    "objects",
    "planner",
    "attempts",
    "successes",
    "success_rate",
    "ci_low",
    "ci_high",
    "rounds",
    "objects_placed",
    "objects_removed",
    "removal_rate",
    "ctpg_ms_median",
    "ctpg_ms_p95",
    "collision_free_ratio",
)
"""``summary.csv`` columns; rates are fractions, ``ci_*`` the Wilson 95 % interval of the
success rate, CTPG (planning time per grasp, around the planner call only) in
milliseconds. Removal figures, for clutter-type protocols only: ``objects_placed`` counts
the objects present once each round's scene has settled (objects that rolled out of the
workspace while it was built are not counted), ``removal_rate`` is the share of those
grasped and removed."""
PER_OBJECT_COLUMNS = ("object", "attempts", "successes", "success_rate", "ci_low", "ci_high")
P95 = 95
"""Percentile of the CTPG tail figure."""
REPEAT_RADIUS_PX = 5.0
"""A failed attempt whose grasp centre lies within this many pixels of the previous
attempt of its round, which failed too, repeats that attempt."""


def plural(count: int, word: str) -> str:
    """``1 round``, ``2 rounds``."""
    return f"{count} {word}" + ("" if count == 1 else "s")


def read_trials(folder: Path) -> list[dict]:
    """The rows of a run's ``trials.csv``."""
    with open(folder / TRIALS, newline="") as handle:
        return list(csv.DictReader(handle))


def summarise(rows: list[dict]) -> dict:
    """The ``summary.csv`` row of a run."""
    attempts = len(rows)
    successes = sum(int(r["success"]) for r in rows)
    low, high = wilson_interval(successes, attempts)
    first_rows = {r["round"]: r for r in reversed(rows)}  # the first row of each unit
    clutter = any(r["end"] in ("cleared", "failure_limit") for r in rows)
    placed = sum(int(r["scene_objects"]) for r in first_rows.values()) if clutter else 0
    plan_ms = [float(r["plan_ms"]) for r in rows]
    head = rows[0] if rows else {"protocol": "", "objects": "", "planner": ""}
    return {
        "protocol": head["protocol"],
        "objects": head["objects"],
        "planner": head["planner"],
        "attempts": attempts,
        "successes": successes,
        "success_rate": successes / attempts if attempts else 0.0,
        "ci_low": low,
        "ci_high": high,
        "rounds": len(first_rows),
        "objects_placed": placed if clutter else "",
        "objects_removed": successes if clutter else "",
        "removal_rate": successes / placed if clutter and placed else "",
        "ctpg_ms_median": statistics.median(plan_ms) if plan_ms else 0.0,
        "ctpg_ms_p95": float(np.percentile(plan_ms, P95)) if plan_ms else 0.0,
        "collision_free_ratio": (
            1 - sum(int(r["collision"]) for r in rows) / attempts if attempts else 0.0
        ),
    }


def failure_causes(rows: list[dict]) -> dict[str, int]:
    """Failed attempts, those that collided and those that repeated a failure.

    Returns:
        ``failures``; ``collision``: failures that touched the table or a non-target object
        before closing; ``repeated``: failures within :data:`REPEAT_RADIUS_PX` (image
        pixels) of the previous attempt of the same round, itself a failure. A planner
        that always takes the best grasp of an unchanged scene aims at the same place
        again, and in a clutter round each such attempt counts towards its failure limit.
    """
    failures = collision = repeated = 0
    previous: dict | None = None
    for row in rows:
        if not int(row["success"]):
            failures += 1
            collision += int(row["collision"])
            repeated += int(repeats_previous(row, previous))
        previous = row
    return {"failures": failures, "collision": collision, "repeated": repeated}


def repeats_previous(row: dict, previous: dict | None) -> bool:
    """True for a failure within REPEAT_RADIUS_PX of the round's previous, failed attempt.

    Args:
        row: An attempt's ``trials.csv`` row.
        previous: The row before it in the run (None for the first).
    """
    if int(row["success"]) or previous is None or previous["round"] != row["round"]:
        return False
    if int(previous["success"]):
        return False
    shift = np.hypot(float(row["u"]) - float(previous["u"]), float(row["v"]) - float(previous["v"]))
    return bool(shift <= REPEAT_RADIUS_PX)


def per_object(rows: list[dict]) -> list[dict]:
    """Success per object.

    Isolated: the placed object. Clutter: the object grasped, else the one aimed at
    (under the grasp centre), else ``(table)``.
    """
    table = []
    for name in sorted({r["object"] for r in rows}):
        mine = [r for r in rows if r["object"] == name]
        successes = sum(int(r["success"]) for r in mine)
        low, high = wilson_interval(successes, len(mine))
        table.append(
            {
                "object": name or "(table)",
                "attempts": len(mine),
                "successes": successes,
                "success_rate": successes / len(mine),
                "ci_low": low,
                "ci_high": high,
            }
        )
    return table


def grid_tally(
    rows: list[dict], cells: dict[str, dict[str, str]], row_key: str, column_key: str
) -> dict[tuple[str, str], tuple[int, int]]:
    """Successes and attempts per cell of a two-way object grid (EGAD's difficulty x complexity).

    Args:
        rows: Rows with ``object`` and ``success`` (0/1): a run's ``trials.csv``, or a
            ceiling's trials with ``solvable`` as the success.
        cells: Per object name, its manifest's extra columns (``manifest_extras``).
        row_key: The column that names a grid row (``difficulty``).
        column_key: The column that names a grid column (``complexity``).

    Returns:
        (row, column) -> (successes, attempts), with the margins under ``all``.

    Raises:
        ValueError: If no row's object has both columns.
    """
    tally: dict[tuple[str, str], tuple[int, int]] = {}
    for row in rows:
        cell = cells.get(row["object"], {})
        if row_key in cell and column_key in cell:
            for key in (
                (cell[row_key], cell[column_key]),
                (cell[row_key], "all"),
                ("all", cell[column_key]),
                ("all", "all"),
            ):
                won, tried = tally.get(key, (0, 0))
                tally[key] = (won + int(row["success"]), tried + 1)
    if not tally:
        raise ValueError(f"no trial's object has both '{row_key}' and '{column_key}'")
    return tally


def grid_axes(tally: dict[tuple[str, str], tuple[int, int]]) -> tuple[list[str], list[str]]:
    """The sorted row and column names of a :func:`grid_tally`, each ending in ``all``."""
    rows = sorted({r for r, _ in tally} - {"all"}) + ["all"]
    columns = sorted({c for _, c in tally} - {"all"}) + ["all"]
    return rows, columns


def grid_table(
    rows: list[dict], cells: dict[str, dict[str, str]], row_key: str, column_key: str
) -> str:
    """:func:`grid_tally` as markdown: each cell ``successes/attempts``, margins pooled."""
    return grid_markdown(grid_tally(rows, cells, row_key, column_key), row_key, column_key)


def grid_markdown(
    tally: dict[tuple[str, str], tuple[int, int]], row_key: str, column_key: str
) -> str:
    """A :func:`grid_tally` as a markdown table (``-`` for an empty cell)."""
    grid_rows, grid_columns = grid_axes(tally)

    def text(key: tuple[str, str]) -> str:
        won, tried = tally.get(key, (0, 0))
        return f"{won}/{tried}" if tried else "-"

    lines = [
        f"| {row_key} \\ {column_key} | " + " | ".join(grid_columns) + " |",
        "| --- |" + " --- |" * len(grid_columns),
    ]
    for r in grid_rows:
        lines.append(f"| {r} | " + " | ".join(text((r, c)) for c in grid_columns) + " |")
    return "\n".join(lines) + "\n"


def _write(path: Path, columns, rows) -> None:
    with replaced_on_success(path) as partial, open(partial, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: f"{v:.4f}" if isinstance(v, float) else v for k, v in row.items()})


def write_tables(folder: Path) -> Path:
    """Write ``summary.csv`` and ``per_object.csv`` from ``trials.csv``; the summary path."""
    rows = read_trials(folder)
    _write(folder / SUMMARY, SUMMARY_COLUMNS, [summarise(rows)])
    _write(folder / PER_OBJECT, PER_OBJECT_COLUMNS, per_object(rows))
    return folder / SUMMARY


def format_summary(summary: dict, protocol: dict | None = None) -> str:
    """A run's summary as an aligned text table, rates in percent with 95 % intervals.

    Args:
        summary: A :func:`summarise` row.
        protocol: The run's protocol (``config.json``), for the heading and the stopping
            rule of clutter-type runs.
    """
    s = summary
    clutter = s["removal_rate"] != ""
    heading = f"{s['protocol']} / {s['planner']} on {s['objects']}"
    if protocol:
        if clutter:
            heading += (
                f": {plural(s['rounds'], 'round')} of "
                f"{protocol['scene']} scenes of "
                f"{protocol['num_objects']} objects, seed {protocol['seed']}; a round ends "
                f"when the table is empty or after {protocol['max_consecutive_failures']} "
                "consecutive failures"
            )
        else:
            heading += f": {s['attempts']} isolated trials, seed {protocol['seed']}"
    rows = [
        (
            "grasp success rate (GSR)" if clutter else "success rate",
            f"{100 * s['success_rate']:.1f} %",
            f"[{100 * s['ci_low']:.1f}, {100 * s['ci_high']:.1f}]",
            f"{s['successes']}/{s['attempts']} attempts",
        )
    ]
    if clutter:
        placed, removed = s["objects_placed"], s["objects_removed"]
        low, high = wilson_interval(removed, placed)
        rows.append(
            (
                "declutter rate (DR)",
                f"{100 * s['removal_rate']:.1f} %" if placed else "-",
                f"[{100 * low:.1f}, {100 * high:.1f}]",
                f"{removed}/{placed} objects removed",
            )
        )
    rows.append(("collision-free", f"{100 * s['collision_free_ratio']:.1f} %", "", ""))
    rows.append(
        (
            "CTPG median",
            f"{s['ctpg_ms_median']:.2f} ms",
            f"p95 {s['ctpg_ms_p95']:.2f} ms",
            "planning time per grasp",
        )
    )
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    lines = [heading]
    for label, value, interval, count in rows:
        lines.append(
            f"  {label:<{widths[0]}}  {value:>{widths[1]}}  {interval:<{widths[2]}}  {count}"
        )
    return "\n".join(line.rstrip() for line in lines) + "\n"
