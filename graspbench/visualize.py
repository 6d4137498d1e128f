"""``graspbench show``: what a planner sees and proposes, as one PNG.

Three titled panels side by side, each magnified, under a header naming the planner, the
scene, its seed and its objects: the depth image (near is bright, its range in metres), the
planner's quality map as a heatmap over the depth (for planners that have one) with its
colour bar, and the depth with the planner's best grasps drawn as rectangles (closing axis
in the strong colour, best grasp thickest, ranks numbered).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from graspbench.grasp import Grasp

MAGNIFICATION = 4
"""Each image pixel becomes this many output pixels per side."""
HEATMAP_WEIGHT = 0.6
"""Share of the heatmap colour in the quality panel (the rest is the depth)."""
GRASP_COLOURS_BGR = ((0, 0, 255), (0, 165, 255), (0, 255, 255), (0, 255, 0), (255, 128, 0))
"""Rectangle colours by rank (best first): red, orange, yellow, green, blue."""
PANEL_GAP_PX = 4
HEADER_PX = 24
"""Height of the title line (px)."""
CAPTION_PX = 18
"""Height of a panel title or a colour-bar label line (px)."""
COLOUR_BAR_PX = 10
"""Height of the quality map's colour bar (px)."""


def depth_panel(depth: np.ndarray) -> np.ndarray:
    """Depth (m) as a BGR image, near bright, stretched over the image's range."""
    near, far = float(depth.min()), float(depth.max())
    scaled = (far - depth) / max(far - near, 1e-6)
    grey = np.clip(scaled * 255.0, 0, 255).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


def quality_panel(depth: np.ndarray, quality: np.ndarray | None) -> np.ndarray:
    """The quality map (scaled to its own maximum) as a jet heatmap over the depth."""
    base = depth_panel(depth)
    if quality is None:
        return base
    peak = float(quality.max())
    scaled = np.clip(quality / peak if peak > 0 else quality, 0.0, 1.0)
    heat = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_JET)
    return cv2.addWeighted(heat, HEATMAP_WEIGHT, base, 1.0 - HEATMAP_WEIGHT, 0.0)


def draw_grasps(image: np.ndarray, grasps: list[Grasp], scale: int) -> np.ndarray:
    """Draw grasp rectangles (best first) on a magnified BGR image."""
    out = image.copy()
    for rank in reversed(range(len(grasps))):
        grasp = grasps[rank]
        colour = GRASP_COLOURS_BGR[rank % len(GRASP_COLOURS_BGR)]
        corners = (grasp.rectangle() + 0.5) * scale
        points = np.round(corners).astype(np.int32)
        thickness = 2 if rank == 0 else 1
        cv2.polylines(out, [points], isClosed=True, color=colour, thickness=thickness)
        # The jaws: the two rectangle sides across the closing axis.
        for a, b in ((0, 1), (2, 3)):
            cv2.line(out, tuple(points[a]), tuple(points[b]), colour, thickness + 1)
        centre = (int(round((grasp.u + 0.5) * scale)), int(round((grasp.v + 0.5) * scale)))
        cv2.putText(
            out, str(rank + 1), centre, cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA
        )
    return out


def _caption(width: int, text: str, height: int = CAPTION_PX) -> np.ndarray:
    strip = np.full((height, width, 3), 255, np.uint8)
    cv2.putText(
        strip, text, (4, height - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA
    )
    return strip


def colour_bar(width: int, peak: float) -> np.ndarray:
    """The heatmap's colour scale, 0 to ``peak`` left to right, with its two ends labelled."""
    ramp = np.tile(np.linspace(0, 255, width).astype(np.uint8), (COLOUR_BAR_PX, 1))
    bar = cv2.applyColorMap(ramp, cv2.COLORMAP_JET)
    labels = np.full((CAPTION_PX, width, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(labels, "Q 0", (2, CAPTION_PX - 6), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    text = f"{peak:.2f}"
    (text_width, _), _ = cv2.getTextSize(text, font, 0.4, 1)
    cv2.putText(
        labels, text, (width - text_width - 2, CAPTION_PX - 6), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA
    )
    return np.concatenate([bar, labels], axis=0)


def compose(
    depth: np.ndarray,
    quality: np.ndarray | None,
    grasps: list[Grasp],
    title: str,
    subtitle: str = "",
) -> np.ndarray:
    """The three panels side by side, titled, with the quality map's colour bar (BGR, uint8).

    Args:
        depth: Depth image (H, W), metres.
        quality: The planner's quality map (H, W), or None for planners without one.
        grasps: The planner's grasps, best first.
        title: First header line (planner, scene, seed).
        subtitle: Second header line (the objects in the scene).
    """
    scale = MAGNIFICATION
    size = (depth.shape[1] * scale, depth.shape[0] * scale)

    def big(panel: np.ndarray) -> np.ndarray:
        return cv2.resize(panel, size, interpolation=cv2.INTER_NEAREST)

    near, far = float(depth.min()), float(depth.max())
    names = [
        f"depth, near bright ({near:.3f}-{far:.3f} m)",
        "quality map Q and the best grasp" if quality is not None else "no quality map",
        f"best {len(grasps)} grasps (1 = best)",
    ]
    panels = [
        big(depth_panel(depth)),
        draw_grasps(big(quality_panel(depth, quality)), grasps[:1], scale),
        draw_grasps(big(depth_panel(depth)), grasps, scale),
    ]
    blank = np.full((COLOUR_BAR_PX + CAPTION_PX, size[0], 3), 255, np.uint8)
    below = [
        blank,
        colour_bar(size[0], float(quality.max())) if quality is not None else blank,
        blank,
    ]
    columns = [
        np.concatenate([_caption(size[0], name), panel, under], axis=0)
        for name, panel, under in zip(names, panels, below, strict=True)
    ]
    gap = np.full((columns[0].shape[0], PANEL_GAP_PX, 3), 255, np.uint8)
    row = np.concatenate([columns[0], gap, columns[1], gap, columns[2]], axis=1)
    header = [_caption(row.shape[1], title, HEADER_PX)]
    if subtitle:
        header.append(_caption(row.shape[1], subtitle))
    return np.concatenate([*header, row], axis=0)


def show(
    planner_name: str,
    objects: str,
    seed: int,
    out: Path,
    scene: str = "isolated",
    num_objects: int = 1,
    image_size: int | None = None,
    planner_options: dict | None = None,
) -> list[Grasp]:
    """Render the picture of one scene and the planner's grasps; the grasps, best first."""
    from graspbench.envs.planar_grasp import PlanarGraspEnv
    from graspbench.planners import Observation, load_planner
    from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX

    planner = load_planner(planner_name, planner_options)
    env = PlanarGraspEnv(
        objects=objects,
        scene=scene,
        num_objects=num_objects,
        image_size=image_size or DEFAULT_IMAGE_SIZE_PX,
    )
    try:
        obs, info = env.reset(seed=seed)
    finally:
        env.close()
    depth = obs["depth"]
    observation = Observation(depth=depth, intrinsics=info["intrinsics"])
    rng = np.random.default_rng(seed)
    grasps = planner.plan(observation, rng)
    maps_of = getattr(planner, "maps", None)
    maps = maps_of(depth) if callable(maps_of) else None
    title = f"{planner_name}  {objects}/{scene}  seed {seed}  best q {grasps[0].quality:.2f}"
    names = ", ".join(obj["name"] for obj in info["objects"])
    image = compose(
        depth, None if maps is None else maps.quality, grasps, title, f"objects: {names}"
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), image):
        raise OSError(f"cannot write {out} (use a .png name in a writable folder)")
    return grasps
