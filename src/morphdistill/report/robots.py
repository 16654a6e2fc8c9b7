"""One episode as a GIF: drawn in `morphdistill.viz.robots`; this name stays for the public API."""

from morphdistill.viz.robots import episode_gif

__all__ = ["episode_gif"]
