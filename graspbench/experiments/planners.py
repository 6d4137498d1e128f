"""The planner table (the paper's Table II): every planner on every protocol.

Rows are (planner, protocol) cells, each a protocol run kept in its own folder (resumed if
interrupted, reused if finished). Planners are the shipped ones (``random``, ``mlgsl``,
``ggcnn2``) and checkpoints trained by experiment runs with the same budget, so that K = 2
and K = 16 can be compared for each loss without the shipped models' longer training.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from graspbench.experiments.grid import (
    CHECKPOINT,
    ExperimentError,
    ExperimentSettings,
    RunSpec,
    format_value,
    run_folder,
    run_grid,
    write_rows,
)
from graspbench.protocols.tables import SUMMARY_COLUMNS

PLANNERS_TABLE = Path("results/planners.csv")
PROTOCOL_CELLS = (
    "isolated",
    "isolated:adversarial",
    "clutter",
    "pile",
    "packed",
    "egad",
    "vgn-pile",
    "vgn-packed",
)
"""Default protocols of the table; ``NAME:OBJECTS`` runs protocol NAME on another set."""
PLANNER_COLUMNS = ("planner", "model", "loss", "labels_per_image", "epochs", "width_scale")
COLUMNS = (*PLANNER_COLUMNS, *(c for c in SUMMARY_COLUMNS if c != "planner"))
"""``planners.csv`` columns: the planner's checkpoint and training budget, then every column
of the cell's ``summary.csv`` (rates as fractions, Wilson 95 % interval). ``ctpg_ms_median`` is a
timing, measured while the cells' workers share the CPU (``graspbench bench`` gives it on
an idle machine)."""


@dataclass(frozen=True)
class PlannerEntry:
    """One planner row group of the table.

    Attributes:
        label: Its name in the table.
        planner: Registry name it runs as.
        run: The experiment run whose checkpoint it uses (None: the planner's default).
        loss: Training loss ('' for planners without one).
        labels_per_image: K of its training (None: not trained).
        epochs: Its training epochs (None: not trained).
    """

    label: str
    planner: str
    run: RunSpec | None = None
    loss: str = ""
    labels_per_image: int | None = None
    epochs: int | None = None


SHIPPED = {
    "random": PlannerEntry("random", "random"),
    "ggcnn2": PlannerEntry("ggcnn2", "ggcnn2", loss="imgmse", labels_per_image=16, epochs=44),
    "mlgsl": PlannerEntry("mlgsl", "mlgsl", loss="mlgsl", labels_per_image=2, epochs=50),
    "oracle": PlannerEntry("oracle", "oracle"),
}
"""The registry's planners with their shipped checkpoints (epochs: the rows of their epoch
logs, ``models/<name>.csv``, which a test checks); the ``oracle`` is privileged (it tries
grasps in the simulator) and bounds the others."""
TRAINED = {
    "ggcnn2-k16": RunSpec("imgmse", 16, arch="ggcnn2"),
    "ggcnn2-k2": RunSpec("imgmse", 2, arch="ggcnn2"),
    "mlgsl-k16": RunSpec("mlgsl", 16),
    "mlgsl-k2": RunSpec("mlgsl", 2),
}
"""Planners trained by experiment runs with the experiment's budget."""
DEFAULT_PLANNERS = ("random", "ggcnn2", "ggcnn2-k16", "ggcnn2-k2", "mlgsl", "mlgsl-k16", "mlgsl-k2")


def entries(names: Sequence[str], epochs: int) -> list[PlannerEntry]:
    """The table's planners by label (see ``SHIPPED`` and ``TRAINED``)."""
    found = []
    for name in names:
        if name in SHIPPED:
            found.append(SHIPPED[name])
        elif name in TRAINED:
            spec = TRAINED[name]
            found.append(
                PlannerEntry(name, "learned", spec, spec.loss, spec.labels_per_image, epochs)
            )
        else:
            valid = ", ".join([*SHIPPED, *TRAINED])
            raise ExperimentError(f"unknown planner '{name}' for the table: valid are {valid}")
    return found


def parse_cell(cell: str) -> tuple[str, str | None]:
    """``NAME`` or ``NAME:OBJECTS`` -> (protocol name, object set or None)."""
    name, _, objects = cell.partition(":")
    if not name:
        raise ExperimentError(f"bad protocol cell '{cell}': use NAME or NAME:OBJECTS")
    return name, objects or None


def planner_table(
    names: Sequence[str],
    cells: Sequence[str],
    settings: ExperimentSettings,
    table: Path = PLANNERS_TABLE,
    progress: bool = True,
) -> list[dict]:
    """Train the missing experiment checkpoints, run every cell, write ``table``.

    Each cell runs with ``settings.workers`` processes into
    ``<table stem>/<planner>/<protocol>-<objects>/`` and is resumed or reused there.

    Raises:
        ExperimentError: On an unknown planner or a malformed protocol cell.
        RunError / ProtocolError: From the protocol runs.
    """
    from graspbench.protocols.spec import load_protocol

    chosen = entries(names, settings.epochs)
    protocols = []
    for cell in cells:
        name, objects = parse_cell(cell)
        protocols.append(load_protocol(name).with_overrides(objects=objects))
    specs = [e.run for e in chosen if e.run is not None]
    trained = {row["run"]: row for row in run_grid(specs, settings, progress)}
    folder = Path(table).with_suffix("")

    def rows() -> Iterator[dict]:
        for entry in chosen:
            yield from _entry_rows(entry, protocols, settings, folder, trained, progress)

    return write_rows(table, COLUMNS, rows())


def _entry_rows(entry, protocols, settings, folder, trained, progress) -> Iterator[dict]:
    from graspbench.planners import planner_factory
    from graspbench.protocols.runner import run_protocol

    options: dict = {}
    model = "shipped" if entry.labels_per_image else ""
    width_scale = getattr(planner_factory(entry.planner), "default_width_scale", None)
    epochs = entry.epochs
    if entry.run is not None:
        checkpoint = run_folder(entry.run, settings) / CHECKPOINT
        width_scale = float(trained[entry.run.name]["width_scale"])
        epochs = int(trained[entry.run.name]["epochs"])  # as run: patience may stop it early
        options = {"model": str(checkpoint), "width_scale": width_scale}
        model = str(checkpoint)
    for protocol in protocols:
        out = folder / entry.label / f"{protocol.name}-{protocol.objects}"
        summary = run_protocol(
            protocol,
            entry.planner,
            out,
            workers=settings.workers,
            resume=out.exists() and not settings.overwrite,
            overwrite=settings.overwrite,
            progress=progress,
            planner_options=options or None,
        )
        with open(summary, newline="") as handle:
            figures = next(csv.DictReader(handle))
        yield {
            **{c: figures.get(c, "") for c in COLUMNS},
            "planner": entry.label,
            "model": model,
            "loss": entry.loss,
            "labels_per_image": format_value(entry.labels_per_image),
            "epochs": format_value(epochs),
            "width_scale": format_value(width_scale),
        }
