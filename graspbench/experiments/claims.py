"""The paper's claims decided by rules written down before the runs, applied to the tables.

Each :class:`Claim` names two runs of one experiment table (``run`` column) and a rule.
Every seed of both is used: Top-1 as the mean and standard deviation over seeds, and the
simulated outcomes paired unit by unit within each seed and pooled over the seeds
(:func:`graspbench.protocols.compare.pooled_comparison`). The rules:

- ``matches`` (A matches B): the pooled paired difference is not significant at 5 %, and
  the mean Top-1 of A is within MATCH_TOP1 of B's;
- ``not_worse`` (A is not worse than B): A is not significantly worse, paired, at 5 %;
- ``collapses`` (A collapses): A's mean Top-1 is below COLLAPSE_FRACTION of B's;
- ``better`` (A beats B): A is significantly better, paired, at 5 %.

A claim whose runs are missing from the table, or whose runs' simulated tables are not in
the run folders, is ``undecided``, with the reason. A verdict drawn from fewer seeds common
to both runs than its claim needs (MIN_SEEDS, or ONCE for the image-size check, which the
claims issue asks for once) is marked provisional: the rule was applied, but to less
evidence than the claim needs. A verdict whose runs, at some seed, stopped at their
epoch cap rather than by patience names them (``capped``): those runs had not converged
by the design's own rule. No judgement by hand: the table of
verdicts is :func:`decide` applied to the experiment tables.
"""

from __future__ import annotations

import csv
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from graspbench.errors import GraspbenchError
from graspbench.experiments.grid import SIM_FOLDER, folder_stopped_by
from graspbench.learning.config import LEGACY_INIT, STOP_REASONS

MATCH_TOP1 = 0.03
"""Largest difference of mean Top-1 (fraction) for ``matches``."""
COLLAPSE_FRACTION = 0.5
"""``collapses``: A's mean Top-1 is below this share of B's."""
MIN_SEEDS = 3
"""Seeds of both runs a claim's verdict needs by default to be final; fewer make it
provisional."""
ONCE = 1
"""Seeds a claim checked once by design (the image size) needs."""
TABLE_COLUMNS = ("run", "seed", "top1", "sim_protocol")
"""Columns of an experiment table that every rule reads (the protocol finds a run's folder)."""
RULES = ("matches", "not_worse", "collapses", "better")
SUMMARY_METRICS = ("top1", "top5", "physical_top1", "sim_success_rate", "sim_removal_rate")
"""Columns summarised over seeds: mean and sample standard deviation."""
GROUP_COLUMNS = ("run", "init", "sim_protocol", "sim_objects")
"""What one summary row stands for: a run of one initialisation, evaluated on one protocol."""
VERDICT_COLUMNS = (
    "claim",
    "table",
    "a",
    "b",
    "rule",
    "seeds",
    "seeds_needed",
    "a_top1",
    "b_top1",
    "paired",
    "verdict",
    "provisional",
    "capped",
    "why",
)


class ClaimError(GraspbenchError, ValueError):
    """A claim that names an unknown rule, or a table the claims cannot read."""


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and how it is decided.

    Attributes:
        name: The claim in words.
        table: Experiment table (CSV) holding both runs.
        a: ``run`` of the claim's subject.
        b: ``run`` it is compared with.
        rule: One of ``RULES``.
        seeds_needed: Seeds of both runs the verdict needs to be final, not provisional.
    """

    name: str
    table: Path
    a: str
    b: str
    rule: str
    seeds_needed: int = MIN_SEEDS

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise ClaimError(f"unknown rule '{self.rule}': valid are {', '.join(RULES)}")
        if self.seeds_needed < 1:
            raise ClaimError(f"a claim needs at least one seed, not {self.seeds_needed}")


LABELS = Path("results/data_efficiency.csv")
CLUTTER = Path("results/clutter_ablation.csv")
SAM = Path("results/sam.csv")
SAM_LAYERS = {
    "down": "the downsampling layers",
    "up": "the upsampling layers",
    "all": "every layer",
}
"""Each SAM placement the attention claim compares with none, and its words."""
LOSS_NAMES = {
    "mlgsl": "MLGSL",
    "imgmse": "ImgMSE",
    "mlgsl_log": "MLGSL with logarithm",
    "pixmse": "PixMSE",
}
"""Each loss's name in a claim."""
COMPARED_LOSSES = ("mlgsl", "imgmse")
"""The two losses the paper compares in every setting."""
SIZE = Path("results/size.csv")
SIZE_DATA = "size-300"
"""Folder name of ``experiment size``'s 300 px dataset, which names its runs."""
SIZE_DATA_128 = "size-128"
"""Folder name of its 128 px twin."""
CLAIMS_TABLE = Path("results/claims.csv")
CLAIMS = (
    Claim(
        "MLGSL with 2 labels per image matches 16",
        LABELS,
        "fcn-mlgsl-k2-all-sam_none",
        "fcn-mlgsl-k16-all-sam_none",
        "matches",
    ),
    Claim(
        "ImgMSE collapses with 2 labels per image",
        LABELS,
        "fcn-imgmse-k2-all-sam_none",
        "fcn-imgmse-k16-all-sam_none",
        "collapses",
    ),
    Claim(
        "MLGSL with 2 labels is not worse than ImgMSE with 16",
        LABELS,
        "fcn-mlgsl-k2-all-sam_none",
        "fcn-imgmse-k16-all-sam_none",
        "not_worse",
    ),
    Claim(
        "MLGSL matches ImgMSE (16 labels per image)",
        LABELS,
        "fcn-mlgsl-k16-all-sam_none",
        "fcn-imgmse-k16-all-sam_none",
        "matches",
    ),
    *(
        Claim(
            f"MLGSL with logarithm matches {LOSS_NAMES[loss]} (16 labels per image)",
            LABELS,
            "fcn-mlgsl_log-k16-all-sam_none",
            f"fcn-{loss}-k16-all-sam_none",
            "matches",
        )
        for loss in COMPARED_LOSSES
    ),
    *(
        Claim(
            f"PixMSE is the worst of the four losses: {name} beats it (16 labels per image)",
            LABELS,
            f"fcn-{loss}-k16-all-sam_none",
            "fcn-pixmse-k16-all-sam_none",
            "better",
        )
        for loss, name in LOSS_NAMES.items()
        if loss != "pixmse"
    ),
    Claim(
        "With 2 labels per image, MLGSL beats ImgMSE",
        LABELS,
        "fcn-mlgsl-k2-all-sam_none",
        "fcn-imgmse-k2-all-sam_none",
        "better",
    ),
    Claim(
        "With 1,000 training images, MLGSL beats ImgMSE (16 labels per image)",
        LABELS,
        "fcn-mlgsl-k16-n1000-sam_none",
        "fcn-imgmse-k16-n1000-sam_none",
        "better",
    ),
    *(
        Claim(
            f"Less training data hurts {LOSS_NAMES[loss]}: all training images beat 1,000 "
            "(16 labels per image)",
            LABELS,
            f"fcn-{loss}-k16-all-sam_none",
            f"fcn-{loss}-k16-n1000-sam_none",
            "better",
        )
        for loss in COMPARED_LOSSES
    ),
    *(
        Claim(
            f"Spatial attention at {words} matches no attention (MLGSL, 2 labels per image)",
            SAM,
            f"fcn-mlgsl-k2-all-sam_{placement}",
            "fcn-mlgsl-k2-all-sam_none",
            "matches",
        )
        for placement, words in SAM_LAYERS.items()
    ),
    Claim(
        "At 128 px, the 300 px runs' twins: MLGSL with 2 labels is not worse than ImgMSE with 16",
        SIZE,
        f"fcn-mlgsl-k2-all-sam_none-data_{SIZE_DATA_128}",
        f"fcn-imgmse-k16-all-sam_none-data_{SIZE_DATA_128}",
        "not_worse",
        ONCE,
    ),
    Claim(
        "At 300 px (the paper's size): MLGSL with 2 labels is not worse than ImgMSE with 16",
        SIZE,
        f"fcn-mlgsl-k2-all-sam_none-data_{SIZE_DATA}",
        f"fcn-imgmse-k16-all-sam_none-data_{SIZE_DATA}",
        "not_worse",
        ONCE,
    ),
    Claim(
        "Collision-free clutter images raise clutter removal",
        CLUTTER,
        "fcn-mlgsl-k2-all-sam_none-data_clutter-500",
        "fcn-mlgsl-k2-n450-sam_none",
        "better",
    ),
)
"""The claims decided by ``graspbench experiment claims``, each one of the paper's sentences.

The rules were written before any run of the claims design; four claims (with 2 labels
MLGSL beats ImgMSE, with 16 it matches ImgMSE, and the two less-data claims) were added
after their runs had finished, and results/README.md says so beside their verdicts.
"""


def read_table(path: Path) -> list[dict]:
    """An experiment table's rows (empty if the table does not exist)."""
    if not Path(path).is_file():
        return []
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _number(text: str | None) -> float | None:
    return float(text) if text not in (None, "") else None


def summary_rows(rows: Sequence[dict]) -> list[dict]:
    """One row per run (and initialisation and protocol): seeds, mean and sd of each metric.

    The standard deviation is the sample one (n - 1), empty with one seed; a metric no
    seed has (a removal rate of an isolated protocol) is empty.
    """
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(c, "") for c in GROUP_COLUMNS), []).append(row)
    summaries = []
    for key, members in groups.items():
        summary: dict = dict(zip(GROUP_COLUMNS, key, strict=True))
        summary["seeds"] = len(members)
        summary["seed_list"] = " ".join(str(m.get("seed", "")) for m in members)
        for metric in SUMMARY_METRICS:
            values = [v for v in (_number(m.get(metric)) for m in members) if v is not None]
            summary[f"{metric}_mean"] = statistics.fmean(values) if values else None
            summary[f"{metric}_sd"] = statistics.stdev(values) if len(values) > 1 else None
        summaries.append(summary)
    return summaries


SUMMARY_COLUMNS = (
    *GROUP_COLUMNS,
    "seeds",
    "seed_list",
    *(f"{m}_{s}" for m in SUMMARY_METRICS for s in ("mean", "sd")),
)
"""Columns of ``<table>.summary.csv``."""


def sim_folder(row: dict, runs: Path) -> Path | None:
    """The simulated tables of a table row's run (its ``folder`` column, else found by name).

    Rows written before the column existed are matched by their run name, seed,
    initialisation and protocol among the folders of ``runs``.
    """
    if row.get("folder"):
        return Path(row["folder"]) / SIM_FOLDER
    init = row.get("init") or LEGACY_INIT
    init = "" if init == LEGACY_INIT else f"-init_{init}"
    pattern = f"{row['run']}{init}-e*-s{row['seed']}-{row['sim_protocol']}"
    found = sorted(p for p in Path(runs).glob(pattern) if (p / SIM_FOLDER).is_dir())
    return found[0] / SIM_FOLDER if len(found) == 1 else None


def _top1(rows: list[dict]) -> tuple[float, float | None]:
    values = [float(r["top1"]) for r in rows]
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else None


def _capped(claim: Claim, rows: Sequence[dict], runs: Path) -> str:
    """Which of the claim's runs, at the seeds both have, stopped by their epoch cap."""
    seeds = {r["seed"] for r in rows if r["run"] == claim.a} & {
        r["seed"] for r in rows if r["run"] == claim.b
    }
    capped = []
    for letter, run in (("A", claim.a), ("B", claim.b)):
        for row in sorted(rows, key=lambda r: int(r["seed"])):
            if row["run"] != run or row["seed"] not in seeds:
                continue
            sim = sim_folder(row, runs)
            if sim is not None and folder_stopped_by(sim.parent) == STOP_REASONS[1]:
                capped.append(f"{letter} seed {row['seed']}")
    return ", ".join(capped)


def _marked(verdict: dict, claim: Claim, capped: str) -> dict:
    """The verdict with its ``provisional`` and ``capped`` marks (see :func:`decide`)."""
    verdict = {**verdict, "seeds_needed": claim.seeds_needed}
    if verdict["verdict"] == "undecided":
        return {**verdict, "provisional": "", "capped": ""}
    provisional = "yes" if int(verdict["seeds"]) < claim.seeds_needed else "no"
    return {**verdict, "provisional": provisional, "capped": capped}


def _spread(mean: float, sd: float | None) -> str:
    return f"{mean:.3f}" + (f" +- {sd:.3f}" if sd is not None else "")


def decide(claim: Claim, rows: Sequence[dict], runs: Path = Path("results/runs")) -> dict:
    """The claim's verdict row from its table's rows (see the module for the rules).

    ``provisional`` is "yes" where the verdict rests on fewer seeds of both runs than the
    claim's ``seeds_needed``, "no" where it rests on enough, and empty for an undecided
    claim. ``capped`` lists the runs (A or B, and the seed) that stopped at their epoch
    cap, not by patience; empty where none did, where the run folders are not found, and
    for an undecided claim.

    Args:
        claim: The claim.
        rows: Its table's rows (every seed).
        runs: Folder of the experiment's run folders (their simulated tables).
    """
    return _marked(_decide(claim, rows, runs), claim, _capped(claim, rows, runs))


def _decide(claim: Claim, rows: Sequence[dict], runs: Path) -> dict:
    from graspbench.protocols.compare import ALPHA, ReportError, pooled_comparison

    a = [r for r in rows if r["run"] == claim.a]
    b = [r for r in rows if r["run"] == claim.b]
    verdict: dict[str, object] = {
        "claim": claim.name,
        "table": str(claim.table),
        "a": claim.a,
        "b": claim.b,
        "rule": claim.rule,
        "seeds": "",
        "a_top1": "",
        "b_top1": "",
        "paired": "",
    }
    if not a or not b:
        missing = claim.a if not a else claim.b
        return {**verdict, "verdict": "undecided", "why": f"{missing} is not in the table"}
    seeds = sorted({r["seed"] for r in a} & {r["seed"] for r in b}, key=int)
    a = [r for r in a if r["seed"] in seeds]
    b = [r for r in b if r["seed"] in seeds]
    (top_a, sd_a), (top_b, sd_b) = _top1(a), _top1(b)
    verdict.update(seeds=len(seeds), a_top1=_spread(top_a, sd_a), b_top1=_spread(top_b, sd_b))
    if claim.rule == "collapses":
        collapsed = top_a < COLLAPSE_FRACTION * top_b
        return {
            **verdict,
            "verdict": "reproduced" if collapsed else "not reproduced",
            "why": f"mean Top-1 {top_a:.3f} is {'below' if collapsed else 'not below'} "
            f"{COLLAPSE_FRACTION:g} x {top_b:.3f}",
        }
    pairs: list[tuple[Path, Path]] = []
    for seed in seeds:
        first = sim_folder(next(r for r in b if r["seed"] == seed), runs)
        second = sim_folder(next(r for r in a if r["seed"] == seed), runs)
        if first is None or second is None:
            return {
                **verdict,
                "verdict": "undecided",
                "why": f"seed {seed}: a run folder with simulated tables is missing",
            }
        pairs.append((first, second))
    try:
        paired = pooled_comparison(pairs)  # B first: the difference is A - B
    except ReportError as exc:
        return {**verdict, "verdict": "undecided", "why": str(exc)}
    significant = paired.p_value < ALPHA and paired.difference != 0
    unit = "points" if paired.kind == "isolated" else "objects per round"
    scale = 100 if paired.kind == "isolated" else 1
    verdict["paired"] = (
        f"{scale * paired.difference:+.2f} {unit} [{scale * paired.low:+.2f}, "
        f"{scale * paired.high:+.2f}], p = {paired.p_value:.3g}, {paired.units} units"
    )
    if claim.rule == "matches":
        close = abs(top_a - top_b) <= MATCH_TOP1
        held = close and not significant
        why = (
            f"paired difference {'significant' if significant else 'not significant'}; mean "
            f"Top-1 {'within' if close else 'not within'} {MATCH_TOP1:g}"
        )
    elif claim.rule == "not_worse":
        held = not (significant and paired.difference < 0)
        why = "not significantly worse" if held else "significantly worse"
    else:
        held = significant and paired.difference > 0
        why = "significantly better" if held else "not significantly better"
    return {**verdict, "verdict": "reproduced" if held else "not reproduced", "why": why}


def claims_table(
    claims: Sequence[Claim] = CLAIMS,
    runs: Path = Path("results/runs"),
    tables: Mapping[Path, Path | Sequence[Path]] | None = None,
) -> list[dict]:
    """Every claim's verdict row, each from its own table.

    Raises:
        ClaimError: If a table lacks a column of TABLE_COLUMNS, or if a run's seed (of one
            initialisation and protocol) is in more than one of the tables read for a claim.

    Args:
        claims: The claims.
        runs: Folder of the experiments' run folders.
        tables: Tables read in place of a claim's own (for example the ``--only`` table of
            the runs the K claims need, while the whole labels grid is unfinished). Several
            tables are read as one, their rows together (say the seeds done of every run in
            one and a later seed of some runs in another); the verdict row names the tables
            it was read from, joined by " + ".
    """
    tables = dict(tables or {})
    verdicts = []
    for claim in claims:
        given = tables.get(Path(claim.table), Path(claim.table))
        read = [Path(given)] if isinstance(given, (str, Path)) else [Path(t) for t in given]
        rows = _read_tables(read)
        verdicts.append({**decide(claim, rows, runs), "table": " + ".join(str(t) for t in read)})
    return verdicts


ROW_KEY = ("run", "seed", "init", "sim_protocol", "sim_objects")
"""What makes a table row one run's one seed: no two tables read as one may share it."""


def _read_tables(paths: Sequence[Path]) -> list[dict]:
    rows: list[dict] = []
    origin: dict[tuple, Path] = {}
    for path in paths:
        read = read_table(path)
        missing = [column for column in TABLE_COLUMNS if read and column not in read[0]]
        if missing:
            raise ClaimError(
                f"{path} is not an experiment table: it has no {', '.join(missing)} column"
            )
        for row in read:
            key = tuple(row.get(column, "") for column in ROW_KEY)
            if key in origin:
                raise ClaimError(
                    f"{row['run']} seed {row['seed']} is in both {origin[key]} and {path}"
                )
            origin[key] = path
        rows += read
    return rows


def _verdict_text(v: dict) -> str:
    needed = v["seeds_needed"]
    seeds = f", provisional: {v['seeds']} of {needed} seeds" if v["provisional"] == "yes" else ""
    capped = f"; stopped by the epoch cap: {v['capped']}" if v.get("capped") else ""
    return f"{v['verdict']}{seeds} ({v['why']}{capped})"


def claims_markdown(verdicts: Sequence[dict]) -> str:
    """The verdicts as a markdown table."""
    lines = [
        "| claim | rule | seeds | Top-1 A | Top-1 B | paired, A - B | verdict |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for v in verdicts:
        lines.append(
            f"| {v['claim']} | {v['rule']} | {v['seeds']} | {v['a_top1']} | {v['b_top1']} "
            f"| {v['paired'] or '-'} | {_verdict_text(v)} |"
        )
    return "\n".join(lines) + "\n"
