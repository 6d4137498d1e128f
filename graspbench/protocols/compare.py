"""``graspbench report`` and ``graspbench compare``: runs side by side, paired unit by unit.

Two runs of one protocol and seed saw the very same scenes (every unit is rebuilt from its
seed), so they are compared paired, unit by unit:

- isolated: each trial is a pair of outcomes; McNemar's exact test on the trials only one
  run won, and the difference in success rate (B - A) with Bonett and Price's interval;
- clutter-type: each round is a pair of removal counts; the mean per-round difference in
  objects removed (B - A) with its Student-t interval, and Wilcoxon's signed-rank test.

The verdict is one line: A better, B better, or no significant difference at 5 %.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from graspbench.determinism import describe_difference
from graspbench.errors import GraspbenchError
from graspbench.protocols.metrics import (
    mcnemar_exact,
    mean_interval,
    paired_difference_interval,
    ratio_interval,
    signed_rank_p,
)
from graspbench.protocols.tables import (
    CONFIG,
    TRIALS,
    failure_causes,
    grid_markdown,
    grid_tally,
    plural,
    read_trials,
    summarise,
)
from graspbench.sim.world import SOLVER_RESIDUAL_M_S

TIMING_SUFFIXES = ("_ms", "_s")
"""Columns ending so hold timings, the only values two runs of one seed may differ in."""
ALPHA = 0.05
"""Significance level of the paired tests."""
PLATFORM = "platform"
"""The key of a run's platform fingerprint in ``config.json``."""
ORACLE = "oracle"
"""The privileged planner whose runs the others' shares are taken of."""


class ReportError(GraspbenchError, ValueError):
    """A folder that holds no run, or two runs that cannot be paired."""


@dataclass(frozen=True)
class PairedComparison:
    """Run B against run A over the units both finished.

    Attributes:
        kind: ``isolated`` or ``clutter``.
        units: Units paired.
        a_score: A's successes (isolated) or objects removed (clutter) over those units.
        b_score: The same for B.
        total: Trials (isolated) or objects placed (clutter) over those units.
        only_a: Isolated: trials only A won; clutter: rounds where A removed more.
        only_b: Isolated: trials only B won; clutter: rounds where B removed more.
        difference: B - A: success-rate difference (isolated) or mean objects removed per
            round (clutter).
        low: Lower end of the difference's 95 % interval.
        high: Upper end.
        p_value: McNemar's exact (isolated) or the signed-rank test's (clutter), two-sided.
        physics: The physics settings in which the runs differ, e.g.
            ``solver_residual 1e-07 vs 1e-05`` (empty: none); the units are the same.
    """

    kind: str
    units: int
    a_score: int
    b_score: int
    total: int
    only_a: int
    only_b: int
    difference: float
    low: float
    high: float
    p_value: float
    physics: str = ""

    @property
    def verdict(self) -> str:
        """``A``, ``B`` or ``none``: which run is significantly better at ALPHA."""
        if self.p_value >= ALPHA or self.difference == 0:
            return "none"
        return "B" if self.difference > 0 else "A"

    def describe(self, a: str = "A", b: str = "B") -> list[str]:
        """The comparison in a few lines, the last one the verdict."""
        if self.kind == "isolated":
            head = (
                f"paired over {plural(self.units, 'trial')}: {a} {self.a_score}/{self.total}, "
                f"{b} {self.b_score}/{self.total}; only {a} won {self.only_a}, only {b} won "
                f"{self.only_b}"
            )
            effect = (
                f"success rate {b} - {a}: {100 * self.difference:+.1f} points "
                f"[{100 * self.low:+.1f}, {100 * self.high:+.1f}] (95 %), "
                f"McNemar exact p = {self.p_value:.3g}"
            )
        else:
            head = (
                f"paired over {plural(self.units, 'round')}: {a} removed "
                f"{self.a_score}/{self.total}, {b} {self.b_score}/{self.total}; "
                f"{a} removed more in {plural(self.only_a, 'round')}, {b} in {self.only_b}"
            )
            interval = (
                f"[{self.low:+.2f}, {self.high:+.2f}] (95 %)"
                if not math.isnan(self.low)
                else "(no interval from one round)"
            )
            effect = (
                f"objects removed per round {b} - {a}: {self.difference:+.2f} {interval}, "
                f"signed-rank p = {self.p_value:.3g}"
            )
        winner = {"A": a, "B": b}.get(self.verdict)
        verdict = (
            f"verdict: {winner} is better (p < {ALPHA:g})"
            if winner
            else f"verdict: no significant difference at {100 * ALPHA:g} %"
        )
        physics = [f"physics differs ({a} vs {b}): {self.physics}"] if self.physics else []
        return [*physics, head, effect, verdict]


def load_summary(folder: Path) -> dict:
    """A run's summary, recomputed from its ``trials.csv``."""
    if not (folder / TRIALS).is_file():
        raise ReportError(f"{folder}: no {TRIALS} here (not a graspbench run folder)")
    return summarise(read_trials(folder))


def grid_of(folder: Path, row_key: str, column_key: str) -> dict:
    """A run's or a ceiling's successes per cell of two manifest columns of its object set.

    A run folder counts its trials' successes; a ``graspbench ceiling`` folder counts the
    trials some candidate won.

    Returns:
        ``tables.grid_tally``'s (row, column) -> (successes, attempts).

    Raises:
        ReportError: If the folder holds neither, its object set has no manifest, or no
            object has both columns.
    """
    from graspbench.protocols.ceiling import PER_TRIAL
    from graspbench.sim.objectsets import MANIFEST, SHIPPED_SETS, manifest_extras, objects_root

    if (folder / TRIALS).is_file():
        rows = read_trials(folder)
    elif (folder / PER_TRIAL).is_file():
        with open(folder / PER_TRIAL, newline="") as handle:
            rows = [
                {"object": r["object"], "success": r["solvable"]} for r in csv.DictReader(handle)
            ]
    else:
        rows = []
    objects = str((_config_of(folder).get("protocol") or {}).get("objects", ""))
    manifest = (objects_root() / objects if objects in SHIPPED_SETS else Path(objects)) / MANIFEST
    if not rows or not objects or not manifest.is_file():
        raise ReportError(f"{folder}: no run or ceiling with an object set that has a {MANIFEST}")
    try:
        return grid_tally(rows, manifest_extras(manifest), row_key, column_key)
    except ValueError as exc:
        raise ReportError(f"{folder}: {exc} in {manifest}") from None


def grid_report(folder: Path, row_key: str, column_key: str) -> str:
    """:func:`grid_of` as markdown, under a line naming the folder.

    Raises:
        ReportError: As :func:`grid_of`.
    """
    table = grid_markdown(grid_of(folder, row_key, column_key), row_key, column_key)
    return f"\n{folder}: successes/attempts by {row_key} x {column_key}\n\n{table}"


def _config_of(folder: Path) -> dict:
    config = folder / CONFIG
    return json.loads(config.read_text()) if config.is_file() else {}


def _unit_rows(rows: list[dict]) -> dict[int, list[dict]]:
    """Rows grouped by unit, finished units only (a unit's last row carries ``end``)."""
    units: dict[int, list[dict]] = {}
    for row in rows:
        units.setdefault(int(row["round"]), []).append(row)
    return {index: mine for index, mine in units.items() if mine[-1]["end"]}


PHYSICS_FIELDS = {"solver_residual": SOLVER_RESIDUAL_M_S}
"""Protocol fields that set the simulation, not the units, with the value a run's config
implies when it lacks them: runs that differ only in these pair, to measure the setting."""


def _units_of(protocol: dict | None) -> dict | None:
    """A config's protocol without its physics settings: what defines the units."""
    if protocol is None:
        return None
    return {k: v for k, v in protocol.items() if k not in PHYSICS_FIELDS}


def _physics_difference(a: dict | None, b: dict | None) -> str:
    changed = [
        f"{name} {(a or {}).get(name, default):g} vs {(b or {}).get(name, default):g}"
        for name, default in PHYSICS_FIELDS.items()
        if (a or {}).get(name, default) != (b or {}).get(name, default)
    ]
    return ", ".join(changed)


def _paired_units(a: Path, b: Path) -> tuple[list[int], dict, dict, bool, str]:
    """The finished units two runs share: indices, rows of each, clutter-type, physics."""
    load_summary(a), load_summary(b)
    protocol_a, protocol_b = _config_of(a).get("protocol"), _config_of(b).get("protocol")
    physics = _physics_difference(protocol_a, protocol_b)
    if _units_of(protocol_a) != _units_of(protocol_b):

        def name(p: dict | None) -> str:
            return f"'{p['name']}' (seed {p['seed']})" if p else "an unknown protocol"

        raise ReportError(
            f"{a} ran {name(protocol_a)} and {b} ran {name(protocol_b)} (see their "
            f"config.json): only runs of one protocol and seed can be paired"
        )
    units_a, units_b = _unit_rows(read_trials(a)), _unit_rows(read_trials(b))
    common = sorted(set(units_a) & set(units_b))
    if not common:
        raise ReportError(f"{a} and {b} share no finished trial or round")
    for index in common:
        if units_a[index][0]["seed"] != units_b[index][0]["seed"]:
            raise ReportError(f"unit {index} has another seed in {a} than in {b}")
    clutter = units_a[common[0]][-1]["end"] in ("cleared", "failure_limit")
    return common, units_a, units_b, clutter, physics


def _score(rows: list[dict]) -> int:
    """A unit's score: objects removed in a round, 1 for a won trial (its successes)."""
    return sum(int(r["success"]) for r in rows)


def paired_comparison(a: Path, b: Path) -> PairedComparison:
    """Compare run ``b`` with run ``a`` unit by unit.

    Raises:
        ReportError: If a folder holds no run, the runs used different protocols or seeds,
            or they share no finished unit.
    """
    return pooled_comparison([(a, b)])


def pooled_comparison(pairs: list[tuple[Path, Path]]) -> PairedComparison:
    """Compare B with A over the units of several pairs of runs, pooled.

    Each pair is two runs of one protocol and seed (for example one training seed's A and B
    checkpoints); their shared units are paired as in :func:`paired_comparison`, and the
    pairs' units are pooled into one test, so several seeds decide one comparison.

    Raises:
        ReportError: As :func:`paired_comparison`, for any pair; for pairs of both kinds;
            or for a run that appears in two pairs on the same side, whose units would
            count twice (pooled units must be independent).
    """
    if not pairs:
        raise ReportError("no pair of runs to compare")
    for side, runs in (("A", [a for a, _ in pairs]), ("B", [b for _, b in pairs])):
        seen = Counter(Path(run).resolve() for run in runs)
        repeated = next((run for run in runs if seen[Path(run).resolve()] > 1), None)
        if repeated is not None:
            raise ReportError(
                f"{repeated} is run {side} of two pairs; pooled pairs need distinct runs"
            )
    scores_a: list[int] = []
    scores_b: list[int] = []
    placed = 0
    kinds = set()
    differences: list[str] = []
    for a, b in pairs:
        common, units_a, units_b, clutter, physics = _paired_units(a, b)
        if physics and physics not in differences:
            differences.append(physics)
        kinds.add(clutter)
        scores_a += [_score(units_a[i]) for i in common]
        scores_b += [_score(units_b[i]) for i in common]
        placed += sum(int(units_a[i][0]["scene_objects"]) for i in common)
    if len(kinds) > 1:
        raise ReportError("cannot pool isolated and clutter-type runs")
    return _compared(scores_a, scores_b, kinds.pop(), placed, "; ".join(differences))


def _compared(
    won_a: list[int], won_b: list[int], clutter: bool, placed: int, physics: str
) -> PairedComparison:
    """The paired test of per-unit scores (successes of a trial, removals of a round)."""
    if clutter:
        differences = [float(y - x) for x, y in zip(won_a, won_b, strict=True)]
        mean, low, high = mean_interval(differences)
        return PairedComparison(
            kind="clutter",
            units=len(won_a),
            a_score=sum(won_a),
            b_score=sum(won_b),
            total=placed,
            only_a=sum(d < 0 for d in differences),
            only_b=sum(d > 0 for d in differences),
            difference=mean,
            low=low,
            high=high,
            p_value=signed_rank_p(differences),
            physics=physics,
        )
    cells = Counter(zip(won_a, won_b, strict=True))
    only_a, only_b = cells[(1, 0)], cells[(0, 1)]
    low, high = paired_difference_interval(only_a, only_b, len(won_a))
    return PairedComparison(
        kind="isolated",
        units=len(won_a),
        a_score=sum(won_a),
        b_score=sum(won_b),
        total=len(won_a),
        only_a=only_a,
        only_b=only_b,
        difference=(only_b - only_a) / len(won_a),
        low=low,
        high=high,
        p_value=mcnemar_exact(only_a, only_b),
        physics=physics,
    )


@dataclass(frozen=True)
class OracleShare:
    """What a planner wins of what the oracle wins, on the same units.

    Attributes:
        units: Trials or rounds both runs finished.
        planner_score: The planner's successes (isolated) or objects removed (clutter).
        oracle_score: The oracle's, over the same units.
        share: ``planner_score / oracle_score``.
        low: Lower end of its 95 % paired-bootstrap interval.
        high: Upper end.
    """

    units: int
    planner_score: int
    oracle_score: int
    share: float
    low: float
    high: float

    def describe(self) -> str:
        """``61.0 % [57.4, 64.6] (329/539)``."""
        if math.isnan(self.share):
            return f"- (the oracle won nothing in {plural(self.units, 'unit')})"
        return (
            f"{100 * self.share:.1f} % [{100 * self.low:.1f}, {100 * self.high:.1f}] "
            f"({self.planner_score}/{self.oracle_score})"
        )


def oracle_share(oracle: Path, run: Path) -> OracleShare:
    """The share of the oracle's successes or removals that ``run`` achieves, paired.

    Raises:
        ReportError: As :func:`paired_comparison`.
    """
    common, units_o, units_r, _, _ = _paired_units(oracle, run)
    mine = [float(_score(units_r[i])) for i in common]
    best = [float(_score(units_o[i])) for i in common]
    share, low, high = ratio_interval(mine, best)
    return OracleShare(len(common), int(sum(mine)), int(sum(best)), share, low, high)


def same_units(a: Path, b: Path) -> bool:
    """Whether two run folders ran the same protocol and seed (so they pair)."""
    return _units_of(_config_of(a).get("protocol")) == _units_of(_config_of(b).get("protocol"))


def is_oracle_run(folder: Path) -> bool:
    """Whether the run's planner is the privileged oracle."""
    return _config_of(folder).get("planner") == ORACLE


def markdown_report(folders: list[Path]) -> str:
    """A markdown table with one row per run; later runs are paired with the first.

    Failures are broken down as in ``tables.failure_causes``: collided before closing, and
    repeats of the previous failed attempt of the round.
    """
    oracles = [folder for folder in folders if is_oracle_run(folder)]
    share_head = " share of the oracle (95 % CI) |" if oracles else ""
    lines = [
        "| run | planner | protocol | objects | attempts | success rate (95 % CI) "
        "| removal rate | CTPG median ms | collision-free | failures | collided before "
        f"closing | repeated a failed grasp | paired with the first run |{share_head}",
        "| --- " * (13 + bool(oracles)) + "|",
    ]
    for position, folder in enumerate(folders):
        s = load_summary(folder)
        f = failure_causes(read_trials(folder))
        removal = f"{100 * s['removal_rate']:.1f} %" if s["removal_rate"] != "" else "-"
        paired = "-" if position == 0 else _paired_cell(folders[0], folder)
        lines.append(
            f"| {folder} | {s['planner']} | {s['protocol']} | {s['objects']} | {s['attempts']} "
            f"| {100 * s['success_rate']:.1f} % ({100 * s['ci_low']:.1f}-"
            f"{100 * s['ci_high']:.1f}) | {removal} | {s['ctpg_ms_median']:.2f} "
            f"| {100 * s['collision_free_ratio']:.1f} % | {f['failures']} | {f['collision']} "
            f"| {f['repeated']} | {paired} |"
            + (f" {_share_cell(oracles, folder)} |" if oracles else "")
        )
    return "\n".join(lines) + "\n"


def _share_cell(oracles: list[Path], folder: Path) -> str:
    """The run's share of the first oracle run it pairs with (the oracle's own: '-')."""
    if folder in oracles:
        return "-"
    for oracle in oracles:
        try:
            return oracle_share(oracle, folder).describe()
        except ReportError:
            continue
    return "no oracle run of this protocol"


def _paired_cell(first: Path, folder: Path) -> str:
    try:
        c = paired_comparison(first, folder)
    except ReportError:
        return "not pairable (another protocol or seed)"
    if c.kind == "isolated":
        effect = f"{100 * c.difference:+.1f} pts [{100 * c.low:+.1f}, {100 * c.high:+.1f}]"
    elif math.isnan(c.low):
        effect = f"{c.difference:+.2f} obj/round"
    else:
        effect = f"{c.difference:+.2f} obj/round [{c.low:+.2f}, {c.high:+.2f}]"
    return f"{effect}, p = {c.p_value:.3g}"


def _timing_free(folder: Path) -> list[dict]:
    return [
        {k: v for k, v in row.items() if not k.endswith(TIMING_SUFFIXES)}
        for row in read_trials(folder)
    ]


def first_difference(baseline: Path, new: Path) -> int | None:
    """The first ``trials.csv`` line (header = 1) where the runs differ outside timings."""
    pairs = itertools.zip_longest(_timing_free(baseline), _timing_free(new))
    return next((i for i, (a, b) in enumerate(pairs, start=2) if a != b), None)


def compare_runs(
    baseline: Path,
    new: Path,
    exact: bool = False,
    pairs: Sequence[tuple[Path, Path]] = (),
) -> tuple[bool, list[str]]:
    """Whether ``new`` regressed against ``baseline``, with the lines that say why.

    The rule: the paired comparison (see :func:`paired_comparison`) finds ``baseline``
    significantly better at 5 %. With ``pairs`` (more runs of A and B, e.g. other training
    seeds, each pair on one protocol and seed), every pair's units are pooled into that one
    test (:func:`pooled_comparison`). With ``exact``, any difference in ``trials.csv``
    outside its timing columns is a regression too, if both runs come from the same platform
    (identical fingerprints in ``config.json``); between platforms a difference is reported
    and the paired test alone decides, since some numerics may not be pinned there.

    Raises:
        ReportError: If a folder holds no run, the runs cannot be paired, or ``exact`` is
            asked of pooled pairs.
    """
    if pairs and exact:
        raise ReportError("--exact compares two runs, not pooled pairs")
    everything = [(Path(baseline), Path(new)), *((Path(a), Path(b)) for a, b in pairs)]
    comparison = pooled_comparison(everything)
    regressed = comparison.verdict == "A"
    if pairs:
        lines = [
            f"pooled over {len(everything)} pairs: A = {', '.join(str(a) for a, _ in everything)}; "
            f"B = {', '.join(str(b) for _, b in everything)}",
            *comparison.describe("A", "B"),
        ]
    else:
        lines = comparison.describe(str(baseline), str(new))
    lines[-1] += " -> REGRESSION" if regressed else " -> ok"
    if exact:
        mismatch = first_difference(baseline, new)
        platform_a = _config_of(baseline).get(PLATFORM)
        platform_b = _config_of(new).get(PLATFORM)
        same_platform = platform_a is not None and platform_a == platform_b
        if mismatch is None:
            lines.append("trials.csv: identical to the baseline outside timing columns")
        elif same_platform:
            regressed = True
            lines.append(
                f"trials.csv: DIFFERS from the baseline from line {mismatch} (timing aside), "
                "on the same platform -> REGRESSION"
            )
        else:
            why = (
                "the baseline records no platform"
                if platform_a is None or platform_b is None
                else f"platforms differ: {describe_difference(platform_a, platform_b)}"
            )
            lines.append(
                f"trials.csv: differs from the baseline from line {mismatch}, but {why}; "
                "not an exact regression, the paired test decides"
            )
    return regressed, lines
