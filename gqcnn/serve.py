"""``gqcnn serve MODEL [--host 127.0.0.1] [--port 8000]``: the grasp policy as a web service.

FastAPI on uvicorn (the ``serve`` extra). The model is loaded once (:class:`gqcnn.planner.Planner`)
and warmed up by one plan of a synthetic image in a background thread; until then ``/health``
and ``/plan`` answer 503. Endpoints:

* ``POST /plan`` — multipart form: ``depth`` (a ``.npy`` file, metres, as ``gqcnn plan`` takes
  it), ``intrinsics`` (our JSON or gqcnn's ``.intr``), optional ``segmask`` (PNG), optional
  ``seed`` (default 0). Answers the JSON ``gqcnn plan`` prints (200, also for "no grasp" with
  ``found: false`` and the reason); 422 ``{"detail": ..., "field": ...}`` for bad input; 503
  when ``queue_size`` requests are already in (planning or waiting): the queue does not grow
  without bound. A 200 carries ``Server-Timing: plan;dur=MS``, the server's time for it
  (decoding, any wait for a planning slot, the plan), so a client can tell it from the network's.
* ``GET /health`` — ``{"status": "ready"}`` (200) or ``{"status": "warming up"}`` (503).
* ``GET /model`` — the model's variant, setup, training data and validation metrics.
* ``/docs``, ``/openapi.json`` — FastAPI's.

Plans run in the server's thread pool, at most ``concurrency`` at a time (the network is
shared; each request has its own random stream from its seed, so a plan over HTTP equals the
in-process plan). An unexpected failure answers 500 with the exception's type, never a
traceback (the log has it). The command (:mod:`gqcnn.serve_cmd`): ``--workers N`` runs N
uvicorn worker processes, ``--ray`` N Ray Serve replicas of the same app
(:mod:`gqcnn.serve_ray`).
"""


import json
import logging
import os
import threading
import time
from pathlib import Path
from typing import Annotated

import numpy as np

from gqcnn.planner import (
    DEFAULT_POLICY,
    InputError,
    Names,
    Planner,
    read_depth,
    read_intrinsics,
    read_mask,
)

log = logging.getLogger(__name__)

#: The environment variable that carries ``gqcnn serve``'s settings to uvicorn's workers.
ENV = "GQCNN_SERVE"
#: The most requests a server admits at once: below the 40 threads of Starlette's pool, so that
#: a request beyond the queue is refused (503) rather than waiting in the pool.
MAX_QUEUE = 32


def require_serve():
    """Import FastAPI, or say how to install the ``serve`` extra."""
    try:
        import fastapi
        import python_multipart  # noqa: F401 - FastAPI's form parser
    except ImportError:
        raise ImportError("gqcnn serve needs FastAPI, uvicorn and python-multipart: "
                          "pip install 'dexgen[serve]' (make install installs it)") from None
    return fastapi


def warm_up_image(planner: Planner) -> tuple[np.ndarray, object]:
    """A synthetic depth image of the model's camera: a 4 x 3 cm block on a table at the
    middle of its distances."""
    from dexgen.hardware.camera import Intrinsics

    intr = planner.setup.camera.intrinsics if planner.setup is not None else Intrinsics()
    z = float(np.mean(planner.setup.camera.radius)) if planner.setup is not None else 0.7
    depth = np.full((intr.height, intr.width), z, np.float32)
    half_w, half_h = int(0.02 * intr.fx / z), int(0.015 * intr.fy / z)
    r, c = intr.height // 2, intr.width // 2
    depth[r - half_h:r + half_h, c - half_w:c + half_w] = z - 0.03
    return depth, intr


class Service:
    """The model, its readiness and the admission count of one server process."""

    def __init__(self, model_dir: str | Path, queue_size: int = 8, concurrency: int = 1,
                 policy=DEFAULT_POLICY, any_setup: bool = False) -> None:
        self._start(model_dir, queue_size, concurrency)
        self.planner = Planner(model_dir, policy, any_setup=any_setup)

    def _start(self, model_dir: str | Path, queue_size: int, concurrency: int) -> None:
        """The readiness and admission state every served model has."""
        self.model_dir = Path(model_dir)
        self.queue_size = queue_size
        self.ready = threading.Event()
        self._lock = threading.Lock()
        self._admitted = 0
        self._slots = threading.Semaphore(concurrency)
        self.failed: str | None = None

    def _warm_plan(self) -> None:
        depth, intr = warm_up_image(self.planner)
        self.planner.plan(depth, intr, None, 0)

    def warm_up(self) -> None:
        """One plan of a synthetic image; ``failed`` says why when it could not plan."""
        try:
            self._warm_plan()
        except Exception as exc:  # noqa: BLE001 - reported by /health
            log.exception("gqcnn serve: the warm-up failed")
            self.failed = f"{type(exc).__name__}: {exc}"
            return
        self.ready.set()
        log.info("gqcnn serve: %s warmed up", self.model_dir)

    def admit(self) -> bool:
        with self._lock:
            if self._admitted >= self.queue_size:
                return False
            self._admitted += 1
            return True

    def release(self) -> None:
        with self._lock:
            self._admitted -= 1

    def plan(self, depth: bytes, intrinsics: bytes, segmask: bytes | None, seed: int,
             names: Names) -> dict:
        d = read_depth(depth, names.depth)
        intr = read_intrinsics(intrinsics, names.intrinsics)
        m = read_mask(segmask, names.segmask) if segmask is not None else None
        with self._slots:
            return self.planner.plan(d, intr, m, seed, names).to_dict()

    def description(self) -> dict:
        meta = json.loads((self.model_dir / "model.json").read_text())
        out = {k: meta.get(k) for k in ("variant", "threshold", "dataset", "train_positive_rate",
                                        "epochs_done", "bf16")}
        out["model"] = str(self.model_dir)
        out["setup"] = self.planner.setup.to_json() if self.planner.setup is not None else None
        analysis = self.model_dir / "analysis.json"
        if analysis.is_file():
            out["metrics"] = json.loads(analysis.read_text()).get("gqcnn")
        return out


class VolumeService(Service):
    """A volumetric model's server state: plans fuse the image into the model's workspace
    volume from the request's ``camera_pose`` (:class:`gqcnn.volume_policy.VolumePolicy`)."""

    def __init__(self, model_dir: str | Path, queue_size: int = 8, concurrency: int = 1
                 ) -> None:
        from gqcnn.volume_policy import VolumePolicy

        self._start(model_dir, queue_size, concurrency)
        self.policy = VolumePolicy(model_dir)

    def _warm_plan(self) -> None:
        """One plan of a synthetic table image seen from straight above."""
        from dexgen.common.transforms import make_pose
        from dexgen.hardware.camera import Intrinsics

        intr = Intrinsics()
        self.policy.plan([np.full((intr.height, intr.width), 0.65, np.float32)], intr,
                         [make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.65])])

    def plan(self, depth: bytes, intrinsics: bytes, segmask: bytes | None, seed: int,
             names: Names, camera_pose: bytes | None = None) -> dict:
        from gqcnn.volume_policy import read_camera_pose

        if camera_pose is None:
            raise InputError("camera_pose", "a volumetric model plans in the workspace's "
                             "volume: send camera_pose (a JSON 4 x 4 X_WC)")
        if segmask is not None:
            raise InputError("segmask", "a volumetric model takes no segmask")
        d = read_depth(depth, names.depth)
        intr = read_intrinsics(intrinsics, names.intrinsics)
        try:
            X_WC = read_camera_pose(camera_pose)
        except ValueError as exc:
            raise InputError("camera_pose", str(exc)) from None
        if d.shape[:2] != (intr.height, intr.width):
            raise InputError("depth", f"{names.depth}: a {d.shape[1]} x {d.shape[0]} image, "
                             f"the intrinsics are {intr.width} x {intr.height}")
        with self._slots:
            plan = self.policy.plan([d[..., 0] if d.ndim == 3 else d], intr, [X_WC])
        out = {"found": plan.found, "maxima": plan.maxima, "seconds": plan.seconds}
        if plan.found:
            out |= {"q": plan.q, "width": plan.width, "X_WG": plan.X_WG.tolist(),
                    "voxel": list(plan.voxel)}
        return out

    def description(self) -> dict:
        meta = json.loads((self.model_dir / "model.json").read_text())
        return {"model": str(self.model_dir), "kind": meta.get("kind"),
                "dataset": meta.get("dataset"), "epochs_done": meta.get("epochs_done"),
                "metrics": meta.get("validation")}


def create_app(model_dir: str | Path, queue_size: int = 8, concurrency: int = 1,
               warm_up: bool = True, policy=DEFAULT_POLICY, any_setup: bool = False):
    """The FastAPI app serving ``model_dir`` (see the module docstring); ``warm_up=False``
    leaves the warm-up to a call of ``app.state.service.warm_up()``."""
    fastapi = require_serve()
    from fastapi import File, Form, Response, UploadFile
    from fastapi.exceptions import RequestValidationError
    from fastapi.responses import JSONResponse

    if queue_size > MAX_QUEUE:
        raise ValueError(f"queue_size must be <= {MAX_QUEUE} (the server's worker threads), "
                         f"got {queue_size}")
    from gqcnn.volume_policy import is_volumetric

    service = (VolumeService(model_dir, queue_size, concurrency) if is_volumetric(model_dir)
               else Service(model_dir, queue_size, concurrency, policy, any_setup))
    app = fastapi.FastAPI(title="gqcnn grasp policy", version="1",
                          description="Plans parallel-jaw grasps on depth images with a GQ-CNN.")
    app.state.service = service
    if warm_up:
        threading.Thread(target=service.warm_up, name="warm-up", daemon=True).start()

    @app.exception_handler(RequestValidationError)
    def _invalid(request, exc: RequestValidationError):
        first = exc.errors()[0] if exc.errors() else {}
        loc = [str(p) for p in first.get("loc", ()) if p not in ("body", "query")]
        field = loc[0] if loc else "request"
        return JSONResponse(status_code=422, content={
            "detail": f"{field}: {first.get('msg', 'invalid')}", "field": field})

    @app.get("/health")
    async def health():  # on the event loop: never behind queued plans
        if service.ready.is_set():
            return {"status": "ready"}
        status = f"warm-up failed: {service.failed}" if service.failed else "warming up"
        return JSONResponse(status_code=503, content={"status": status})

    @app.get("/model")
    def model():
        return service.description()

    @app.post("/plan")
    def plan(response: Response,
             depth: Annotated[UploadFile, File(description="depth image, .npy, metres")],
             intrinsics: Annotated[UploadFile, File(description="our JSON or a gqcnn .intr")],
             segmask: Annotated[UploadFile | None, File(description="object mask, PNG")] = None,
             seed: Annotated[int, Form(ge=0, description="random seed")] = 0,
             camera_pose: Annotated[UploadFile | None, File(
                 description="X_WC, a JSON 4 x 4 (volumetric models)")] = None):
        if not service.ready.is_set():
            return JSONResponse(status_code=503, content={"detail": "warming up"})
        if not service.admit():
            return JSONResponse(status_code=503, content={
                "detail": f"the queue is full ({service.queue_size} requests in); retry later"})
        try:
            names = Names(f"depth ({depth.filename})", f"intrinsics ({intrinsics.filename})",
                          f"segmask ({segmask.filename})" if segmask else "segmask")
            t0 = time.perf_counter()
            extra = {}
            if camera_pose is not None:
                if not isinstance(service, VolumeService):
                    raise InputError("camera_pose", "camera_pose is for a volumetric model; "
                                     "the GQ-CNN plans in the image")
                extra["camera_pose"] = camera_pose.file.read()
            out = service.plan(depth.file.read(), intrinsics.file.read(),
                               segmask.file.read() if segmask is not None else None, seed, names,
                               **extra)
            response.headers["Server-Timing"] = f"plan;dur={1000 * (time.perf_counter() - t0):.1f}"
            return out
        except InputError as exc:
            return JSONResponse(status_code=422, content={"detail": str(exc),
                                                          "field": exc.field})
        except Exception as exc:  # noqa: BLE001 - answered, never a traceback over HTTP
            log.exception("plan failed")
            return JSONResponse(status_code=500, content={
                "detail": f"internal error ({type(exc).__name__}); see the server's log"})
        finally:
            service.release()

    return app


def app_from_env():
    """uvicorn's factory in worker processes (``--workers N``): the settings from :data:`ENV`."""
    s = json.loads(os.environ[ENV])
    return create_app(s["model"], s["queue_size"], s["concurrency"],
                      any_setup=s.get("any_setup", False))
