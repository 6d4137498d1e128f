"""The paper's augmentation: a random rotation and zoom of a depth image and its grasp labels.

Pure numpy/OpenCV, no torch. Image frame: u (column) right, v (row) down, pixels; grasp
angles are anticlockwise as the image is displayed (see :mod:`graspbench.grasp`), so an
anticlockwise image rotation by ``theta`` adds ``theta`` to every label's angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from graspbench.grasp import MAX_WIDTH_PX

ROTATION_RANGE_RAD = (-math.pi, math.pi)
"""Rotations are drawn uniformly from this interval (labels are pi-symmetric)."""
ZOOM_RANGE = (0.85, 1.15)
"""Zoom factors are drawn uniformly from this interval (> 1 magnifies)."""


@dataclass(frozen=True)
class Transform:
    """One rotation and zoom about the image centre.

    Attributes:
        rotation: Anticlockwise rotation as displayed (rad).
        zoom: Scale factor (> 1 magnifies).
    """

    rotation: float = 0.0
    zoom: float = 1.0

    @classmethod
    def draw(cls, rng: np.random.Generator) -> Transform:
        """A random transform from the paper's augmentation ranges."""
        return cls(
            rotation=float(rng.uniform(*ROTATION_RANGE_RAD)), zoom=float(rng.uniform(*ZOOM_RANGE))
        )

    def matrix(self, height: int, width: int) -> np.ndarray:
        """The 2x3 affine map of pixel coordinates (u, v) for an image of that size (px)."""
        centre = ((width - 1) / 2.0, (height - 1) / 2.0)
        return cv2.getRotationMatrix2D(centre, math.degrees(self.rotation), self.zoom)


def wrap_half_turn(angle: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped into [-pi/2, pi/2), the range of a symmetric gripper's angle."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def transform_labels(
    labels: np.ndarray, transform: Transform, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """Map grasp labels through a transform.

    Args:
        labels: (k, 4) rows of u (px), v (px), phi (rad), w (px).
        transform: The rotation and zoom.
        height: Image rows (px).
        width: Image columns (px).

    Returns:
        The transformed labels (k, 4) and a (k,) bool mask of those whose centre is still
        inside the image (the others must not be used).
    """
    labels = np.asarray(labels, dtype=np.float32).reshape(-1, 4)
    matrix = transform.matrix(height, width)
    uv1 = np.concatenate([labels[:, :2], np.ones((len(labels), 1), np.float32)], axis=1)
    uv = uv1 @ matrix.T
    out = np.empty_like(labels)
    out[:, :2] = uv
    out[:, 2] = wrap_half_turn(labels[:, 2] + transform.rotation)
    out[:, 3] = np.clip(labels[:, 3] * transform.zoom, 0.0, MAX_WIDTH_PX)
    # A label must land on a pixel that exists: its nearest pixel index is in range.
    inside = (
        (np.rint(uv[:, 0]) >= 0)
        & (np.rint(uv[:, 0]) <= width - 1)
        & (np.rint(uv[:, 1]) >= 0)
        & (np.rint(uv[:, 1]) <= height - 1)
    )
    return out, inside


def transform_image(image: np.ndarray, transform: Transform, nearest: bool = False) -> np.ndarray:
    """Warp an (H, W) image; borders repeat the edge (the table continues).

    Args:
        image: Depth (m) or another per-pixel map.
        transform: The rotation and zoom.
        nearest: Nearest-neighbour interpolation (for label maps such as segmentation).
    """
    height, width = image.shape
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.warpAffine(
        image,
        transform.matrix(height, width),
        (width, height),
        flags=flags,
        borderMode=cv2.BORDER_REPLICATE,
    )


def augment(
    depth: np.ndarray, labels: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Transform]:
    """Rotate and zoom a depth image and its labels together by a random transform.

    Args:
        depth: (H, W) float32 depth (m).
        labels: (k, 4) u (px), v (px), phi (rad), w (px).
        rng: Draws the transform.

    Returns:
        The warped depth, the transformed labels, their inside-the-image mask, the transform.
    """
    transform = Transform.draw(rng)
    height, width = depth.shape
    new_labels, inside = transform_labels(labels, transform, height, width)
    return transform_image(depth, transform), new_labels, inside, transform
