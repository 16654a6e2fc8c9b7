"""Robot GIFs: drawn in `morphdistill.viz.gif`; this name stays for the public API."""

from morphdistill.viz.gif import COLOURS, render_frames, save_gif

__all__ = ["COLOURS", "render_frames", "save_gif"]
