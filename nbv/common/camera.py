"""The depth camera: OpenCV pinhole intrinsics (a leaf module: imports nothing of ours)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """OpenCV pinhole intrinsics: pixels, principal point from the top-left corner.
    ``base.camera`` of params.yaml (``nbv.common.config`` checks its values)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, s: float) -> "Camera":
        """The same field of view at ``s`` times the pixels (sizes rounded)."""
        return Camera(round(self.width * s), round(self.height * s), self.fx * s, self.fy * s,
                      self.cx * s, self.cy * s)

    def pixel_rays(self, stride: int = 1) -> np.ndarray:
        """(H', W', 3) float64 camera-frame ray directions with z = 1 (so a ray's
        parameter is z-depth) through the centres of the pixels at rows and columns
        0, s, 2s, ...; pixel (r, c) has its centre at (c + 0.5, r + 0.5)."""
        u = (np.arange(0, self.width, stride) + 0.5 - self.cx) / self.fx
        v = (np.arange(0, self.height, stride) + 0.5 - self.cy) / self.fy
        uu, vv = np.meshgrid(u, v)
        return np.stack([uu, vv, np.ones_like(uu)], axis=2)
