"""``gqcnn serve MODEL --ray [--replicas N] [--ray-address ADDR]``: the app of
:mod:`gqcnn.serve` as a Ray Serve deployment of N replicas (ray's ``serve`` extra).

Each replica builds its own app (:func:`gqcnn.serve.create_app`: the model loaded and warmed up
in the replica before it counts as started, its own queue); Ray Serve's proxy spreads the
requests over them. On one machine
it starts a local Ray; on a cluster (``ray start --head`` on the head node, ``ray start
--address HEAD:6379`` on the others, the model folder at the same path on every node) give
``--ray-address auto`` on the head and the replicas spread over the nodes.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def deployment(model_dir: str | Path, replicas: int, queue_size: int = 8,
               concurrency: int = 1, cpus: float = 1.0, any_setup: bool = False):
    """The bound Ray Serve application: ``replicas`` replicas of the gqcnn app."""
    from ray import serve

    from gqcnn.serve import create_app

    path = str(Path(model_dir).resolve())

    def build_app():  # a function (not a partial): Ray Serve calls it in each replica
        # Warmed up before the replica reports itself started: the proxy routes to every
        # started replica, and /health, answered by whichever replica gets it, could say
        # "ready" while another still answers 503 "warming up" (seen in CI).
        app = create_app(path, queue_size, concurrency, warm_up=False, any_setup=any_setup)
        app.state.service.warm_up()
        return app

    ingress = serve.ingress(build_app)()
    return serve.deployment(ingress, name="gqcnn", num_replicas=replicas,
                            ray_actor_options={"num_cpus": cpus},
                            max_ongoing_requests=queue_size).bind()


def serve_with_ray(args: argparse.Namespace) -> int:
    """Start Ray (or join ``args.ray_address``), deploy, and serve until interrupted."""
    from dexgen.cli.command import fail

    try:
        import ray
        from ray import serve
    except ImportError:
        return fail("gqcnn", "gqcnn serve --ray needs Ray Serve: pip install 'ray[serve]' "
                             "(make install installs it)")
    from gqcnn.planner import Planner

    try:
        Planner(args.model)  # the model's files checked here: a clear error, not a replica's
    except (ValueError, FileNotFoundError) as exc:
        return fail("gqcnn", str(exc))
    ray.init(address=args.ray_address, ignore_reinit_error=True)
    serve.start(http_options={"host": args.host, "port": args.port})
    serve.run(deployment(args.model, args.replicas, args.queue, args.concurrency,
                         any_setup=args.any_setup),
              name="gqcnn", route_prefix="/")
    log.warning("gqcnn serve: %d Ray Serve replicas of %s on http://%s:%d", args.replicas,
                args.model, args.host, args.port)
    try:
        import time

        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        serve.shutdown()
    return 0
