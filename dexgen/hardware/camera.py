"""Pinhole camera intrinsics (OpenCV convention: u = fx x / z + cx, v = fy y / z + cy)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

import numpy as np

from dexgen.common.config import POSITIVE, Range, from_dict


@dataclass(frozen=True)
class Intrinsics:
    """fx, fy, cx, cy in pixels; width, height in pixels. Default: a Primesense Carmine."""

    fx: Annotated[float, POSITIVE] = 525.0
    fy: Annotated[float, POSITIVE] = 525.0
    cx: Annotated[float, Range(ge=-1e5, le=1e5)] = 319.5
    cy: Annotated[float, Range(ge=-1e5, le=1e5)] = 239.5
    width: Annotated[int, Range(ge=1, le=100_000)] = 640
    height: Annotated[int, Range(ge=1, le=100_000)] = 480

    def __post_init__(self) -> None:
        if self.fx <= 0 or self.fy <= 0 or self.width <= 0 or self.height <= 0:
            raise ValueError(f"intrinsics need positive focal lengths and size, got {self}")

    @property
    def K(self) -> np.ndarray:
        """The 3 x 3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, p_C: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) as (u = column, v = row) of camera-frame points (..., 3)."""
        p = np.asarray(p_C, dtype=np.float64)
        return np.stack([self.fx * p[..., 0] / p[..., 2] + self.cx,
                         self.fy * p[..., 1] / p[..., 2] + self.cy], axis=-1)

    def pixel_rays(self) -> np.ndarray:
        """Ray directions (H, W, 3) in the camera frame through every pixel centre, with z = 1."""
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64),
                           np.arange(self.height, dtype=np.float64))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], -1)

    def deproject(self, depth: np.ndarray) -> np.ndarray:
        """Camera-frame points (H, W, 3) of a depth image (H, W) in metres."""
        return self.pixel_rays() * np.asarray(depth, dtype=np.float64)[..., None]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_file(cls, path: str | Path) -> Intrinsics:
        """Read our JSON (fx, fy, cx, cy, width, height) or a gqcnn/perception ``.intr`` file
        (``_fx``, ``_fy``, ``_cx``, ``_cy``, ``_width``, ``_height``)."""
        path = Path(path)
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: cannot read intrinsics: {exc}") from None
        return cls.from_text(text, str(path))

    @classmethod
    def from_text(cls, text: str, source: str) -> Intrinsics:
        """The intrinsics of a JSON text (either form of :meth:`from_file`); errors name
        ``source``."""
        path = source
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: cannot read intrinsics: {exc}") from None
        keys = ("fx", "fy", "cx", "cy", "width", "height")
        if not isinstance(data, dict):
            raise ValueError(f"{path}: intrinsics must be a JSON object, got "
                             f"{type(data).__name__}")
        if all("_" + k in data for k in keys):
            data = {k: data["_" + k] for k in keys}
        missing = [k for k in keys if k not in data]
        if missing:
            raise ValueError(f"{path}: intrinsics miss the fields {missing}")
        values = {k: data[k] for k in keys}
        for k in ("width", "height"):  # 640.0 is an image width; 640.5 is not
            v = values[k]
            if isinstance(v, float) and v.is_integer():
                values[k] = int(v)
        intr = from_dict(cls, values, str(path))  # finite, positive focal lengths, int sizes
        for k, size in (("cx", intr.width), ("cy", intr.height)):
            if not -0.5 <= getattr(intr, k) <= size - 0.5:
                raise ValueError(f"{path}: '{k}' = {getattr(intr, k):g} lies outside the "
                                 f"{intr.width} x {intr.height} image (a principal point is a "
                                 "pixel of the image)")
        return intr
