"""Grasp representations: the paper's image-space grasp, its world-frame twin, rectangles, IoU.

An image-space grasp is g = (p, phi, w) as MLGSL defines it: a centre pixel p = (u, v)
(column, row; px), an angle phi in [-pi/2, pi/2] (rad) of the closing axis in the image
plane, measured anticlockwise as the image is viewed (from +u towards -v), and an opening
width w in [0, 150] px, plus a quality q in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from graspbench.sim.camera import Camera

MAX_WIDTH_PX = 150.0
"""Largest image-space grasp width (px), as in the paper; also the width normaliser."""
ANGLE_TOLERANCE_RAD = 1e-9
"""Rounding slack allowed on the [-pi/2, pi/2] angle range."""
JAW_SIZE_FRACTION = 0.5
"""Rectangle side across the closing axis, as a fraction of the width (Cornell/Jacquard)."""


def wrap_angle(angle: float) -> float:
    """Wrap an angle (rad) to [-pi/2, pi/2): a parallel-jaw grasp is symmetric under pi."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def angle_difference(a: float, b: float) -> float:
    """Smallest difference (rad, in [0, pi/2]) between two grasp angles, modulo pi."""
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


@dataclass(frozen=True)
class Grasp:
    """An image-space planar grasp.

    Attributes:
        u: Centre column (px).
        v: Centre row (px).
        angle: Closing-axis angle phi (rad, [-pi/2, pi/2]), anticlockwise in the image.
        width: Opening width w (px, [0, MAX_WIDTH_PX]).
        quality: Predicted or labelled success quality q in [0, 1].
    """

    u: float
    v: float
    angle: float
    width: float
    quality: float = 1.0

    def __post_init__(self) -> None:
        values = (self.u, self.v, self.angle, self.width, self.quality)
        if not all(math.isfinite(x) for x in values):
            raise ValueError(f"grasp has a non-finite value: {self}")
        if (
            not -math.pi / 2 - ANGLE_TOLERANCE_RAD
            <= self.angle
            <= math.pi / 2 + ANGLE_TOLERANCE_RAD
        ):
            raise ValueError(f"grasp angle {self.angle} rad is outside [-pi/2, pi/2]")
        if not 0.0 <= self.width <= MAX_WIDTH_PX:
            raise ValueError(f"grasp width {self.width} px is outside [0, {MAX_WIDTH_PX}]")
        if not 0.0 <= self.quality <= 1.0:
            raise ValueError(f"grasp quality {self.quality} is outside [0, 1]")

    @property
    def pixel(self) -> tuple[int, int]:
        """The centre as integer (u, v), rounded to the nearest pixel."""
        return int(round(self.u)), int(round(self.v))

    @property
    def axis(self) -> np.ndarray:
        """Unit closing direction in (u, v) pixel coordinates (v grows downwards)."""
        return np.array([math.cos(self.angle), -math.sin(self.angle)])

    def rectangle(self, jaw_size: float | None = None) -> np.ndarray:
        """The grasp rectangle's four corners (4, 2) in (u, v) px.

        Args:
            jaw_size: Side across the closing axis (px); defaults to
                ``JAW_SIZE_FRACTION * width``.
        """
        jaw = self.width * JAW_SIZE_FRACTION if jaw_size is None else jaw_size
        along = self.axis * self.width / 2
        across = np.array([-along[1], along[0]]) / max(self.width, 1e-12) * jaw
        centre = np.array([self.u, self.v])
        return np.array(
            [
                centre + along + across,
                centre - along + across,
                centre - along - across,
                centre + along - across,
            ]
        )

    def as_dict(self) -> dict[str, float]:
        """Plain-number form."""
        return asdict(self)


@dataclass(frozen=True)
class WorldGrasp:
    """A top-down grasp in the world frame.

    Attributes:
        position: Grasp point (3,) in the world frame (m): where the fingertips' midpoint is
            aimed, before the approach offset below the surface.
        yaw: Closing-axis angle about world +z (rad), anticlockwise seen from above.
        opening: Finger opening (m).
    """

    position: np.ndarray
    yaw: float
    opening: float


def grasp_to_world(grasp: Grasp, camera: Camera, depth_m: float) -> WorldGrasp:
    """Lift an image-space grasp into the world through a camera.

    The two jaw tips ``width / 2`` px either side of the centre are deprojected at the
    centre's depth; their midpoint, direction and distance give the world grasp.

    Args:
        grasp: Image-space grasp.
        camera: The camera the grasp's image came from.
        depth_m: Depth (m, along the optical axis) at the grasp centre.
    """
    half = grasp.axis * grasp.width / 2
    ends = np.array([[grasp.u, grasp.v] + half, [grasp.u, grasp.v] - half])
    tips = camera.deproject(ends[:, 0], ends[:, 1], depth_m)
    centre = camera.deproject(grasp.u, grasp.v, depth_m)
    delta = tips[0] - tips[1]
    if grasp.width > 0:
        yaw = math.atan2(delta[1], delta[0])
    else:
        # A zero-width grasp has no tips; its axis is the image axis mapped to the world.
        u, v = np.array([grasp.u, grasp.v]) + grasp.axis
        far = camera.deproject(u, v, depth_m)
        yaw = math.atan2(far[1] - centre[1], far[0] - centre[0])
    return WorldGrasp(position=centre, yaw=wrap_angle(yaw), opening=float(np.linalg.norm(delta)))


def lift_grasp(grasp: Grasp, depth_image: np.ndarray, camera: Camera) -> WorldGrasp | None:
    """Lift an image-space grasp into the world with the depth read at its centre pixel.

    This is how the benchmark executes a planner's grasp: the depth is the one the planner
    observed (noise included), read at the nearest pixel.

    Args:
        grasp: Image-space grasp.
        depth_image: The observed depth image (H, W), metres along the optical axis.
        camera: The camera the image came from.

    Returns:
        The world grasp, or None where the centre pixel has no depth reading.
    """
    row, col = camera.pixel_index(grasp.u, grasp.v)
    depth = float(depth_image[row, col])
    if not camera.reads(depth):
        return None
    return grasp_to_world(grasp, camera, depth)


def world_to_grasp(world: WorldGrasp, camera: Camera, quality: float = 1.0) -> Grasp:
    """Project a world grasp into a camera's image (inverse of :func:`grasp_to_world`).

    Raises:
        ValueError: If the projected width exceeds ``MAX_WIDTH_PX``.
    """
    half = np.array([math.cos(world.yaw), math.sin(world.yaw), 0.0]) * world.opening / 2
    u, v, _ = camera.project(np.stack([world.position + half, world.position - half]))
    cu, cv_, _ = camera.project(world.position)
    du, dv = u[0] - u[1], v[0] - v[1]
    return Grasp(
        u=float(cu),
        v=float(cv_),
        angle=wrap_angle(math.atan2(-dv, du)),
        width=float(math.hypot(du, dv)),
        quality=quality,
    )


def _rotated_rect(grasp: Grasp, jaw_size: float | None) -> tuple:
    jaw = grasp.width * JAW_SIZE_FRACTION if jaw_size is None else jaw_size
    # OpenCV measures a RotatedRect's angle clockwise on screen (v down), in degrees.
    return ((grasp.u, grasp.v), (grasp.width, jaw), -math.degrees(grasp.angle))


def grasp_iou(a: Grasp, b: Grasp, jaw_size: float | None = None) -> float:
    """Intersection over union of two grasp rectangles (OpenCV rotated-rectangle geometry).

    Args:
        a: First grasp.
        b: Second grasp.
        jaw_size: Rectangle side across the closing axis (px), default half the width.
    """
    ra, rb = _rotated_rect(a, jaw_size), _rotated_rect(b, jaw_size)
    area_a = ra[1][0] * ra[1][1]
    area_b = rb[1][0] * rb[1][1]
    if area_a <= 0 or area_b <= 0:
        return 0.0
    status, points = cv2.rotatedRectangleIntersection(ra, rb)
    if status == cv2.INTERSECT_NONE or points is None:
        return 0.0
    inter = float(cv2.contourArea(cv2.convexHull(points.astype(np.float32))))
    return inter / (area_a + area_b - inter)


def grasps_match(
    predicted: Grasp,
    label: Grasp,
    min_iou: float = 0.25,
    max_angle: float = math.radians(30.0),
) -> bool:
    """The paper's rectangle metric: IoU >= 25 % and angle difference <= 30 degrees."""
    return (
        angle_difference(predicted.angle, label.angle) <= max_angle
        and grasp_iou(predicted, label) >= min_iou
    )
