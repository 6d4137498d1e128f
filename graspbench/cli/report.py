"""``graspbench report``: runs side by side, each paired with the first."""

from __future__ import annotations

import argparse
from pathlib import Path

from graspbench.cli.options import add_workers, positive


def _report(args: argparse.Namespace) -> int:
    from graspbench.protocols.compare import ReportError, grid_of, grid_report, markdown_report
    from graspbench.protocols.tables import TRIALS

    if args.grid_picture and not args.grid:
        raise ReportError("--grid-picture needs --grid ROW COLUMN")
    # A ceiling folder (no trials.csv) joins the grids only.
    runs = [run for run in args.runs if (run / TRIALS).is_file()] if args.grid else args.runs
    table = markdown_report(runs) if runs else ""
    # Causes need rebuilt scenes; refuse what cannot be analysed before anything prints.
    causes = _causes(args.runs, args.workers) if args.causes else ""
    if args.grid:
        table += "".join(grid_report(run, *args.grid) for run in args.runs)
    print(table, end="")
    if args.grid_picture:
        from graspbench.gridplot import draw_grids

        row_key, column_key = args.grid
        panels = [(str(run), grid_of(run, row_key, column_key)) for run in args.runs]
        picture = draw_grids(panels, row_key, column_key, args.grid_picture)
        print(f"grid picture written to {picture}")
    print(causes, end="")
    table += causes
    if args.out:
        args.out.write_text(table)
    if args.gallery:
        from graspbench.replay import gallery

        for run in args.runs:
            for sheet in gallery(run, args.gallery, args.gallery_count, args.gallery_successes):
                print(f"gallery written to {sheet}")
    return 0


def _causes(runs: list[Path], workers: int) -> str:
    """Each isolated non-oracle run's per-object wins and causes of loss (``--causes``)."""
    from graspbench.protocols.compare import is_oracle_run, same_units
    from graspbench.protocols.failures import analyse_failures, cause_table, lost_trials

    oracles = [run for run in runs if is_oracle_run(run)]
    for run in runs:
        if run not in oracles:
            lost_trials(run)  # a clutter-type run is refused before any analysis
    text = ""
    for run in runs:
        if run in oracles:
            continue
        oracle = next((o for o in oracles if same_units(o, run)), None)
        causes = analyse_failures(run, workers)
        text += f"\n{run}: wins and causes of loss per object\n\n"
        text += cause_table(run, causes, oracle)
    return text


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    report = commands.add_parser("report", help="compare runs in a markdown table")
    report.add_argument("runs", nargs="+", type=Path, metavar="DIR", help="run folders")
    report.add_argument("--out", type=Path, help="also write the table to this file")
    report.add_argument(
        "--grid",
        nargs=2,
        metavar=("ROW", "COLUMN"),
        help="also a success table per cell of two manifest columns of the runs' object set "
        "(an EGAD import: difficulty complexity)",
    )
    report.add_argument(
        "--grid-picture",
        type=Path,
        metavar="PNG",
        help="also draw each --grid as a heat map, one panel per run or ceiling folder "
        "(EGAD's picture)",
    )
    report.add_argument(
        "--gallery",
        type=Path,
        metavar="DIR",
        help="also a contact sheet per run of its first failures of each kind (collided, "
        "repeated, dropped, lifted nothing), each at the moment of closing",
    )
    report.add_argument(
        "--gallery-count",
        type=positive(1),
        default=3,
        help="stills per kind (default: %(default)s)",
    )
    report.add_argument(
        "--gallery-successes", action="store_true", help="also a sheet of the first successes"
    )
    report.add_argument(
        "--causes",
        action="store_true",
        help="isolated runs: also rebuild every lost trial and find its cause (collided, too "
        "narrow, misrotated, misplaced) by varying the grasp at its centre; cached in the "
        "run's causes.csv; an oracle run among the runs adds its wins per object",
    )
    add_workers(report, what="worker processes of --causes")
    report.set_defaults(handler=_report)
