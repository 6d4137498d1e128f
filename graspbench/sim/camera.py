"""A pinhole depth camera: intrinsics, pose, rendering, noise, projection and deprojection.

Conventions (OpenCV): pixel (u, v) is (column, row), pixel centres at integer
coordinates, the camera frame has +x right, +y down and +z along the optical axis.
Depth is the metric z-distance along the optical axis (m), not the ray length.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

DEFAULT_IMAGE_SIZE_PX = 128
"""Default square image side (px): small enough for a GG-CNN2-sized network to plan inside
the paper's 21 ms per grasp on a CPU (docs/performance.md)."""
DEFAULT_CAMERA_HEIGHT_M = 0.5
"""Height of the top-down camera's optical centre above the table top (m)."""
DEFAULT_VIEW_SIZE_M = 0.32
"""Side of the square the default camera sees on the table top (m): the 0.3 m workspace
plus a margin, at every resolution."""
NEAR_M = 0.1
"""Near clipping plane (m); a depth at or below it is no reading (dropout reads 0)."""
FAR_M = 1.0
"""Far clipping plane (m), also the largest depth value returned."""
INPAINT_RADIUS_PX = 1
"""Neighbourhood radius of the inpainting that fills dropped pixels (px)."""


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels.

    Attributes:
        width: Image width (px).
        height: Image height (px).
        fx: Focal length along u (px).
        fy: Focal length along v (px).
        cx: Principal point u (px, pixel centres at integers).
        cy: Principal point v (px).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def for_view(
        cls,
        width: int = DEFAULT_IMAGE_SIZE_PX,
        height: int | None = None,
        view_size_m: float = DEFAULT_VIEW_SIZE_M,
        distance_m: float = DEFAULT_CAMERA_HEIGHT_M,
    ) -> CameraIntrinsics:
        """Intrinsics whose image spans at least ``view_size_m`` both ways at ``distance_m``.

        Args:
            width: Image width (px).
            height: Image height (px); defaults to ``width``.
            view_size_m: Side of the viewed square on a plane at ``distance_m`` (m).
            distance_m: Distance of that plane along the optical axis (m).
        """
        height = width if height is None else height
        if width < 2 or height < 2:
            raise ValueError(f"image size must be at least 2x2 px, got {width}x{height}")
        f = min(width, height) * distance_m / view_size_m
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def as_dict(self) -> dict[str, float]:
        """Plain-number form, e.g. for ``info`` dictionaries and dataset manifests."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
        }


def top_down_pose(height_m: float = DEFAULT_CAMERA_HEIGHT_M) -> np.ndarray:
    """Camera-to-world transform (4x4) of a camera above the origin looking straight down.

    Image u grows with world +x and v with world -y, so an angle measured anticlockwise in
    the image is the same angle anticlockwise about world +z seen from above.
    """
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = [0.0, 0.0, height_m]
    return pose


@dataclass(frozen=True)
class DepthNoise:
    """Depth noise of a real stereo/structured-light sensor, applied after rendering.

    Gaussian noise is added to every pixel, a random share of pixels drops out (reads 0),
    and, if ``inpaint`` is set, the dropped pixels are filled with OpenCV inpainting as the
    MLGSL and GG-CNN pipelines do for real cameras.

    Attributes:
        sigma_m: Standard deviation of the additive Gaussian noise (m).
        dropout: Probability that a pixel has no reading.
        inpaint: Fill dropped pixels by inpainting; otherwise they stay 0.
    """

    sigma_m: float = 0.001
    dropout: float = 0.005
    inpaint: bool = True

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Return a noisy copy of a depth image (m), drawing from ``rng`` only."""
        noisy = depth + rng.normal(0.0, self.sigma_m, size=depth.shape)
        missing = rng.random(depth.shape) < self.dropout
        noisy[missing] = 0.0
        noisy = np.clip(noisy, 0.0, FAR_M).astype(np.float32)
        if self.inpaint and missing.any():
            noisy = inpaint_depth(noisy, missing)
        return noisy


def inpaint_depth(depth: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """Fill the ``missing`` pixels of a depth image (m) with OpenCV's Navier-Stokes inpainting."""
    scale = float(depth.max()) or 1.0
    mask = missing.astype(np.uint8)
    # OpenCV inpaints float32 images best when they are normalised to [0, 1].
    filled = cv2.inpaint(
        (depth / scale).astype(np.float32), mask, INPAINT_RADIUS_PX, cv2.INPAINT_NS
    )
    return (filled * scale).astype(np.float32)


@dataclass
class RenderedImage:
    """One camera frame.

    Attributes:
        depth: Metric depth along the optical axis, (H, W) float32, metres.
        rgb: Colour image, (H, W, 3) uint8.
        segmentation: PyBullet body id per pixel, (H, W) int32; -1 where nothing was hit.
    """

    depth: np.ndarray
    rgb: np.ndarray
    segmentation: np.ndarray


class Camera:
    """A pinhole camera with a fixed pose in the world.

    Args:
        intrinsics: Pixel intrinsics.
        pose: 4x4 camera-to-world transform, OpenCV camera axes (defaults to a top-down
            camera ``DEFAULT_CAMERA_HEIGHT_M`` above the origin).
    """

    def __init__(self, intrinsics: CameraIntrinsics, pose: np.ndarray | None = None) -> None:
        self.intrinsics = intrinsics
        self.pose = top_down_pose() if pose is None else np.asarray(pose, dtype=float)
        self._world_to_camera = np.linalg.inv(self.pose)
        self._view_matrix = self._gl_view_matrix()
        self._projection_matrix = self._gl_projection_matrix()

    def _gl_view_matrix(self) -> list[float]:
        # OpenGL cameras look along -z with +y up: flip OpenCV's y and z axes.
        world_to_gl = np.diag([1.0, -1.0, -1.0, 1.0]) @ self._world_to_camera
        return world_to_gl.T.reshape(-1).tolist()

    def _gl_projection_matrix(self) -> list[float]:
        k = self.intrinsics
        w, h, n, f = k.width, k.height, NEAR_M, FAR_M
        # Offsets measured against TinyRenderer's rasteriser: with these, the first pixel
        # covered by an edge lies within one pixel past the edge's projection, in u and v.
        proj = np.array(
            [
                [2 * k.fx / w, 0.0, 1 - 2 * k.cx / w, 0.0],
                [0.0, 2 * k.fy / h, 2 * (k.cy + 1) / h - 1, 0.0],
                [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )
        return proj.T.reshape(-1).tolist()

    def render(self, client: BulletClient) -> RenderedImage:
        """Render depth (m), colour and segmentation with the TinyRenderer (works headless)."""
        k = self.intrinsics
        _, _, rgba, zbuffer, seg = client.getCameraImage(
            k.width,
            k.height,
            viewMatrix=self._view_matrix,
            projectionMatrix=self._projection_matrix,
            renderer=pybullet.ER_TINY_RENDERER,
        )
        zbuffer = np.asarray(zbuffer, dtype=np.float64).reshape(k.height, k.width)
        depth = FAR_M * NEAR_M / (FAR_M - (FAR_M - NEAR_M) * zbuffer)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(k.height, k.width, 4)[..., :3]
        segmentation = np.asarray(seg, dtype=np.int32).reshape(k.height, k.width)
        return RenderedImage(depth.astype(np.float32), np.ascontiguousarray(rgb), segmentation)

    def deproject(self, u, v, depth) -> np.ndarray:
        """World-frame points (m) of pixels ``(u, v)`` seen at ``depth`` (m).

        Accepts scalars or arrays of one shape; returns an array of shape (..., 3).
        """
        k = self.intrinsics
        u, v, depth = np.broadcast_arrays(
            np.asarray(u, float), np.asarray(v, float), np.asarray(depth, float)
        )
        camera_points = np.stack(
            [(u - k.cx) / k.fx * depth, (v - k.cy) / k.fy * depth, depth], axis=-1
        )
        return camera_points @ self.pose[:3, :3].T + self.pose[:3, 3]

    def project(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates ``(u, v)`` (px) and depth (m) of world-frame points (..., 3)."""
        points = np.asarray(points, dtype=float)
        camera_points = points @ self._world_to_camera[:3, :3].T + self._world_to_camera[:3, 3]
        depth = camera_points[..., 2]
        k = self.intrinsics
        u = k.fx * camera_points[..., 0] / depth + k.cx
        v = k.fy * camera_points[..., 1] / depth + k.cy
        return u, v, depth

    def pixel_index(self, u: float, v: float) -> tuple[int, int]:
        """The (row, col) of the pixel nearest to ``(u, v)`` (px), clipped to the image."""
        k = self.intrinsics
        col = int(np.clip(round(u), 0, k.width - 1))
        row = int(np.clip(round(v), 0, k.height - 1))
        return row, col

    @staticmethod
    def reads(depth: float) -> bool:
        """True if a depth value (m) is a reading: inside (NEAR_M, FAR_M), not a dropout."""
        return NEAR_M < depth < FAR_M

    def metres_per_pixel(self, depth: float) -> float:
        """Size of one pixel (m) on a fronto-parallel plane at ``depth`` (m)."""
        return depth / self.intrinsics.fx

    @property
    def position(self) -> np.ndarray:
        """Optical centre in the world frame (m)."""
        return self.pose[:3, 3].copy()

    @property
    def optical_axis(self) -> np.ndarray:
        """Unit viewing direction (camera +z) in the world frame."""
        return self.pose[:3, 2].copy()
