"""The local web app (`morphdistill serve`): draw a 5x5 body, watch controllers walk it, browse a
run's map.

It calls the library and holds no logic of its own: bodies are checked by `morphdistill.bodies`,
episodes are `morphdistill.sim.rollout` with `evaluate`'s noise seeding (so an episode's return is
`morphdistill evaluate --repeats 1`'s fitness for the same controller and seed), maps are read with
`morphdistill.distill.teachers.load_map`. The server names runs and controllers only from the
folders given on its command line (`catalog`), runs every simulation in a bounded pool of worker
processes (`workers`) and serves one static page (`static/`).

FastAPI and uvicorn are imported only by the `serve` command (this package is not imported by
`import morphdistill`).
"""

from __future__ import annotations

__all__ = ["Catalog", "ServeError", "WorkerPool", "build", "create_app", "serve"]


def __getattr__(name: str):
    if name in ("Catalog", "ServeError"):
        from morphdistill.serve import catalog

        return getattr(catalog, name)
    if name == "WorkerPool":
        from morphdistill.serve.workers import WorkerPool

        return WorkerPool
    if name in ("build", "create_app", "serve"):
        from morphdistill.serve import app

        return getattr(app, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
