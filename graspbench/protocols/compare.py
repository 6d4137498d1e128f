"""``graspbench report`` and ``graspbench compare``.

Run tables side by side, and the regression rule of the CI run.
"""

from __future__ import annotations

from pathlib import Path

from graspbench.protocols.metrics import significantly_lower
from graspbench.protocols.tables import TRIALS, read_trials, summarise


class ReportError(ValueError):
    """A folder that holds no run."""


def load_summary(folder: Path) -> dict:
    """A run's summary, recomputed from its ``trials.csv``."""
    if not (folder / TRIALS).is_file():
        raise ReportError(f"{folder}: no {TRIALS} here (not a graspbench run folder)")
    return summarise(read_trials(folder))


def markdown_report(folders: list[Path]) -> str:
    """A markdown table with one row per run."""
    lines = [
        "| run | planner | protocol | objects | attempts | success rate (95 % CI) "
        "| removal rate | CTPG median ms | collision-free |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for folder in folders:
        s = load_summary(folder)
        removal = f"{s['removal_rate']:.3f}" if s["removal_rate"] != "" else "-"
        lines.append(
            f"| {folder} | {s['planner']} | {s['protocol']} | {s['objects']} | {s['attempts']} "
            f"| {s['success_rate']:.3f} ({s['ci_low']:.3f}-{s['ci_high']:.3f}) | {removal} "
            f"| {s['ctpg_ms_median']:.2f} | {s['collision_free_ratio']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def compare_runs(baseline: Path, new: Path) -> tuple[bool, list[str]]:
    """Whether ``new`` regressed against ``baseline``, with one line per tested rate.

    The rule: a one-sided two-proportion z-test at the 5 % level, on the success rate
    (successes / attempts) and, for clutter-type runs, on the removal rate
    (objects removed / objects placed). Either significantly lower is a regression.
    """
    base, newer = load_summary(baseline), load_summary(new)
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
    return regressed, lines
