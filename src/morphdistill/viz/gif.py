"""Robot GIFs drawn from point-mass trajectories (no OpenGL needed).

Each voxel is drawn as the quadrilateral of its four corner points (the same corner table the
observations use), coloured by material like evogym's viewer; the camera follows the robot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from morphdistill.bodies import as_body
from morphdistill.sim.observation import corner_table

# evogym viewer colours: rigid, soft, horizontal and vertical actuators
COLOURS = {1: "#262626", 2: "#bfbfbf", 3: "#fd8e3e", 4: "#6d97d4"}


def render_frames(
    body: np.ndarray, points: np.ndarray, ground_y: float | None = 0.1, size: int = 240
) -> list[np.ndarray]:
    """RGB frames (H, W, 3) uint8 of a robot over time; `points` is (T, 2, N), x0.1 units."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    body = as_body(body)
    table = corner_table(body)
    cells = np.flatnonzero(body.ravel())
    fig, ax = plt.subplots(figsize=(size / 80, size / 80), dpi=80)
    frames = []
    try:
        for pos in points:
            ax.clear()
            cx = float(pos[0].mean())
            ax.set_xlim(cx - 0.5, cx + 0.5)
            ax.set_ylim(-0.05, 0.95)
            ax.set_aspect("equal")
            ax.axis("off")
            if ground_y is not None:
                ax.axhspan(-1.0, ground_y, color="#7f6f5f")
                for x in np.arange(np.floor((cx - 0.6) * 10), np.ceil((cx + 0.6) * 10)) / 10:
                    ax.plot([x, x], [ground_y - 0.02, ground_y], color="#5f5040", lw=0.8)
            for cell in cells:
                tl, tr, bl, br = table[cell]
                quad = pos[:, [tl, tr, br, bl]].T
                ax.add_patch(
                    Polygon(
                        quad, closed=True, fc=COLOURS[int(body.ravel()[cell])], ec="black", lw=0.5
                    )
                )
            ax.text(cx - 0.48, 0.88, f"x = {cx:.2f}", fontsize=7)
            fig.canvas.draw()
            frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    finally:
        plt.close(fig)
    return frames


def save_gif(
    path: str | Path,
    body: np.ndarray,
    points: np.ndarray,
    fps: int = 20,
    ground_y: float | None = 0.1,
) -> Path:
    """Write a GIF of the robot's trajectory (one frame per decision), atomically.

    The GIF is encoded in memory and then written to a temp file, fsynced and renamed over
    `path`, so a failure (bad `fps`, disk full, Ctrl-C) leaves an existing file as it was.

    Raises:
        ValueError: `fps` is not a positive number, or there are no frames.
    """
    import imageio.v3 as iio

    from morphdistill.fileio import atomic_write_bytes

    if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= 1000:
        raise ValueError(f"fps must be a number in (0, 1000]; got {fps!r}")
    path = Path(path)
    frames = render_frames(body, points, ground_y=ground_y)
    if not frames:
        raise ValueError("no frames to write")
    data = iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000 / fps, loop=0)
    return atomic_write_bytes(path, lambda f: f.write(data))
