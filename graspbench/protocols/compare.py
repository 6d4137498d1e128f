"""``graspbench report`` and ``graspbench compare``.

Run tables side by side, and the regression rule of the CI run.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

from graspbench.protocols.metrics import significantly_lower
from graspbench.protocols.tables import CONFIG, TRIALS, failure_causes, read_trials, summarise

TIMING_SUFFIXES = ("_ms", "_s")
"""Columns ending so hold timings, the only values two runs of one seed may differ in."""


class ReportError(ValueError):
    """A folder that holds no run."""


def load_summary(folder: Path) -> dict:
    """A run's summary, recomputed from its ``trials.csv``."""
    if not (folder / TRIALS).is_file():
        raise ReportError(f"{folder}: no {TRIALS} here (not a graspbench run folder)")
    return summarise(read_trials(folder))


def markdown_report(folders: list[Path]) -> str:
    """A markdown table with one row per run (failures: see ``tables.failure_causes``)."""
    lines = [
        "| run | planner | protocol | objects | attempts | success rate (95 % CI) "
        "| removal rate | CTPG median ms | collision-free | failures: collided, repeated |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for folder in folders:
        s = load_summary(folder)
        f = failure_causes(read_trials(folder))
        removal = f"{s['removal_rate']:.3f}" if s["removal_rate"] != "" else "-"
        lines.append(
            f"| {folder} | {s['planner']} | {s['protocol']} | {s['objects']} | {s['attempts']} "
            f"| {s['success_rate']:.3f} ({s['ci_low']:.3f}-{s['ci_high']:.3f}) | {removal} "
            f"| {s['ctpg_ms_median']:.2f} | {s['collision_free_ratio']:.3f} "
            f"| {f['failures']}: {f['collision']}, {f['repeated']} |"
        )
    return "\n".join(lines) + "\n"


def _protocol_of(folder: Path) -> dict | None:
    config = folder / CONFIG
    return json.loads(config.read_text()).get("protocol") if config.is_file() else None


def _timing_free(folder: Path) -> list[dict]:
    return [
        {k: v for k, v in row.items() if not k.endswith(TIMING_SUFFIXES)}
        for row in read_trials(folder)
    ]


def compare_runs(baseline: Path, new: Path, exact: bool = False) -> tuple[bool, list[str]]:
    """Whether ``new`` regressed against ``baseline``, with one line per test.

    The rule: a one-sided two-proportion z-test at the 5 % level, on the success rate
    (successes / attempts) and, for clutter-type runs, on the removal rate
    (objects removed / objects placed, counting objects as independent trials). Either
    significantly lower is a regression. With ``exact``, any difference in ``trials.csv``
    outside its timing columns is one too: the check for a deterministic re-run.

    Raises:
        ReportError: If a folder holds no run, or the runs used different protocols
            (planners may differ).
    """
    base, newer = load_summary(baseline), load_summary(new)
    if _protocol_of(baseline) != _protocol_of(new):
        raise ReportError(
            f"{baseline} and {new} ran different protocols (see their config.json); "
            "only runs of one protocol can be compared"
        )
    tests = [("success rate", "successes", "attempts")]
    if base["removal_rate"] != "" and newer["removal_rate"] != "":
        tests.append(("removal rate", "objects_removed", "objects_placed"))
    regressed, lines = False, []
    for label, hits, total in tests:
        lower, z = significantly_lower(base[hits], base[total], newer[hits], newer[total])
        regressed |= lower
        lines.append(
            f"{label}: baseline {base[hits]}/{base[total]}, new {newer[hits]}/{newer[total]}, "
            f"z = {z:.2f} -> {'REGRESSION' if lower else 'ok'} (one-sided test at 5 %)"
        )
    if exact:
        mismatch = next(
            (
                i
                for i, (a, b) in enumerate(
                    itertools.zip_longest(_timing_free(baseline), _timing_free(new)), start=2
                )
                if a != b
            ),
            None,
        )
        regressed |= mismatch is not None
        lines.append(
            "trials.csv: identical to the baseline outside timing columns"
            if mismatch is None
            else f"trials.csv: DIFFERS from the baseline from line {mismatch} (timing aside)"
        )
    return regressed, lines
