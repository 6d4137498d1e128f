"""``graspbench experiment``: the paper's experiments and the planner table."""

from __future__ import annotations

import argparse
from pathlib import Path

from graspbench.cli.fields import Flag, add_fields, from_args
from graspbench.cli.options import (
    add_executor_arguments,
    add_workers,
    epochs_or_off,
    executor_of,
    names,
    positive,
    positive_floats,
)
from graspbench.experiments.grid import (
    CLUTTER_SIM_PROTOCOL,
    DEFAULT_INIT,
    DEFAULT_SEEDS,
    SIM_PROTOCOL,
    ExperimentError,
    ExperimentSettings,
    compute_hours,
)
from graspbench.learning.config import INITS

SETTINGS_FIELDS = (
    "runs",
    "epochs",
    "patience",
    "physical_images",
    "scale_images",
    "widths",
    "init",
    "overwrite",
)
"""The ``ExperimentSettings`` fields declared from the dataclass; the others need a rule
(the first of ``--seeds``, the protocol that depends on the experiment)."""
CLAIMS_TABLE_OPTIONS = {
    "--labels-table": "LABELS",
    "--sam-table": "SAM",
    "--clutter-table": "CLUTTER",
}
"""``experiment claims``' options that replace a default table: the table's name in
``experiments.claims``."""
SETTINGS_FLAGS = {
    "physical_images": Flag(minimum=0),
    "scale_images": Flag(
        minimum=1,
        help="validation images whose best grasp is executed at each width scale to choose "
        "the run's width scale, the shipped planners' rule (default: all of them)",
    ),
    "patience": Flag(
        type=epochs_or_off,
        metavar="EPOCHS",
        help="stop each run once this many epochs in a row brought no better validation "
        "Top-1, --epochs being the cap; 0 turns the rule off (every run trains --epochs, the "
        "budget of the tables made before the rule); a run folder's name says it when set",
    ),
    "widths": Flag(
        type=positive_floats,
        metavar="S,S,...",
        help="width scales tried when choosing each run's width scale (the tables made "
        "before 2026-12-20 tried 1,1.15,1.3,1.5,2 on 100 images)",
    ),
    "init": Flag(
        choices=INITS,
        help="labels, sam, clutter, size and the trained rows of planners: weight "
        "initialisation of every run (rows say it; run folders unless pytorch, the "
        "default of the runs cached before He's); init uses each",
    ),
    "overwrite": Flag(
        help="Rerun runs and protocol cells made with other settings: a run trained alike "
        "is only evaluated again, others are retrained"
    ),
}


def _experiment(args: argparse.Namespace) -> int:
    from graspbench.experiments import planners

    try:
        seeds = [int(seed) for seed in names(args.seeds)]
    except ValueError:
        raise ExperimentError(
            f"--seeds takes whole numbers separated by commas, not '{args.seeds}'"
        ) from None
    if not seeds:
        raise ExperimentError("--seeds names no seed")
    trained_rows = args.name not in ("planners", "claims") or (
        args.name == "planners"
        and any(name not in planners.SHIPPED for name in names(args.planners))
    )
    if args.data is None and trained_rows:
        raise ExperimentError(
            f"experiment {args.name} needs --data DIR (the dataset its runs train on)"
        )
    settings = from_args(
        ExperimentSettings,
        args,
        SETTINGS_FIELDS,
        data=args.data or Path("."),
        seed=seeds[0],
        workers=args.workers,
        protocol=args.sim_protocol
        or (CLUTTER_SIM_PROTOCOL if args.name == "clutter" else SIM_PROTOCOL),
        objects=args.sim_objects,
    )
    if (args.status or args.only or args.done or args.executor != "local") and args.name in (
        "planners",
        "claims",
    ):
        raise ExperimentError(
            "--status, --only, --done and --executor are for labels, sam, clutter, init and size"
        )
    if args.done and (args.status or args.overwrite or args.executor != "local"):
        raise ExperimentError(
            "--done trains nothing: it goes with neither --status, --overwrite nor --executor"
        )
    for flag in CLAIMS_TABLE_OPTIONS:
        if _given(args, flag) and args.name != "claims":
            raise ExperimentError(f"{flag} is for experiment claims")
    if args.only and args.table is None and not args.status:
        raise ExperimentError("--only writes a table of those runs alone: give it its own --table")
    if args.done and args.table is None:
        raise ExperimentError("--done writes a table of the runs done: give it its own --table")
    command = "graspbench " + " ".join(args.argv)
    rows, table = EXPERIMENTS[args.name](args, settings, seeds, command)
    if table is None:
        return 0
    print(f"{len(rows)} rows written to {table}")
    trained = [row for row in rows if "train_seconds" in row]
    if trained:
        hours, missing = compute_hours(trained)
        lower = f" (at least: {missing} runs predate the record of whole runs)" if missing else ""
        print(f"its {len(trained)} training runs took {hours:.2f} CPU hours{lower}")
    return 0


def _planners(args, settings, seeds, command) -> tuple[list[dict], Path]:
    from graspbench.experiments import paper, planners

    table = args.table or planners.PLANNERS_TABLE
    rows = planners.planner_table(names(args.planners), names(args.protocols), settings, table)
    paper.write_command(table, command)
    return rows, table


def _labels_grid(args):
    from graspbench.experiments import paper

    return paper.labels_grid(subset_images=args.subset_images)


def _sam_grid(args):
    from graspbench.experiments import paper

    return paper.sam_grid()


def _clutter_grid(args):
    from graspbench.experiments import paper

    if args.clutter_data is None:
        raise ExperimentError("experiment clutter needs --clutter-data DIR")
    return paper.clutter_grid(args.clutter_data)


def _size_grid(args):
    from graspbench.experiments import paper

    if args.size_data is None:
        raise ExperimentError("experiment size needs --size-data DIR")
    return paper.size_grid(args.data, args.size_data)


def _init_grid(args):
    from graspbench.experiments import paper

    if args.init != DEFAULT_INIT:
        raise ExperimentError("experiment init trains every run under each --init")
    return paper.init_grid()


def _paper_experiment(grid, table_name: str, every_init: bool = False, plot: bool = False):
    """An experiment of training runs: its grid, its table in ``experiments.paper``."""

    def run(args, settings, seeds, command) -> tuple[list[dict], Path | None]:
        from graspbench.experiments import paper

        table = args.table or getattr(paper, table_name)
        inits = INITS if every_init else None
        specs = paper.select_runs(grid(args), names(args.only or ""))
        if args.status:
            print(paper.status_markdown(paper.grid_status(specs, settings, seeds, inits)), end="")
            return [], None
        rows = paper.run_table(
            specs,
            settings,
            table,
            command,
            seeds=seeds,
            inits=inits,
            executor=executor_of(args),
            done_only=args.done,
        )
        # Only --done leaves runs out: the experiment itself trains every run or fails.
        missing = paper.left_out(specs, seeds, inits or [settings.init], rows) if args.done else []
        if missing:
            runs = "run" if len(missing) == 1 else "runs"
            print(f"{len(missing)} {runs} not done, left out: {', '.join(missing)}")
        drawn = paper.plot_labels(rows, table.with_suffix(".png")) if plot else None
        if drawn is not None:
            print(f"plot written to {drawn}")
        return rows, table

    return run


def _given(args: argparse.Namespace, flag: str) -> list[Path] | None:
    """The tables given with a repeatable ``flag`` (argparse's attribute of its name)."""
    return getattr(args, flag[2:].replace("-", "_"))


def _claims(args, settings, seeds, command) -> tuple[list[dict], Path]:
    from graspbench.experiments import claims, paper
    from graspbench.experiments.grid import write_rows

    table = args.table or claims.CLAIMS_TABLE
    tables: dict[Path, tuple[Path, ...]] = {}
    for flag, default in CLAIMS_TABLE_OPTIONS.items():
        given = _given(args, flag)
        for path in given or ():
            if not path.is_file():
                raise ExperimentError(f"{flag} {path} is not a file")
        if given:
            tables[getattr(claims, default)] = tuple(given)
    verdicts = write_rows(
        table, claims.VERDICT_COLUMNS, claims.claims_table(runs=settings.runs, tables=tables)
    )
    markdown = claims.claims_markdown(verdicts)
    Path(table).with_suffix(".md").write_text(markdown)
    print(markdown, end="")
    paper.write_command(table, command)
    return verdicts, table


EXPERIMENTS = {
    "labels": _paper_experiment(_labels_grid, "LABELS_TABLE", plot=True),
    "sam": _paper_experiment(_sam_grid, "SAM_TABLE"),
    "clutter": _paper_experiment(_clutter_grid, "CLUTTER_TABLE"),
    "init": _paper_experiment(_init_grid, "INIT_TABLE", every_init=True),
    "size": _paper_experiment(_size_grid, "SIZE_TABLE"),
    "planners": _planners,
    "claims": _claims,
}
"""Each experiment by name: (args, settings, seeds, command) -> (rows written, table)."""


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    from graspbench.experiments.paper import SUBSET_IMAGES
    from graspbench.experiments.planners import DEFAULT_PLANNERS, PROTOCOL_CELLS

    defaults = ExperimentSettings(data=Path("."))
    experiment = commands.add_parser(
        "experiment",
        help="the paper's experiments: data efficiency, SAM ablation, planner table",
    )
    experiment.add_argument(
        "name",
        choices=tuple(EXPERIMENTS),
        help="labels: losses x labels per image (results/data_efficiency.csv and .png); "
        "sam: SAM placements (results/sam.csv); clutter: single-object vs clutter training "
        "data on the clutter protocol (results/clutter_ablation.csv); init: the plateau-bound "
        "MLGSL runs and a control under each initialisation (results/init.csv); size: MLGSL "
        "K = 2 and ImgMSE K = 16 at two image sizes, each evaluated at its own "
        "(results/size.csv); planners: "
        "every planner on every protocol (results/planners.csv); claims: the paper's claims "
        "decided by written rules from those tables, pooled over their seeds "
        "(results/claims.csv and .md; trains nothing)",
    )
    experiment.add_argument(
        "--data",
        type=Path,
        help="dataset the runs train and validate on (planners: only for the trained rows)",
    )
    experiment.add_argument(
        "--table", type=Path, help="table to write (default: the experiment's file in results/)"
    )
    experiment.add_argument(
        "--seeds",
        default=",".join(str(seed) for seed in DEFAULT_SEEDS),
        help="comma-separated seeds; labels, sam and clutter repeat every run with each "
        "(rows per seed), planners trains with the first (default: %(default)s)",
    )
    add_workers(
        experiment,
        default=defaults.workers,
        what="runs trained at once, one process (or Ray actor) and thread each; protocol "
        "workers of the planner table",
    )
    add_executor_arguments(experiment)
    experiment.add_argument(
        "--sim-protocol",
        metavar="NAME|FILE",
        help=f"protocol every run is evaluated on in simulation (default: {SIM_PROTOCOL}, "
        f"household, 540 trials; {CLUTTER_SIM_PROTOCOL}, 100 rounds, for experiment clutter; "
        "the tables made before them used isolated-paper and clutter-paper)",
    )
    experiment.add_argument(
        "--sim-objects",
        metavar="SET|DIR",
        help="object set of that protocol (default: the protocol's own)",
    )
    experiment.add_argument(
        "--only",
        metavar="RUNS",
        help="labels, sam, clutter, init, size: train and tabulate only these runs "
        "(comma-separated names of the table's run column, e.g. fcn-mlgsl-k2-all-sam_none) "
        "into their own "
        "--table; the full command later reuses them",
    )
    experiment.add_argument(
        "--status",
        action="store_true",
        help="labels, sam, clutter, init, size: print how far each run of the table (every seed) "
        "has got, as its folder says: done, evaluating (trained, its evaluation unfinished), "
        "training (epochs so far, best validation Top-1) or not started, with the CPU hours "
        "recorded (whether a done run's settings match is checked when the experiment runs); "
        "trains and writes nothing",
    )
    experiment.add_argument(
        "--done",
        action="store_true",
        help="labels, sam, clutter, init, size: write the table (and its summary) from the "
        "runs already done, every seed, and name the others, left out (cut off, not started, "
        "or done only under a lower epoch cap); trains nothing and touches no run folder, so "
        "the claims can read the seeds done while the grid is unfinished",
    )
    experiment.add_argument(
        "--subset-images",
        type=positive(1),
        default=SUBSET_IMAGES,
        help="labels: training images of the small-dataset runs (default: %(default)s)",
    )
    experiment.add_argument(
        "--size-data",
        type=Path,
        help="size: the --data scenes drawn at another image size (graspbench dataset with the "
        "same options and seed, another --image-size)",
    )
    experiment.add_argument(
        "--clutter-data",
        type=Path,
        help="clutter: the collision-free clutter dataset (graspbench dataset --scenes clutter)",
    )
    experiment.add_argument(
        "--labels-table",
        type=Path,
        action="append",
        help="claims: read the labels claims from this table instead of "
        "results/data_efficiency.csv (e.g. the --only table of the runs they name, while the "
        "whole grid is unfinished); repeatable: the tables are read as one, and a run's seed "
        "in two of them is refused",
    )
    experiment.add_argument(
        "--sam-table",
        type=Path,
        action="append",
        help="claims: read the attention claims from this table instead of results/sam.csv; "
        "repeatable, read as --labels-table is",
    )
    experiment.add_argument(
        "--clutter-table",
        type=Path,
        action="append",
        help="claims: read the clutter-data claim from this table instead of "
        "results/clutter_ablation.csv (e.g. an experiment clutter table under other settings); "
        "repeatable, read as --labels-table is",
    )
    experiment.add_argument(
        "--planners",
        default=",".join(DEFAULT_PLANNERS),
        help="planners: comma-separated rows (default: %(default)s)",
    )
    experiment.add_argument(
        "--protocols",
        default=",".join(PROTOCOL_CELLS),
        help="planners: comma-separated protocols, NAME or NAME:OBJECTS (default: %(default)s)",
    )
    add_fields(experiment, ExperimentSettings, SETTINGS_FIELDS, SETTINGS_FLAGS, defaults)
    experiment.set_defaults(handler=_experiment)
