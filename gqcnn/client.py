"""A client of ``gqcnn serve``: the same plans as :class:`gqcnn.planner.Planner`, over HTTP.

    from gqcnn.client import PlanClient
    client = PlanClient("http://127.0.0.1:8000")
    result = client.plan(depth, intrinsics, mask=None, seed=0)   # a PlanResult

``depth`` is (H, W) or (H, W, 1) metres, ``intrinsics`` a :class:`dexgen.hardware.camera.Intrinsics`
(or
our JSON as a dict), ``mask`` (H, W) bool. A 422 answer (bad input) raises
:class:`gqcnn.planner.InputError` naming the field, a 503 (the server's queue is full, or it is
still warming up) :class:`ServerBusy`; other failures raise ``ValueError``. httpx (the ``serve``
extra) carries the requests.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np

from dexgen.hardware.camera import Intrinsics
from gqcnn.planner import InputError
from gqcnn.policy import PlanResult


class ServerBusy(RuntimeError):
    """The server answered 503: its queue is full or it is not ready yet."""


def _httpx():
    try:
        import httpx
    except ImportError:
        raise ImportError("the plan client needs httpx: pip install 'dexgen[serve]'") from None
    return httpx


class PlanClient:
    """Plans on a running ``gqcnn serve`` at ``url`` (one connection pool, reused)."""

    def __init__(self, url: str, timeout: float = 120.0) -> None:
        self.url = url.rstrip("/")
        self._client = _httpx().Client(base_url=self.url, timeout=timeout)

    def close(self) -> None:
        self._client.close()

    def __enter__(self) -> PlanClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _get(self, path: str) -> dict:
        return self._answer(self._client.get(path))

    def health(self) -> dict:
        """``GET /health`` (``{"status": "ready"}`` once warmed up)."""
        r = self._client.get("/health")
        try:
            return r.json()
        except ValueError:  # not our app answering (a proxy with no replica up yet)
            return {"status": f"HTTP {r.status_code}: {r.text.strip()[:200]}"}

    def model(self) -> dict:
        """``GET /model``: the model's variant, setup, training data and metrics."""
        return self._get("/model")

    def plan(self, depth: np.ndarray, intrinsics: Intrinsics | dict,
             mask: np.ndarray | None = None, seed: int = 0) -> PlanResult:
        """The server's plan of one image (the same as the in-process plan for the seed)."""
        buf = io.BytesIO()
        np.save(buf, np.asarray(depth), allow_pickle=False)
        intr = intrinsics.to_dict() if isinstance(intrinsics, Intrinsics) else dict(intrinsics)
        files = {"depth": ("depth.npy", buf.getvalue(), "application/octet-stream"),
                 "intrinsics": ("camera.json", json.dumps(intr).encode(), "application/json")}
        if mask is not None:
            ok, png = cv2.imencode(".png", np.asarray(mask).astype(np.uint8) * 255)
            if not ok:
                raise ValueError("cannot encode the mask as PNG")
            files["segmask"] = ("mask.png", png.tobytes(), "image/png")
        return self._send(files, seed)

    def plan_files(self, depth_path: str | Path, intrinsics_path: str | Path,
                   mask_path: str | Path | None = None, seed: int = 0) -> PlanResult:
        """The same with the files as they are (no decoding here)."""
        files = {"depth": (Path(depth_path).name, _read(depth_path)),
                 "intrinsics": (Path(intrinsics_path).name, _read(intrinsics_path))}
        if mask_path is not None:
            files["segmask"] = (Path(mask_path).name, _read(mask_path))
        return self._send(files, seed)

    def _send(self, files: dict, seed: int) -> PlanResult:
        r = self._client.post("/plan", files=files, data={"seed": str(int(seed))})
        return PlanResult.from_dict(self._answer(r))

    def _answer(self, r) -> dict:
        if r.status_code == 200:
            return r.json()
        try:
            body = r.json()
        except ValueError:
            body = {"detail": r.text}
        detail = body.get("detail", body)
        if r.status_code == 422:
            field = body.get("field", "request")
            raise InputError(field, f"{self.url}: {detail}")
        if r.status_code == 503:
            raise ServerBusy(f"{self.url}: {detail}")
        raise ValueError(f"{self.url}: HTTP {r.status_code}: {detail}")


def _read(path: str | Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None


def plan_on_server(url: str, depth_path: str | Path, intrinsics_path: str | Path,
                   mask_path: str | Path | None = None, seed: int = 0) -> PlanResult:
    """``gqcnn plan --server URL``: one image's files planned by the server."""
    httpx = _httpx()
    try:
        with PlanClient(url) as client:
            return client.plan_files(depth_path, intrinsics_path, mask_path, seed)
    except (httpx.HTTPError, ServerBusy) as exc:
        raise ValueError(f"{url}: {exc}") from None
