"""One self-contained HTML page for one or more run folders: figures, tables and robot GIFs.

Images are embedded (base64), so the page can be mailed or opened anywhere. For a MAP-Elites run
it shows the map and the fitness curve, a table of the best elites and GIFs of the top few robots
(re-simulated from the stored bodies and weights with the run's own task and seed). Any other PNG
in a run folder (e.g. a distillation's loss curve or assessment) is included too, with JSON
summaries found there.
"""

from __future__ import annotations

import base64
import html
import json
import time
from pathlib import Path

import numpy as np

from morphdistill import __version__
from morphdistill.runs import CONFIG_FILE, SHOWCASE_FILE

_CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
img{max-width:100%} .row{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}
.row figure{margin:0} figcaption{font-size:.85em;color:#555;text-align:center}
table{border-collapse:collapse;font-size:.9em} td,th{border:1px solid #ddd;padding:.2em .6em}
code{background:#f4f4f4;padding:0 .2em} pre{background:#f7f7f7;padding:.6em;overflow:auto}
"""


# where `morphdistill serve` listens by default: each run's section links there (docs/serve.md)
PLAYGROUND_URL = "http://127.0.0.1:8000/"


def _playground(run: Path) -> str:
    from urllib.parse import quote

    url = html.escape(f"{PLAYGROUND_URL}?map={quote(run.resolve().name)}")
    return (
        f"<p>Draw bodies and watch these controllers walk them: <code>morphdistill serve "
        f"{html.escape(str(run))}</code>, then <a href='{url}'>{url}</a>.</p>"
    )


def _img(path: Path, mime: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img src="data:{mime};base64,{data}" alt="{html.escape(path.name)}">'


def _figure(path: Path, caption: str) -> str:
    mime = "image/gif" if path.suffix == ".gif" else "image/png"
    return f"<figure>{_img(path, mime)}<figcaption>{html.escape(caption)}</figcaption></figure>"


def _elite_gifs(run: Path, table: dict, cfg, n: int, gif_dir: Path) -> list[tuple[Path, str]]:
    from morphdistill.evaluation.evaluate import item_seed
    from morphdistill.evaluation.policies import make_policy
    from morphdistill.sim import get_task, rollout
    from morphdistill.viz.gif import save_gif

    task = get_task(cfg.task)
    out = []
    for i in range(min(n, len(table["fitness"]))):
        body, params = table["bodies"][i], table["params"][i]
        rng = np.random.default_rng(item_seed(np.random.SeedSequence(cfg.seed), i, 0))
        res = rollout(
            task,
            [body],
            make_policy(cfg.controller, params[None], [body]),
            [rng],
            backend=cfg.backend,
            max_decisions=cfg.max_decisions or None,
            record_points=True,
        )
        path = gif_dir / f"elite-{i + 1}.gif"
        save_gif(path, body, res.points[0], ground_y=0.1 if task.env_id == "Walker-v0" else None)
        caption = (
            f"#{i + 1} cell ({table['voxels'][i]}, {table['active'][i]}) "
            f"{table['body'][i]}: map fitness {table['fitness'][i]:.3f}, "
            f"this episode {res.returns[0]:.3f}"
        )
        out.append((path, caption))
    return out


def _explore_section(run: Path, gifs: int) -> str:
    from morphdistill.search.archive_view import elites_table, load_run_state, read_metrics
    from morphdistill.search.plots import plot_run

    kind, cfg, state, ckpt = load_run_state(run)
    plot_run(run)
    parts = [
        f"<p>{html.escape(kind)} run on <code>{html.escape(cfg.task)}</code>, checkpoint "
        f"<code>{html.escape(ckpt.name)}</code>, backend <code>{cfg.backend}</code>, "
        f"seed {cfg.seed}.</p>"
    ]
    metrics = read_metrics(run)
    if metrics:
        last = metrics[-1]
        keys = [
            k
            for k in (
                "generation",
                "filled",
                "coverage",
                "qd_score",
                "max_fitness",
                "best_ever",
                "evaluations",
                "env_steps",
                "wall_time",
            )
            if k in last
        ]
        parts.append(
            "<table><tr>"
            + "".join(f"<th>{k}</th>" for k in keys)
            + "</tr><tr>"
            + "".join(f"<td>{_fmt(last[k])}</td>" for k in keys)
            + "</tr></table>"
        )
    figs = [_figure(p, p.stem) for p in (run / "map.png", run / "fitness.png") if p.exists()]
    parts.append('<div class="row">' + "".join(figs) + "</div>")
    table = elites_table(kind, cfg, state)
    if kind == "explore" and len(table["fitness"]):
        rows = "".join(
            f"<tr><td>{i + 1}</td><td>({table['voxels'][i]}, {table['active'][i]})</td>"
            f"<td><code>{table['body'][i]}</code></td><td>{table['fitness'][i]:.4f}</td></tr>"
            for i in range(min(20, len(table["fitness"])))
        )
        parts.append(
            "<h3>Best elites</h3><table><tr><th>#</th><th>cell (voxels, active)</th>"
            f"<th>body</th><th>fitness</th></tr>{rows}</table>"
        )
        if gifs:
            made = _elite_gifs(run, table, cfg, gifs, run / "gifs")
            parts.append(
                "<h3>The best robots</h3><div class='row'>"
                + "".join(_figure(p, c) for p, c in made)
                + "</div>"
            )
    return "".join(parts)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _generic_section(run: Path) -> str:
    parts = []
    for js in sorted(run.glob("*.json")):
        if js.name == CONFIG_FILE:
            continue
        try:
            data = json.loads(js.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict):  # long per-item lists stay in the file, not on the page
            data = {
                k: (
                    f"[{len(v)} entries: see {js.name}]"
                    if isinstance(v, list) and len(v) > 20
                    else v
                )
                for k, v in data.items()
            }
        text = json.dumps(data, indent=1)
        if len(text) > 4000:
            text = text[:4000] + "\n..."
        parts.append(f"<h3>{html.escape(js.name)}</h3><pre>{html.escape(text)}</pre>")
    pngs = [p for p in sorted(run.glob("*.png")) if p.name not in ("map.png", "fitness.png")]
    if pngs:
        parts.append('<div class="row">' + "".join(_figure(p, p.stem) for p in pngs) + "</div>")
    return "".join(parts)


def _showcase_section(folder: Path) -> str:
    """The report's section of a showcase folder: per body the two GIFs and their fitness."""
    doc = json.loads((folder / SHOWCASE_FILE).read_text())
    wins = sum(
        1
        for r in doc["bodies"]
        if r["controller_fitness"] is not None
        and r["closest_fitness"] is not None
        and r["controller_fitness"] > r["closest_fitness"]
    )
    parts = [
        f"<p>{html.escape(doc['controller'])} ({html.escape(doc['kind'])}, one controller for "
        f"every body) and, for each body, the controller of the closest elite of its map; mean "
        f"fitness of {doc['episodes']} noisy episodes (seed {doc['seed']}). It does better on "
        f"{wins} of {len(doc['bodies'])} bodies.</p>"
    ]

    def f(v: float | None) -> str:
        return "failed" if v is None else f"{v:.3f}"

    for r in doc["bodies"]:
        parts.append(
            f"<h3><code>{html.escape(r['body'])}</code>: {html.escape(r['where'])}</h3>"
            '<div class="row">'
            + _figure(
                folder / r["gifs"]["controller"],
                f"{doc['controller']}: {f(r['controller_fitness'])}",
            )
            + _figure(
                folder / r["gifs"]["closest"],
                f"closest elite {r['closest']} ({r['distance']} voxels away): "
                f"{f(r['closest_fitness'])}",
            )
            + "</div>"
        )
    return "".join(parts)


def build_report(runs: list[str | Path], out: str | Path, gifs: int = 3) -> Path:
    """Write the HTML report of `runs` to `out` (atomically) and return its path."""
    from morphdistill.search.runner import read_run_config

    out = Path(out)
    sections = []
    for run in map(Path, runs):
        if not run.is_dir():
            raise FileNotFoundError(f"run folder not found: {run}")
        body = ""
        try:
            kind, _ = read_run_config(run)
        except Exception:  # not a search run: show what the folder has
            kind = None
        if kind in ("explore", "evolve"):
            body += _explore_section(run, gifs if kind == "explore" else 0)
        if (run / SHOWCASE_FILE).is_file():
            body += _showcase_section(run)
        else:
            body += _generic_section(run)
        if not body:
            body = "<p>nothing to show in this folder yet</p>"
        play = "" if (run / SHOWCASE_FILE).is_file() else _playground(run)  # no map to serve
        sections.append(f"<h2>{html.escape(str(run))}</h2>{play}{body}")
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>morphdistill report"
        f"</title><style>{_CSS}</style></head><body><h1>morphdistill report</h1>"
        f"<p>morphdistill {__version__}, written {time.strftime('%Y-%m-%d %H:%M:%S')}.</p>"
        + "".join(sections)
        + "</body></html>"
    )
    from morphdistill.fileio import atomic_write_text

    return atomic_write_text(out, page)
