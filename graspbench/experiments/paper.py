"""The paper's training experiments: data efficiency, the SAM and clutter-data ablations.

``labels``: MLGSL and ImgMSE with K in {2, 4, 16} labels per image, both at K = 16 on a
1,000-image subset, and PixMSE and MLGSL+Log at K = 16; ``sam``: MLGSL at K = 2 with SAM
blocks on no, the down, the up or all layers; ``clutter``: MLGSL at K = 2 trained on the
single-object dataset and on a collision-free clutter dataset, both evaluated on the
clutter protocol. Every run is the paper's FCN (the paper compares losses on its own
network), trained with the same budget.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from graspbench.experiments.grid import (
    ROW_COLUMNS,
    ExperimentSettings,
    RunSpec,
    run_grid,
    write_rows,
)
from graspbench.learning.config import SAM_PLACEMENTS

LABEL_COUNTS = (2, 4, 16)
"""K of the data-efficiency experiment (the paper's 2, 4 and 16)."""
DENSE_LABELS = 16
"""K of the baseline comparison and the small-dataset runs (the paper's dense datasets)."""
SUBSET_IMAGES = 1000
"""Training images of the small-dataset runs (the paper's 1k against 10k)."""
LABELS_TABLE = Path("results/data_efficiency.csv")
SAM_TABLE = Path("results/sam.csv")
CLUTTER_TABLE = Path("results/clutter_ablation.csv")
SAM_LABELS = 2
"""K of the SAM ablation (the paper reports it with its 2-label models)."""
PLOT_LOSSES = ("mlgsl", "imgmse")
"""Losses drawn against K in the data-efficiency plot."""


def labels_grid(
    ks: Sequence[int] = LABEL_COUNTS, subset_images: int = SUBSET_IMAGES
) -> list[RunSpec]:
    """The runs of ``experiment labels``, in table order."""
    runs = [RunSpec(loss, k) for k in ks for loss in PLOT_LOSSES]
    runs += [RunSpec(loss, DENSE_LABELS, images=subset_images) for loss in PLOT_LOSSES]
    runs += [RunSpec(loss, DENSE_LABELS) for loss in ("pixmse", "mlgsl_log")]
    return runs


def sam_grid() -> list[RunSpec]:
    """The runs of ``experiment sam``: MLGSL, K = 2, each SAM placement."""
    return [RunSpec("mlgsl", SAM_LABELS, sam=sam) for sam in SAM_PLACEMENTS]


def clutter_grid(clutter_data: Path) -> list[RunSpec]:
    """The runs of ``experiment clutter``: MLGSL, K = 2, single-object then clutter data."""
    return [RunSpec("mlgsl", SAM_LABELS), RunSpec("mlgsl", SAM_LABELS, data=str(clutter_data))]


def run_table(
    specs: Sequence[RunSpec],
    settings: ExperimentSettings,
    table: Path,
    command: str,
    progress: bool = True,
) -> list[dict]:
    """Run (or reuse) every run, write ``table`` row by row and the command beside it."""
    rows = write_rows(table, ROW_COLUMNS, run_grid(specs, settings, progress))
    write_command(table, command)
    return rows


def write_command(table: Path, command: str) -> Path:
    """Write ``<table stem>.command``: the command line that made the table."""
    path = Path(table).with_suffix(".command")
    path.write_text(command + "\n")
    return path


def plot_labels(rows: Sequence[dict], out: Path) -> Path:
    """Draw offline Top-1 and simulated success against K for MLGSL and ImgMSE (PNG).

    Rows of the full training set give the lines; the small-dataset runs are single markers
    at their K. Simulated success carries its Wilson 95 % interval.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (offline, sim) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    full = max(int(r["images"]) for r in rows)
    styles = {"mlgsl": ("tab:red", "-", "MLGSL"), "imgmse": ("tab:blue", "--", "ImgMSE")}
    for loss, (colour, line, label) in styles.items():
        mine = sorted(
            (r for r in rows if r["loss"] == loss and int(r["images"]) == full),
            key=lambda r: int(r["labels_per_image"]),
        )
        small = [r for r in rows if r["loss"] == loss and int(r["images"]) < full]
        ks = [int(r["labels_per_image"]) for r in mine]
        offline.plot(
            ks,
            [float(r["top1"]) for r in mine],
            line,
            color=colour,
            marker="o",
            label=f"{label}, {full} images",
        )
        sim_rates = [float(r["sim_success_rate"]) for r in mine]
        errors = [
            [rate - float(r["sim_ci_low"]) for rate, r in zip(sim_rates, mine, strict=True)],
            [float(r["sim_ci_high"]) - rate for rate, r in zip(sim_rates, mine, strict=True)],
        ]
        sim.errorbar(
            ks,
            sim_rates,
            yerr=errors,
            fmt=line,
            color=colour,
            marker="o",
            capsize=3,
            label=f"{label}, {full} images",
        )
        for r in small:
            offline.plot(
                [int(r["labels_per_image"])],
                [float(r["top1"])],
                "s",
                color=colour,
                fillstyle="none",
                label=f"{label}, {r['images']} images",
            )
            sim.plot(
                [int(r["labels_per_image"])],
                [float(r["sim_success_rate"])],
                "s",
                color=colour,
                fillstyle="none",
                label=f"{label}, {r['images']} images",
            )
    for axis, title in (
        (offline, "offline Top-1 (validation)"),
        (sim, f"simulated success ({rows[0]['sim_protocol']}, {rows[0]['sim_objects']})"),
    ):
        axis.set_xscale("log", base=2)
        axis.set_xticks(sorted({int(r["labels_per_image"]) for r in rows}))
        axis.get_xaxis().set_major_formatter(matplotlib.ticker.ScalarFormatter())
        axis.set_xlabel("labels per training image (K)")
        axis.set_ylim(0, 1)
        axis.set_title(title)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8, loc="lower right")
    epochs = rows[0]["epochs"]
    figure.suptitle(f"Data efficiency: the paper's FCN, {epochs} epochs per run")
    out = Path(out)
    figure.savefig(out, dpi=120)
    plt.close(figure)
    return out
