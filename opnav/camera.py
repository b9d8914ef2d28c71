"""Pinhole camera with optional Brown–Conrady distortion.

Conventions (used everywhere in opnav):

- pixel (u, v) = (column, row); the centre of the top-left pixel is (0, 0), so a
  W×H image spans u ∈ [-0.5, W-0.5] and its geometric centre is ((W-1)/2, (H-1)/2);
- camera frame: +z along the boresight, +x along +u, +y along +v;
- arrays of points are (N, 2) pixels or (N, 3) vectors, float64.

The projection is u = fx·x_d + cx, v = fy·y_d + cy where (x_d, y_d) are the
distorted normalised coordinates of the ray (x/z, y/z).  Distortion uses the
OpenCV/Brown–Conrady coefficients (k1, k2, p1, p2, k3); the inverse is a
vectorised Newton solve.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


MAX_SIDE_PX = 65536
"""Largest image side a camera may have, px."""
MAX_FOCAL_PX = 1e9
"""Largest focal length, px (an IFOV of 1 nrad)."""


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics in pixels and the image size.

    Parameters
    ----------
    fx, fy : float
        Focal lengths, px.
    cx, cy : float
        Principal point, px, in the (u, v) convention above.
    width, height : int
        Image size, px.
    dist : tuple of 5 floats
        Brown–Conrady (k1, k2, p1, p2, k3), OpenCV order; zeros for none.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not np.isfinite(value):
                raise ValueError(f"Camera.{name} must be a finite number, got {value!r}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 < value <= MAX_SIDE_PX:
                raise ValueError(f"Camera.{name} must be an integer in [1, {MAX_SIDE_PX}] px, got {value!r}")
        # a focal length below half the image over tan 85° is a field of view beyond 170°; above 1e9 px nothing is seen
        f_min = 0.5 * max(self.width, self.height) / np.tan(np.radians(85.0))
        for name in ("fx", "fy"):
            value = float(getattr(self, name))
            if not f_min <= value <= MAX_FOCAL_PX:
                raise ValueError(f"Camera.{name} must be in [{f_min:.4g}, {MAX_FOCAL_PX:g}] px for a {self.width}x{self.height} "
                                 f"image (field of view below 170°), got {value!r}")
        for name, side in (("cx", self.width), ("cy", self.height)):  # the principal point within ten image sides
            value = float(getattr(self, name))
            if not -10 * side <= value <= 11 * side:
                raise ValueError(f"Camera.{name} must be in [{-10 * side}, {11 * side}] px (within ten image sides of "
                                 f"the {side} px image), got {value!r}")
        dist = self.dist
        if isinstance(dist, (str, bytes)) or not hasattr(dist, "__len__") or len(dist) != 5 or not all(
                isinstance(d, (int, float, np.integer, np.floating)) and not isinstance(d, bool) and np.isfinite(d) for d in dist):
            raise ValueError(f"Camera.dist must be 5 finite numbers (k1, k2, p1, p2, k3), got {dist!r}")
        object.__setattr__(self, "dist", tuple(float(d) for d in dist))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @classmethod
    def from_fov(cls, fov_rad: float, width: int, height: int | None = None) -> Camera:
        """Square-pixel camera with horizontal field of view ``fov_rad``, centred principal point."""
        height = width if height is None else height
        f = 0.5 * width / np.tan(0.5 * fov_rad)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    @property
    def K(self) -> F64:
        """Intrinsic matrix (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def K_inv(self) -> F64:
        return np.array(
            [
                [1.0 / self.fx, 0.0, -self.cx / self.fx],
                [0.0, 1.0 / self.fy, -self.cy / self.fy],
                [0.0, 0.0, 1.0],
            ]
        )

    @property
    def has_distortion(self) -> bool:
        return any(d != 0.0 for d in self.dist)

    @property
    def ifov_rad(self) -> float:
        """Angular size of one pixel at the boresight (geometric mean of both axes), rad."""
        return float(1.0 / np.sqrt(self.fx * self.fy))

    def distort(self, xn: ArrayLike) -> F64:
        """Apply Brown–Conrady distortion to normalised coordinates (N, 2)."""
        xn = np.asarray(xn, dtype=np.float64)
        if not self.has_distortion:
            return xn.copy()
        k1, k2, p1, p2, k3 = self.dist
        x, y = xn[..., 0], xn[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def undistort(self, xd: ArrayLike, *, tol: float = 1e-15, max_iter: int = 50) -> F64:
        """Invert :meth:`distort` by Newton iterations (vectorised), normalised coordinates (N, 2)."""
        xd = np.asarray(xd, dtype=np.float64)
        if not self.has_distortion:
            return xd.copy()
        k1, k2, p1, p2, k3 = self.dist
        xn = xd.copy()
        for _ in range(max_iter):
            x, y = xn[..., 0], xn[..., 1]
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
            res = self.distort(xn) - xd
            j11 = radial + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x
            j12 = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
            j21 = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
            j22 = radial + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x
            det = j11 * j22 - j12 * j21
            dx = (j22 * res[..., 0] - j12 * res[..., 1]) / det
            dy = (-j21 * res[..., 0] + j11 * res[..., 1]) / det
            xn = xn - np.stack([dx, dy], axis=-1)
            if np.all(np.abs(res) < tol):
                break
        return xn

    def project(self, points_cam: ArrayLike) -> F64:
        """Project camera-frame points or directions (N, 3) to pixels (N, 2). Points need z > 0."""
        p = np.asarray(points_cam, dtype=np.float64)
        xn = p[..., :2] / p[..., 2:3]
        xd = self.distort(xn)
        return np.stack([self.fx * xd[..., 0] + self.cx, self.fy * xd[..., 1] + self.cy], axis=-1)

    def pixel_to_ray(self, uv: ArrayLike) -> F64:
        """Unit line-of-sight rays (N, 3) in the camera frame through pixels (N, 2)."""
        uv = np.asarray(uv, dtype=np.float64)
        xd = np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], axis=-1)
        xn = self.undistort(xd)
        rays = np.concatenate([xn, np.ones(xn.shape[:-1] + (1,))], axis=-1)
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)

    def in_image(self, uv: ArrayLike, *, margin: float = 0.0) -> NDArray[np.bool_]:
        """True for pixels inside the image extent [-0.5, W-0.5] × [-0.5, H-0.5] shrunk by ``margin``."""
        uv = np.asarray(uv, dtype=np.float64)
        lo = -0.5 + margin
        return (
            (uv[..., 0] >= lo)
            & (uv[..., 0] <= self.width - 0.5 - margin)
            & (uv[..., 1] >= lo)
            & (uv[..., 1] <= self.height - 0.5 - margin)
        )

    def to_dict(self) -> dict:
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "dist": list(self.dist),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        """A camera from its ``to_dict`` description; ValueError naming a missing or wrong key."""
        missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in d]
        if missing:
            raise ValueError(f"camera description is missing key {missing[0]!r}")
        dist = d.get("dist", (0.0,) * 5)
        return cls(d["fx"], d["fy"], d["cx"], d["cy"], d["width"], d["height"],
                   dist if isinstance(dist, (list, tuple)) else dist)
