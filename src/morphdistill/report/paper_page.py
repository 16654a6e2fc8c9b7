"""The report of a reproduce run: one self-contained page laid out like the paper.

Figures 2-12 appear in the paper's order. Each shows the images its study wrote, the study's caption
next to the paper's, the sample sizes, the statistical tests (test, n, statistic, p), a table with
the paper's number beside ours, the verdict and, where ours contradict the paper, the notes in
words. A figure no study made is listed as "not run" with the command that makes it. Robot GIFs
(the best elites, the four fixed bodies, the full-map student on seen bodies) are rendered here with
`report.gif` from the run's own controllers; the studies add theirs (e.g. the student on unseen
bodies) through `study.json`. Every run's config closes the page.

The layout read is `docs/studies.md`'s: `RUN/config.json` (kind "reproduce"), `RUN/stages.jsonl`,
`RUN/<study>/study.json`, `RUN/map`, `RUN/students/<name>`. A single study folder
(`morphdistill study NAME --out S`, `S/study.json`) is shown the same way.
"""

from __future__ import annotations

import base64
import html
import json
import math
import time
from pathlib import Path
from typing import Any

from morphdistill import __version__
from morphdistill.runs import CONFIG_FILE, STAGES_FILE, STUDY_FILE

FIGURES = tuple(range(2, 13))
# Which study makes which figure (issue 8): the command of a figure that was not run.
FIGURE_STUDY = {
    2: "fixed-bodies",
    3: "fixed-bodies",
    4: "fixed-bodies",
    5: "map",
    6: "teachers",
    7: "teachers",
    8: "models",
    9: "scaling",
    10: "unseen",
    11: "unseen",
    12: "finetune",
}
STUDY_JSON = STUDY_FILE
FIXED_BODIES = ("biped", "worm", "triped", "block")
MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".svg": "image/svg+xml"}
VERDICTS = ("agrees", "differs", "inconclusive", "not judged")
MAX_CONFIGS = 80  # run configs shown on the page; the rest are counted

_CSS = """
body{font-family:system-ui,sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222;
line-height:1.4}
h1{font-size:1.6em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2.2em}
img{max-width:100%} .row{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}
.row figure{margin:0;max-width:100%} figcaption{font-size:.85em;color:#555;text-align:center}
table{border-collapse:collapse;font-size:.9em;margin:.5em 0} td,th{border:1px solid #ddd;
padding:.2em .6em;text-align:left;vertical-align:top}
code{background:#f4f4f4;padding:0 .2em} pre{background:#f7f7f7;padding:.6em;overflow:auto;
font-size:.8em}
.caption{font-size:.95em} .paper{color:#555;border-left:3px solid #ccc;padding-left:.8em;
font-size:.9em}
.verdict{display:inline-block;padding:.05em .5em;border-radius:.3em;font-weight:600}
.agrees{background:#d8f0d8} .differs{background:#f8d8d0} .inconclusive{background:#eee}
.not-judged{background:#fff;border:1px solid #ccc}
.notrun{background:#fff6e0;border:1px solid #e8d8a8;padding:.6em}
.missing{color:#a33} .gifs figure{width:260px} .gifs figcaption{text-align:left}
"""


# -- reading the run -----------------------------------------------------------------------------
def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def is_study_run(run: str | Path) -> bool:
    """True for a reproduce run or a single study folder (what this page shows)."""
    run = Path(run)
    cfg = _read_json(run / CONFIG_FILE)
    if isinstance(cfg, dict) and cfg.get("kind") == "reproduce":
        return True
    if (run / STUDY_JSON).is_file():
        return True
    return any(p.is_file() for p in run.glob(f"*/{STUDY_JSON}"))


def find_studies(run: Path) -> dict[str, tuple[Path, dict]]:
    """Study name -> (its folder, its study.json), for every complete study in `run`."""
    found: dict[str, tuple[Path, dict]] = {}
    candidates = [run / STUDY_JSON, *sorted(run.glob(f"*/{STUDY_JSON}"))]
    for path in candidates:
        doc = _read_json(path) if path.is_file() else None
        if isinstance(doc, dict) and isinstance(doc.get("figures"), list):
            name = str(doc.get("study") or path.parent.name)
            found.setdefault(name, (path.parent, doc))
    return found


def _paper_figures() -> dict[int, dict]:
    try:
        from morphdistill.experiments.paper import PAPER_FIGURES
    except ImportError:  # the paper's text is optional for the page; titles then come from studies
        return {}
    return {int(k): v for k, v in PAPER_FIGURES.items()}


def _read_stages(run: Path) -> list[dict]:
    path = run / STAGES_FILE
    rows = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except ValueError:  # a torn last line of a killed run
                continue
    return rows


# -- formatting ----------------------------------------------------------------------------------
def _e(v: Any) -> str:
    return html.escape(str(v))


def fmt_p(p: Any) -> str:
    """A p-value for the page: 'n/a', '< 0.001' style scientific, or 3 decimals."""
    if p is None or (isinstance(p, float) and not math.isfinite(p)):
        return "n/a"
    p = float(p)
    return f"{p:.1e}" if p < 0.001 else f"{p:.3f}"


def _num(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.4g}"
    return _e(v)


def _img(path: Path, alt: str) -> str:
    mime = MIME.get(path.suffix.lower())
    if mime is None or not path.is_file():
        return f'<p class="missing">missing image: <code>{_e(path)}</code></p>'
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img src="data:{mime};base64,{data}" alt="{_e(alt)}">'


def _figure(path: Path, caption: str) -> str:
    return f"<figure>{_img(path, path.name)}<figcaption>{_e(caption)}</figcaption></figure>"


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _stats_table(stats: list[dict]) -> str:
    rows = [
        [
            _e(s.get("name", "")),
            _e(s.get("test", "")),
            _num(s.get("n")),
            _num(s.get("statistic")),
            fmt_p(s.get("p")),
            _e(s.get("alternative", "")),
        ]
        for s in stats
        if isinstance(s, dict)
    ]
    return _table(["test of", "test", "n", "statistic", "p", "alternative"], rows)


def _compare_table(rows: list[dict]) -> str:
    return _table(
        ["quantity", "paper", "here"],
        [
            [_e(r.get("quantity", "")), _e(r.get("paper", "")), _e(r.get("ours", ""))]
            for r in rows
            if isinstance(r, dict)
        ],
    )


def _verdict(v: Any) -> str:
    v = str(v or "not judged")
    cls = v.replace(" ", "-") if v in VERDICTS else "inconclusive"
    return f'<span class="verdict {cls}">{_e(v)}</span>'


def _details(summary: str, doc: Any) -> str:
    text = json.dumps(doc, indent=1, default=str)
    return f"<details><summary>{_e(summary)}</summary><pre>{_e(text)}</pre></details>"


# -- sections ------------------------------------------------------------------------------------
def not_run_command(study: str, run: Path, preset: str, task: str, reproduce: bool) -> str:
    """The command that makes a study's figures (shown for a figure that was not run)."""
    if reproduce:
        one = f"morphdistill study {study} --task {task} --preset {preset} --out {run / study}"
        return f"morphdistill reproduce --resume {run}  (or: {one})"
    # a single study's folder holds one study: the other goes into a folder of its own
    return (
        f"morphdistill study {study} --task {task} --preset {preset} "
        f"--out {run.parent / (run.name + '-' + study)}"
    )


def _figure_section(
    n: int,
    fig: dict | None,
    folder: Path | None,
    paper: dict,
    run: Path,
    preset: str,
    task: str,
    reproduce: bool,
) -> str:
    study = FIGURE_STUDY[n]
    title = (fig or {}).get("title") or paper.get("title") or f"Figure {n}"
    parts = [f'<section id="fig-{n}"><h2>Figure {n}. {_e(title)}</h2>']
    if fig is None or folder is None:
        cmd = not_run_command(study, run, preset, task, reproduce)
        started = (run / study).is_dir() and not (run / study / STUDY_JSON).is_file()
        why = (
            f"the <code>{study}</code> study started but has not finished (no study.json)"
            if started
            else f"no <code>{study}</code> study in this run has figure {n}"
        )
        parts.append(
            f'<div class="notrun"><b>not run</b>: {why}. Make it with <code>{_e(cmd)}</code>.</div>'
        )
        if paper.get("caption"):
            parts.append(f'<p class="paper"><b>Paper:</b> {_e(paper["caption"])}</p>')
        return "".join(parts) + "</section>"
    images = [folder / p for p in fig.get("images", [])]
    gifs = [folder / p for p in fig.get("gifs", [])]
    if images:
        parts.append('<div class="row">' + "".join(_figure(p, p.stem) for p in images) + "</div>")
    if gifs:
        parts.append(
            '<div class="row gifs">' + "".join(_figure(p, p.stem) for p in gifs) + "</div>"
        )
    ours = str(fig.get("caption") or "")
    theirs = str(paper.get("caption") or "")
    if theirs and ours.startswith(theirs):  # a study that quotes the paper and adds its own words
        ours = ours[len(theirs) :].strip()
        ours = ours[len("Here:") :].strip() if ours.startswith("Here:") else ours
    if ours:
        parts.append(f'<p class="caption"><b>Here:</b> {_e(ours)}</p>')
    if paper.get("caption"):
        parts.append(f'<p class="paper"><b>Paper:</b> {_e(paper["caption"])}</p>')
    sizes = fig.get("sample_sizes") or {}
    if sizes:
        parts.append(
            "<p><b>Sample sizes:</b> "
            + "; ".join(f"{_e(k)} = {_num(v)}" for k, v in sizes.items())
            + "</p>"
        )
    if fig.get("stats"):
        parts.append(_stats_table(fig["stats"]))
    if fig.get("compare"):
        parts.append("<h3>Paper and here</h3>" + _compare_table(fig["compare"]))
    parts.append(f"<p><b>Verdict:</b> {_verdict(fig.get('verdict'))}")
    for label, text in verdict_parts(fig):
        if label == "Rule":
            parts.append(f'</p><p style="font-size:.85em"><b>Rule:</b> {_e(text)}.')
        else:
            parts.append(f" <b>{label}:</b> {_e(text)}." if label else f" {_e(text)}")
    parts.append(
        f'</p><p style="font-size:.8em;color:#777">from <code>{_e(folder / STUDY_JSON)}</code>'
        "</p></section>"
    )
    return "".join(parts)


def _overview(
    figs: dict[int, tuple[dict, Path, str]], paper_figs: dict[int, dict]
) -> tuple[str, str]:
    rows = []
    differ = []
    for n in FIGURES:
        if n in figs:
            fig, _, study = figs[n]
            title = fig.get("title") or paper_figs.get(n, {}).get("title", "")
            rows.append(
                [f'<a href="#fig-{n}">{n}</a>', _e(title), _e(study), _verdict(fig.get("verdict"))]
            )
            if fig.get("verdict") == "differs":
                differ.append(
                    f'<li><a href="#fig-{n}">Figure {n}</a> ({_e(title)}): '
                    f"{_e(fig.get('notes') or 'differs; the study gave no notes')}</li>"
                )
        else:
            title = paper_figs.get(n, {}).get("title", "")
            rows.append(
                [
                    f'<a href="#fig-{n}">{n}</a>',
                    _e(title),
                    _e(FIGURE_STUDY[n]),
                    "<i>not run</i>",
                ]
            )
    table = _table(["figure", "title", "study", "verdict"], rows)
    contra = (
        "<h2>Where ours contradict the paper</h2><ul>" + "".join(differ) + "</ul>"
        if differ
        else "<h2>Where ours contradict the paper</h2><p>No figure that was run has the verdict "
        "<i>differs</i>.</p>"
    )
    return table, contra


# -- robots --------------------------------------------------------------------------------------
def _gif_of(task, backend, max_decisions, body, kind, params, seed, path: Path) -> float:
    from morphdistill.report.robots import episode_gif

    return episode_gif(path, task, body, kind, params, seed, backend, max_decisions)


def _students(run: Path) -> list[Path]:
    root = run / "students"
    found = sorted(p for p in root.glob("*") if (p / "student.npz").is_file())
    # the full-map Global FC first: the student the paper's §4.3-4.4 use
    return sorted(found, key=lambda p: (not p.name.startswith("full"), "global_fc" not in p.name))


def _fixed_body_controller(run: Path, name: str):
    """The best AFPO controller evolved on `name` alone in the fixed-bodies study, if any."""
    from morphdistill.controllers import ControllerFileError, load_controller

    best = None
    for path in sorted((run / "fixed-bodies").rglob("best_controller.npz")):
        cfg = _read_json(path.parent / CONFIG_FILE) or {}
        bodies = (cfg.get("config") or cfg).get("bodies")
        if list(bodies or []) != [name]:
            continue
        try:
            kind, params, meta = load_controller(path)
        except ControllerFileError:
            continue
        fit = float(meta.get("fitness", -math.inf)) if isinstance(meta, dict) else -math.inf
        if best is None or fit > best[2]:
            best = (kind, params, fit, path)
    return best


def _robots_section(run: Path, gifs: int) -> str:
    """GIFs the report renders itself: best elites, fixed bodies, the student on seen bodies."""
    map_run = run / "map"
    if gifs <= 0 or not (map_run / CONFIG_FILE).is_file():
        return ""
    from morphdistill import bodies as B
    from morphdistill.controllers import ControllerFileError, load_controller
    from morphdistill.search.archive_view import elites_table, load_run_state
    from morphdistill.sim import get_task

    try:
        kind, cfg, state, _ = load_run_state(map_run)
    except Exception as exc:  # a broken map must not lose the rest of the page
        return f"<h2>Robots</h2><p class='missing'>cannot read {_e(map_run)}: {_e(exc)}</p>"
    table = elites_table(kind, cfg, state)
    task = get_task(cfg.task)
    max_dec = cfg.max_decisions or None
    out_dir = run / "report" / "gifs"
    parts = ["<h2>Robots</h2>"]
    made = []
    for i in range(min(gifs, len(table["fitness"]))):
        path = out_dir / f"elite-{i + 1}.gif"
        ret = _gif_of(
            task,
            cfg.backend,
            max_dec,
            table["bodies"][i],
            cfg.controller,
            table["params"][i],
            cfg.seed,
            path,
        )
        made.append(
            (
                path,
                f"elite #{i + 1}, cell ({table['voxels'][i]}, {table['active'][i]}), its own "
                f"controller: map fitness {table['fitness'][i]:.3f}, this episode {ret:.3f}",
            )
        )
    if made:
        parts.append("<h3>The best elites of the map</h3>")
        parts.append('<div class="row gifs">' + "".join(_figure(p, c) for p, c in made) + "</div>")
    students = _students(run)
    student = None
    if students:
        try:
            skind, sparams, _ = load_controller(students[0] / "student.npz")
            student = (students[0].name, skind, sparams)
        except ControllerFileError:
            student = None
    if student is not None and len(table["fitness"]):
        name, skind, sparams = student
        # full-map and top-k students were distilled from the best elites; others may not be
        seen = "one of its teachers" if name.startswith(("full", "top")) else "a map elite"
        made = []
        for i in range(min(gifs, len(table["fitness"]))):
            path = out_dir / f"student-seen-{i + 1}.gif"
            ret = _gif_of(
                task, cfg.backend, max_dec, table["bodies"][i], skind, sparams, cfg.seed, path
            )
            made.append(
                (
                    path,
                    f"student {name} on elite #{i + 1}'s body ({seen}): this episode "
                    f"{ret:.3f}; the elite's own controller scored {table['fitness'][i]:.3f} in "
                    "the map",
                )
            )
        parts.append(f"<h3>The student ({_e(name)}) on seen bodies</h3>")
        parts.append('<div class="row gifs">' + "".join(_figure(p, c) for p, c in made) + "</div>")
    made = []
    for name in FIXED_BODIES:
        body = B.named_body(name)
        champ = _fixed_body_controller(run, name)
        path = out_dir / f"fixed-{name}.gif"
        if champ is not None:
            ckind, cparams, fit, cpath = champ
            ret = _gif_of(task, cfg.backend, max_dec, body, ckind, cparams, cfg.seed, path)
            who = f"its AFPO champion ({cpath.parent.name}, fitness {fit:.3f})"
        elif student is not None:
            ret = _gif_of(task, cfg.backend, max_dec, body, student[1], student[2], cfg.seed, path)
            who = f"the student {student[0]} (no fixed-bodies champion in this run)"
        else:
            continue
        made.append((path, f"{name} driven by {who}: this episode {ret:.3f}"))
    if made:
        parts.append("<h3>The four fixed bodies (Fig. 2)</h3>")
        parts.append('<div class="row gifs">' + "".join(_figure(p, c) for p, c in made) + "</div>")
    parts.append(
        "<p>The student on unseen bodies: see Figure 10-11 (the <code>unseen</code> study's "
        "GIFs).</p>"
    )
    return "".join(parts)


# -- configs -------------------------------------------------------------------------------------
def _configs_section(run: Path, studies: dict[str, tuple[Path, dict]]) -> str:
    parts = ["<h2>Configs</h2>"]
    top = _read_json(run / CONFIG_FILE)
    if top is not None:
        parts.append(_details(f"{run / 'config.json'} (the reproduce run)", top))
    for name, (_folder, doc) in sorted(studies.items()):
        if doc.get("configs"):
            parts.append(_details(f"study {name}: resolved configs", doc["configs"]))
        if doc.get("runs"):
            parts.append(_details(f"study {name}: run folders used", doc["runs"]))
    seen = {(run / CONFIG_FILE).resolve()}
    shown = 0
    more = 0
    for path in sorted(run.rglob(CONFIG_FILE)):
        if path.resolve() in seen or len(path.relative_to(run).parts) > 5:
            continue
        seen.add(path.resolve())
        if shown >= MAX_CONFIGS:  # the paper preset has ~1,400 finetuning runs
            more += 1
            continue
        doc = _read_json(path)
        if doc is not None:
            parts.append(_details(str(path.relative_to(run)), doc))
            shown += 1
    if more:
        parts.append(f"<p>... and {more} more <code>config.json</code> files under {_e(run)}.</p>")
    return "".join(parts)


# -- the page ------------------------------------------------------------------------------------
def build_paper_report(run: str | Path, out: str | Path, gifs: int = 3) -> Path:
    """Write the paper-shaped HTML page of a reproduce run (or one study folder) to `out`."""
    from morphdistill.fileio import atomic_write_text

    run = Path(run)
    if not run.is_dir():
        raise FileNotFoundError(f"run folder not found: {run}")
    top = _read_json(run / CONFIG_FILE)
    top = top if isinstance(top, dict) else {}
    reproduce = top.get("kind") == "reproduce"
    studies = find_studies(run)
    paper_figs = _paper_figures()
    preset = str(top.get("preset") or next((d.get("preset") for _, d in studies.values()), "smoke"))
    task = str(top.get("task") or next((d.get("task") for _, d in studies.values()), "walker"))
    figs: dict[int, tuple[dict, Path, str]] = {}
    for name, (folder, doc) in studies.items():
        for fig in doc["figures"]:
            if isinstance(fig, dict) and fig.get("number") in FIGURES:
                figs.setdefault(int(fig["number"]), (fig, folder, name))
    overview, contra = _overview(figs, paper_figs)
    stages = _read_stages(run)
    head = [
        "<h1>Towards Multi-Morphology Controllers with Diversity and Knowledge Distillation: "
        "reproduced</h1>",
        f"<p>Run <code>{_e(run)}</code>: preset <code>{_e(preset)}</code>, task "
        f"<code>{_e(task)}</code>, seed {_e(top.get('seed', 'n/a'))}. morphdistill "
        f"{_e(__version__)}, page written {time.strftime('%Y-%m-%d %H:%M:%S')}. Mertan &amp; "
        "Cheney, GECCO 2024. The paper's numbers stand beside ours; where they differ the page "
        "says so.</p>",
        overview,
    ]
    if stages:
        total = sum(float(s.get("elapsed_s") or 0.0) for s in stages)
        head.append(
            f"<details><summary>Stages: {len(stages)} finished, {total:.0f} s in all</summary>"
            + _table(
                ["stage", "elapsed (s)", "finished"],
                [
                    [_e(s.get("stage", "")), _num(s.get("elapsed_s")), _e(s.get("finished", ""))]
                    for s in stages
                ],
            )
            + "</details>"
        )
    head.append(contra)
    sections = []
    for n in FIGURES:
        fig, folder, _ = figs.get(n, (None, None, None))
        sections.append(
            _figure_section(n, fig, folder, paper_figs.get(n, {}), run, preset, task, reproduce)
        )
    robots = _robots_section(run, gifs)
    configs = _configs_section(run, studies)
    page = (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<link rel='icon' href='data:,'><title>morphdistill: the paper reproduced</title>"
        f"<style>{_CSS}</style></head><body>"
        + "".join(head)
        + "".join(sections)
        + robots
        + configs
        + "</body></html>"
    )
    return atomic_write_text(Path(out), page)


def verdict_parts(fig: dict) -> list[tuple[str, str]]:
    """What a page prints after a figure's verdict, in order: (label, text) for the measured
    evidence, the notes (label ""), the rule; absent ones left out."""
    parts = [("Measured", fig.get("verdict_evidence")), ("", fig.get("notes"))]
    parts.append(("Rule", fig.get("verdict_rule")))
    # a labelled text gets its full stop from the page: one of its own would print twice
    return [(k, str(v).rstrip(".") if k else str(v)) for k, v in parts if v]


def _md(v: Any) -> str:
    return str(v).replace("|", "\\|").replace("\n", " ")


def markdown_summary(run: str | Path) -> str:
    """The reproduce run's figures as Markdown, for docs/reproduction.md: per figure the verdict,
    the measured evidence beside its rule, and the paper's numbers beside ours."""
    run = Path(run)
    studies = find_studies(run)
    if not studies:
        raise FileNotFoundError(f"{run}: no study.json in it; run `morphdistill reproduce` first")
    figs: dict[int, tuple[dict, str]] = {}
    for name, (_, doc) in studies.items():
        for f in doc.get("figures", []):
            figs.setdefault(int(f.get("number", 0)), (f, name))
    out = [
        "| figure | study | verdict |",
        "|---|---|---|",
        *(
            f"| {n} {_md(f.get('title', ''))} | {name} | {_md(f.get('verdict', 'not judged'))} |"
            for n, (f, name) in sorted(figs.items())
        ),
    ]
    for n, (f, _) in sorted(figs.items()):
        out += ["", f"### Fig. {n}: {_md(f.get('title', ''))}", ""]
        out.append(f"**Verdict: {_md(f.get('verdict', 'not judged'))}.**")
        for label, text in verdict_parts(f):
            out += [f"{label}: {_md(text)}."] if label else ["", _md(text)]
        rows = [r for r in f.get("compare", []) if isinstance(r, dict)]
        if rows:
            out += ["", "| quantity | paper | ours |", "|---|---|---|"]
            out += [
                f"| {_md(r.get('quantity', ''))} | {_md(r.get('paper', ''))} | "
                f"{_md(r.get('ours', ''))} |"
                for r in rows
            ]
    return "\n".join(out) + "\n"
