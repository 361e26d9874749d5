"""The ``gqcnn serve`` command: the app of :mod:`gqcnn.serve` on uvicorn (one process or
``--workers N``) or on Ray Serve (``--ray``, :mod:`gqcnn.serve_ray`)."""

from __future__ import annotations

import argparse
import json
import os

from dexgen.cli.command import WORKERS, fail, int_in

#: gqcnn.serve.MAX_QUEUE, the bound of --queue, stated here so that the parser does not import
#: the server (numpy, torch, the planner); tests/test_commands.py checks that they agree.
MAX_QUEUE = 32


def run(args: argparse.Namespace) -> int:
    from gqcnn.planner import Planner
    from gqcnn.serve import ENV, create_app, require_serve

    try:
        require_serve()
        import uvicorn
    except ImportError as exc:
        return fail("gqcnn", str(exc))
    if args.ray:
        from gqcnn.serve_ray import serve_with_ray

        return serve_with_ray(args)
    try:  # the model's files checked here: a clear error, not a worker's
        from gqcnn.volume_policy import is_volumetric

        if is_volumetric(args.model):
            from gqcnn.volume_train import load_volume_model

            load_volume_model(args.model)
        else:
            Planner(args.model)
    except (ValueError, FileNotFoundError) as exc:
        return fail("gqcnn", str(exc))
    if args.workers > 1:
        os.environ[ENV] = json.dumps({"model": str(args.model), "queue_size": args.queue,
                                      "concurrency": args.concurrency,
                                      "any_setup": args.any_setup})
        uvicorn.run("gqcnn.serve:app_from_env", factory=True, host=args.host, port=args.port,
                    workers=args.workers, log_level="info")
    else:
        uvicorn.run(create_app(args.model, args.queue, args.concurrency,
                               any_setup=args.any_setup), host=args.host,
                    port=args.port, log_level="info")
    return 0


def register(sub) -> None:
    s = sub.add_parser("serve", help="serve the policy over HTTP (FastAPI on uvicorn)")
    s.add_argument("model", help="model directory")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int_in(0, 65535), default=8000)
    s.add_argument("--queue", type=int_in(1, MAX_QUEUE), default=8,
                   help="requests in at once (planning or waiting); more get 503 (default 8)")
    s.add_argument("--concurrency", type=WORKERS, default=1,
                   help="plans at once within a process (default 1)")
    s.add_argument("--workers", type=WORKERS, default=1, help="uvicorn worker processes")
    s.add_argument("--any-setup", action="store_true",
                   help="plan on images that do not fit the model's setup (a warning each)")
    s.add_argument("--ray", action="store_true", help="deploy on Ray Serve instead")
    s.add_argument("--replicas", type=WORKERS, default=2, help="Ray Serve replicas (--ray)")
    s.add_argument("--ray-address", default=None, help="a Ray cluster (default: start one)")
    s.set_defaults(func=run)
