"""Pinhole camera model and the point-feature interaction matrix (eq. 3).

Conventions: the camera frame has x right, y down, z along the optical axis (m).
Pixel coordinates (u, v) are px from the image's top-left corner; normalized
coordinates (x, y) = ((u - u0) / fx, (v - v0) / fy) are dimensionless.
A feature vector ``f`` is the flattened (u1, v1, ..., u4, v4) in px (8,).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .config import CONFIG_DIR, ConfigError, Section, load_yaml


@dataclass(frozen=True)
class Camera:
    """Intrinsics of a central-perspective camera (Table 2 or Table 5)."""

    fx_px: float
    fy_px: float
    u0_px: float
    v0_px: float
    width_px: int
    height_px: int
    name: str = "camera"

    @cached_property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.u0_px], [0.0, self.fy_px, self.v0_px], [0.0, 0.0, 1.0]])

    def project(self, c_P_m: np.ndarray) -> np.ndarray:
        """Points in the camera frame (N, 3) m -> pixels (N, 2) px. Points behind the camera give NaN."""
        P = np.asarray(c_P_m, dtype=float).reshape(-1, 3)
        z = P[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx_px * P[:, 0] / z + self.u0_px
            v = self.fy_px * P[:, 1] / z + self.v0_px
        uv = np.stack([u, v], axis=1)
        uv[z <= 0] = np.nan
        return uv

    def normalize(self, uv_px: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) -> normalized image coordinates (N, 2)."""
        uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
        return np.stack([(uv[:, 0] - self.u0_px) / self.fx_px, (uv[:, 1] - self.v0_px) / self.fy_px], axis=1)

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Normalized image coordinates (N, 2) -> pixels (N, 2)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.stack([xy[:, 0] * self.fx_px + self.u0_px, xy[:, 1] * self.fy_px + self.v0_px], axis=1)

    def border_distance_px(self, uv_px: np.ndarray) -> np.ndarray:
        """Signed distance of each point to the nearest image border (px); negative = outside."""
        uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
        d = np.minimum.reduce([uv[:, 0], uv[:, 1], self.width_px - uv[:, 0], self.height_px - uv[:, 1]])
        return np.where(np.isnan(d), -np.inf, d)

    def in_view(self, uv_px: np.ndarray, margin_px: float = 0.0) -> bool:
        return bool(np.all(self.border_distance_px(uv_px) >= margin_px))


def interaction_matrix(xy: np.ndarray, Z_m: np.ndarray) -> np.ndarray:
    """Interaction matrix of N points in normalized coordinates, (2N, 6).

    Maps the camera twist V = (v [m/s], w [rad/s]) in the camera frame to the rate of
    the normalized features: d(xy)/dt = L V.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    x, y = xy[:, 0], xy[:, 1]
    Z = np.broadcast_to(np.asarray(Z_m, dtype=float), x.shape)
    iz = 1.0 / Z
    L = np.empty((x.size, 2, 6))
    L[:, 0] = np.stack([-iz, np.zeros_like(x), x * iz, x * y, -(1.0 + x * x), y], axis=1)
    L[:, 1] = np.stack([np.zeros_like(x), -iz, y * iz, 1.0 + y * y, -x * y, -x], axis=1)
    return L.reshape(-1, 6)


def interaction_matrix_px(camera: Camera, uv_px: np.ndarray, Z_m: np.ndarray) -> np.ndarray:
    """Eq. 3: the image Jacobian in pixel units, (2N, 6): d(uv)/dt [px/s] = J V.

    Equal to the paper's J_img with x, y measured from the principal point and
    f in px; for fx = fy it is diag(f) times :func:`interaction_matrix`.
    """
    L = interaction_matrix(camera.normalize(uv_px), Z_m)
    scale = np.tile([camera.fx_px, camera.fy_px], L.shape[0] // 2)
    return L * scale[:, None]


def camera_from_section(sec: Section, name: str) -> Camera:
    sec.unknown_keys({"focal_m", "pixel_m", "principal_px", "size_px"})
    f = sec.num("focal_m", positive=True)
    px = sec.vector("pixel_m", 2)
    if min(px) <= 0:
        raise sec.error("pixel_m", list(px), "pixel sizes must be > 0")
    u0, v0 = sec.vector("principal_px", 2)
    w, h = sec.vector("size_px", 2)
    if w < 2 or h < 2 or w != int(w) or h != int(h):
        raise sec.error("size_px", [w, h], "expected two whole numbers of pixels >= 2")
    if not (0 < u0 < w and 0 < v0 < h):
        raise sec.error("principal_px", [u0, v0], f"principal point must lie inside the {int(w)}x{int(h)} image")
    return Camera(f / px[0], f / px[1], u0, v0, int(w), int(h), name)


def load_camera(name: str, path: str | Path | None = None) -> Camera:
    """A camera by name from ``config/cameras.yaml`` (``sim`` = Table 2, ``webcam`` = Table 5)."""
    path = Path(path) if path is not None else CONFIG_DIR / "cameras.yaml"
    data = load_yaml(path)
    if name not in data:
        raise ConfigError(path, name, None, f"no such camera (known: {sorted(data)})")
    return camera_from_section(Section(path, data[name], name), name)
