"""The paper's training experiments: data efficiency, the SAM and clutter-data ablations.

``labels``: MLGSL and ImgMSE with K in {2, 4, 16} labels per image, both at K = 16 on a
1,000-image subset, and PixMSE and MLGSL+Log at K = 16; ``sam``: MLGSL at K = 2 with SAM
blocks on no, the down, the up or all layers; ``clutter``: MLGSL at K = 2 trained on as many
single-object images as on a collision-free clutter dataset, both evaluated on the clutter
protocol; ``init``: the MLGSL runs that the uniform plateau decided, and a control, under
PyTorch's default initialisation and He's. Every run is the paper's FCN (the paper compares
losses on its own network), trained with the same budget.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from statistics import mean

from graspbench.dataset.storage import read_manifest
from graspbench.experiments.claims import (
    CLUTTER,
    COMPARED_LOSSES,
    LABELS,
    SAM,
    SIZE,
    SUMMARY_COLUMNS,
    summary_rows,
)
from graspbench.experiments.grid import (
    ROW_COLUMNS,
    RUN_STATES,
    ExperimentError,
    ExperimentSettings,
    RunSpec,
    RunStatus,
    run_grids,
    run_status,
    write_rows,
)
from graspbench.learning.config import SAM_PLACEMENTS, STOP_REASONS
from graspbench.parallel import Executor

LABEL_COUNTS = (2, 4, 16)
"""K of the data-efficiency experiment (the paper's 2, 4 and 16)."""
DENSE_LABELS = 16
"""K of the baseline comparison and the small-dataset runs (the paper's dense datasets)."""
SUBSET_IMAGES = 1000
"""Training images of the small-dataset runs (the paper's 1k against 10k)."""
# The claims read these tables, so they are defined once, there.
LABELS_TABLE, SAM_TABLE, CLUTTER_TABLE, SIZE_TABLE = LABELS, SAM, CLUTTER, SIZE
INIT_TABLE = Path("results/init.csv")
SAM_LABELS = 2
"""K of the SAM ablation (the paper reports it with its 2-label models)."""
PLOT_LOSSES = COMPARED_LOSSES
"""Losses drawn against K in the data-efficiency plot (the claims' compared pair)."""
SMALL_SET = "small"
"""Line style key of the small-dataset runs in the plot: markers only."""
LEGEND_COLUMNS = 2
"""Columns of the data-efficiency plot's legend, below both panels."""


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


def init_grid() -> list[RunSpec]:
    """The runs of ``experiment init``, each trained under every initialisation.

    MLGSL at K = 4 and with SAM blocks on the down layers, then on all layers (the 3-epoch
    runs that the uniform plateau decided with PyTorch's initialisation), and MLGSL at K = 2,
    which left the plateau in its first epoch, as the control.
    """
    return [
        RunSpec("mlgsl", 4),
        RunSpec("mlgsl", SAM_LABELS, sam="down"),
        RunSpec("mlgsl", SAM_LABELS),
        RunSpec("mlgsl", SAM_LABELS, sam="all"),
    ]


def clutter_grid(clutter_data: Path) -> list[RunSpec]:
    """The runs of ``experiment clutter``: MLGSL, K = 2, single-object then clutter data.

    The single-object run trains on as many images as the clutter dataset's training split
    holds (the first ones), so both see the same number of images and optimiser steps and
    differ only in what the images show.
    """
    from graspbench.learning.data import split_indices

    manifest = read_manifest(clutter_data)
    train_images = len(split_indices(int(manifest["options"]["images"]), "train"))
    return [
        RunSpec("mlgsl", SAM_LABELS, images=train_images),
        RunSpec("mlgsl", SAM_LABELS, data=str(clutter_data)),
    ]


def select_runs(specs: Sequence[RunSpec], only: Sequence[str]) -> list[RunSpec]:
    """The runs of ``specs`` named in ``only`` (every run when it is empty), in table order.

    Raises:
        ExperimentError: If ``only`` names a run the experiment does not have.
    """
    if not only:
        return list(specs)
    known = [spec.name for spec in specs]
    unknown = [name for name in only if name not in known]
    if unknown:
        raise ExperimentError(
            f"no run named {', '.join(unknown)} in this experiment; its runs: {', '.join(known)}"
        )
    return [spec for spec in specs if spec.name in only]


def grid_status(
    specs: Sequence[RunSpec],
    settings: ExperimentSettings,
    seeds: Sequence[int],
    inits: Sequence[str] | None = None,
) -> list[RunStatus]:
    """Every run of a table (each seed, each initialisation) with how far it has got."""
    inits = list(inits) if inits else [settings.init]
    return [
        run_status(spec, replace(settings, seed=seed, init=init))
        for seed in seeds
        for init in inits
        for spec in specs
    ]


def status_markdown(statuses: Sequence[RunStatus]) -> str:
    """The grid's progress as a Markdown table and a closing count of runs and CPU hours.

    "simulated" is a finished run's protocol successes over attempts (a clutter-type
    protocol's successful attempts, not its removals). "stopped by" is "patience" for a
    finished run whose validation Top-1 had stopped improving, "cap" for one that reached
    its epoch cap first.
    """
    lines = [
        "| run | seed | init | state | epochs | best epoch | val Top-1 | simulated | stopped by "
        "| hours |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for status in statuses:
        top1 = "-" if status.val_top1 is None else f"{status.val_top1:.3f}"
        best = "-" if status.best_epoch is None else str(status.best_epoch)
        sim = "-" if status.sim is None else f"{status.sim[0]}/{status.sim[1]}"
        lines.append(
            f"| {status.run} | {status.seed} | {status.init} | {status.state} | "
            f"{status.epochs} | {best} | {top1} | {sim} | {status.stopped or '-'} | "
            f"{status.seconds / 3600:.2f} |"
        )
    capped = sum(s.state == RUN_STATES[0] and s.stopped == STOP_REASONS[1] for s in statuses)
    counts = ", ".join(f"{sum(s.state == state for s in statuses)} {state}" for state in RUN_STATES)
    hours = sum(s.seconds for s in statuses) / 3600
    lines.append("")
    lines.append(
        f"{len(statuses)} runs: {counts}; {capped} of the done stopped by the epoch cap; "
        f"{hours:.2f} CPU hours recorded so far"
    )
    return "\n".join(lines) + "\n"


SIZE_OPTIONS_IGNORED = ("image_size",)
"""What the two datasets of ``experiment size`` may differ in: only the image size."""


def size_grid(data: Path, size_data: Path) -> list[RunSpec]:
    """The runs of ``experiment size``: MLGSL K = 2 and ImgMSE K = 16 at two image sizes.

    The paper trains at 300 px; the tables here at 128. Both runs are trained on ``data``
    and on ``size_data``, the same scenes drawn at another image size (a dataset made with
    the same options and seed but ``--image-size``), and each is evaluated on the protocol
    at its own images' size, so that the two sizes' verdicts can be set side by side. Each
    run names its dataset (``-data_<folder>``), so none shares a folder with ``labels``.

    Raises:
        ExperimentError: If the datasets differ in anything but the image size, or not in it.
    """
    mine, other = read_manifest(data)["options"], read_manifest(size_data)["options"]
    differ = sorted(
        key
        for key in set(mine) | set(other)
        if key not in SIZE_OPTIONS_IGNORED and mine.get(key) != other.get(key)
    )
    if differ:
        raise ExperimentError(
            f"{data} and {size_data} must be the same scenes at two image sizes; they also "
            f"differ in {', '.join(differ)}"
        )
    if mine.get("image_size") == other.get("image_size"):
        raise ExperimentError(f"{data} and {size_data} have the same image size")
    # Both on their own dataset: run folders apart from those of labels on --data.
    pairs = (("mlgsl", SAM_LABELS), ("imgmse", DENSE_LABELS))
    return [RunSpec(loss, k, data=str(folder)) for folder in (data, size_data) for loss, k in pairs]


def run_table(
    specs: Sequence[RunSpec],
    settings: ExperimentSettings,
    table: Path,
    command: str,
    progress: bool = True,
    seeds: Sequence[int] | None = None,
    inits: Sequence[str] | None = None,
    executor: Executor | None = None,
    done_only: bool = False,
) -> list[dict]:
    """Run (or reuse) every run, write ``table`` row by row and the command beside it.

    Args:
        specs: The runs, in table order.
        settings: What the runs share.
        table: CSV path.
        command: The command line, written to ``<table stem>.command``.
        progress: Show a progress bar.
        seeds: Repeat the runs with each seed, one block of rows per seed (default: the
            settings' seed only); ``<table stem>.summary.csv`` gets each run's mean and
            standard deviation over them.
        inits: Repeat the runs (of each seed) with each initialisation, one block of rows
            each (default: the settings' initialisation only).
        executor: Where the runs train (None: ``settings.workers`` local processes; see
            :func:`graspbench.experiments.grid.run_grids` for Ray).
        done_only: Train nothing: the table holds the runs already done, in table order,
            and leaves out the others (:func:`left_out` names them); the claims read such
            a table while its grid is unfinished.

    Raises:
        ExperimentError: If ``done_only`` and no run of the table is done (nothing is
            written), or as :func:`graspbench.experiments.grid.run_grids`.
    """
    seeds = list(seeds) if seeds else [settings.seed]
    inits = list(inits) if inits else [settings.init]
    blocks = [replace(settings, seed=seed, init=init) for seed in seeds for init in inits]
    grid: Iterable[dict] = run_grids(specs, blocks, progress, executor, done_only=done_only)
    if done_only:
        grid = list(grid)  # cached rows only, read at once: no table is opened for none
        if not grid:
            raise ExperimentError("no run of this table is done yet; nothing written")
    rows = write_rows(table, ROW_COLUMNS, grid)
    write_rows(summary_path(table), SUMMARY_COLUMNS, summary_rows(rows))
    write_command(table, command)
    return rows


def left_out(
    specs: Sequence[RunSpec],
    seeds: Sequence[int],
    inits: Sequence[str],
    rows: Sequence[dict],
) -> list[str]:
    """The runs of a table missing from its ``rows`` (a ``done_only`` table), in table order.

    Each is "<run> s<seed>", followed by its initialisation where the table has several.
    """
    written = {(row["run"], int(row["seed"]), row["init"]) for row in rows}
    return [
        f"{spec.name} s{seed}" + (f" ({init})" if len(inits) > 1 else "")
        for seed in seeds
        for init in inits
        for spec in specs
        if (spec.name, seed, init) not in written
    ]


def summary_path(table: Path) -> Path:
    """``<table stem>.summary.csv``: the table's mean and sd over seeds, one row per run."""
    return Path(table).with_suffix(".summary.csv")


def write_command(table: Path, command: str) -> Path:
    """Write ``<table stem>.command``: the command line that made the table."""
    path = Path(table).with_suffix(".command")
    path.write_text(command + "\n")
    return path


def _by_k(rows: Sequence[dict], column: str) -> tuple[list[int], list[float], list[list]]:
    """K values, the mean of ``column`` over the seeds at each K, and each seed's values."""
    ks = sorted({int(r["labels_per_image"]) for r in rows})
    values = [[float(r[column]) for r in rows if int(r["labels_per_image"]) == k] for k in ks]
    return ks, [mean(v) for v in values], values


def _seeds_per_k(rows: Sequence[dict]) -> list[int]:
    """The distinct numbers of seeds behind a series' K values, smallest first."""
    ks = {_k(r) for r in rows}
    return sorted({len({r["seed"] for r in rows if _k(r) == k}) for k in ks})


def series_label(label: str, rows: Sequence[dict]) -> str:
    """A plotted series' legend entry: ``label`` and how many seeds each K's point averages.

    A series of one seed at each K (or of no rows) keeps ``label`` alone. One whose K values
    have different numbers of seeds (a grid still training) says the range, for example
    "mean of 1-3 seeds".
    """
    counts = _seeds_per_k(rows)
    if not counts or counts[-1] == 1:
        return label
    seeds = str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    return f"{label}, mean of {seeds} seeds"


def _draw(offline, sim, rows: Sequence[dict], colour: str, line: str, label: str) -> None:
    """One loss and training-set size: mean lines over seeds, each seed as a dot."""
    several = _seeds_per_k(rows)[-1] > 1
    label = series_label(label, rows)
    for axis, column in ((offline, "top1"), (sim, "sim_success_rate")):
        ks, means, each = _by_k(rows, column)
        small = line == SMALL_SET
        axis.plot(
            ks,
            means,
            linestyle="none" if small else line,
            color=colour,
            marker="s" if small else "o",
            fillstyle="none" if small else "full",
            label=label,
        )
        if several:
            for k, values in zip(ks, each, strict=True):
                axis.plot([k] * len(values), values, ".", color=colour, alpha=0.5)
    if not several:  # one seed at each K: the Wilson interval of the simulated rate
        ks, means, _ = _by_k(rows, "sim_success_rate")
        low = [float(r["sim_ci_low"]) for r in sorted(rows, key=_k)]
        high = [float(r["sim_ci_high"]) for r in sorted(rows, key=_k)]
        sim.errorbar(
            ks,
            means,
            yerr=[
                [m - lo for m, lo in zip(means, low, strict=True)],
                [hi - m for m, hi in zip(means, high, strict=True)],
            ],
            fmt="none",
            ecolor=colour,
            capsize=3,
        )


def _k(row: dict) -> int:
    return int(row["labels_per_image"])


def plot_labels(rows: Sequence[dict], out: Path) -> Path | None:
    """Draw offline Top-1 and simulated success against K for MLGSL and ImgMSE (PNG).

    Rows of the full training set give the lines; the small-dataset runs are open squares
    at their K. With several seeds the lines are the means and each seed is a dot; with one
    seed, simulated success carries its Wilson 95 % interval. Rows of neither loss (a table
    of ``--only`` other runs) draw nothing: None.
    """
    rows = [r for r in rows if r["loss"] in PLOT_LOSSES]
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (offline, sim) = plt.subplots(1, 2, figsize=(10, 4.5), layout="constrained")
    full = max(int(r["images"]) for r in rows)
    styles = {"mlgsl": ("tab:red", "-", "MLGSL"), "imgmse": ("tab:blue", "--", "ImgMSE")}
    for loss, (colour, line, label) in styles.items():
        for images in sorted({int(r["images"]) for r in rows if r["loss"] == loss}):
            mine = [r for r in rows if r["loss"] == loss and int(r["images"]) == images]
            _draw(
                offline,
                sim,
                mine,
                colour,
                line if images == full else SMALL_SET,
                f"{label}, {images} images",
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
    handles, labels = offline.get_legend_handles_labels()
    # Two columns: four entries in one row ran past the figure's edges.
    figure.legend(handles, labels, loc="outside lower center", ncol=LEGEND_COLUMNS, fontsize=8)
    ran = sorted({int(r["epochs"]) for r in rows})
    epochs = str(ran[0]) if len(ran) == 1 else f"{ran[0]}-{ran[-1]}"
    figure.suptitle(f"Data efficiency: the paper's FCN, {epochs} epochs per run")
    out = Path(out)
    figure.savefig(out, dpi=120)
    plt.close(figure)
    return out
