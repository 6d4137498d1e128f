"""The EGAD picture: success per cell of a two-way object grid, as heat maps side by side.

EGAD's paper draws GG-CNN's real-robot success on its 7 x 7 grid of grasp difficulty (rows)
by shape complexity (columns); ``graspbench report --grid difficulty complexity
--grid-picture FILE.png`` draws the same for each run or ceiling given, one panel each, on
one colour scale.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspbench.outputs import replaced_on_success

PANEL_SIZE_IN = (4.2, 4.0)
"""Width and height of one panel (inches)."""
DPI = 120
COLOUR_MAP = "RdYlGn"
"""Red for cells no trial won, green for cells every trial won."""
EMPTY_CELL_RGBA = (0.85, 0.85, 0.85, 1.0)


def draw_grids(
    panels: list[tuple[str, dict[tuple[str, str], tuple[int, int]]]],
    row_key: str,
    column_key: str,
    out: Path,
) -> Path:
    """Draw one heat map per (title, ``grid_tally``) panel into a PNG.

    Each cell is coloured by its success rate and reads ``successes/attempts``; a cell
    without an object is grey. The panel title gives the pooled rate.

    Args:
        panels: Titles and tallies, drawn left to right.
        row_key: The manifest column of the grid's rows (``difficulty``).
        column_key: The manifest column of its columns (``complexity``).
        out: The PNG to write (its folder is created; replaced only once complete).

    Returns:
        ``out``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted({r for _, tally in panels for r, _ in tally} - {"all"})
    columns = sorted({c for _, tally in panels for _, c in tally} - {"all"})
    width, height = PANEL_SIZE_IN
    figure, axes = plt.subplots(
        1, len(panels), figsize=(width * len(panels), height), squeeze=False, dpi=DPI
    )
    colours = plt.get_cmap(COLOUR_MAP).with_extremes(bad=EMPTY_CELL_RGBA)
    image = None
    for axis, (title, tally) in zip(axes[0], panels, strict=True):
        rates = np.full((len(rows), len(columns)), np.nan)
        for i, r in enumerate(rows):
            for j, c in enumerate(columns):
                won, tried = tally.get((r, c), (0, 0))
                if tried:
                    rates[i, j] = won / tried
                    axis.text(j, i, f"{won}/{tried}", ha="center", va="center", fontsize=7)
        image = axis.imshow(np.ma.masked_invalid(rates), cmap=colours, vmin=0.0, vmax=1.0)
        axis.set_xticks(range(len(columns)), columns)
        axis.set_yticks(range(len(rows)), rows)
        axis.set_xlabel(column_key)
        axis.set_ylabel(row_key)
        won, tried = tally.get(("all", "all"), (0, 0))
        pooled = f"{100 * won / tried:.1f} % of {tried}" if tried else "no trials"
        axis.set_title(f"{title}\n{pooled}", fontsize=9)
    if image is not None:
        figure.colorbar(image, ax=axes[0].tolist(), shrink=0.8, label="success rate")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with replaced_on_success(out) as partial:
        figure.savefig(partial, format="png", bbox_inches="tight")
    plt.close(figure)
    return out
