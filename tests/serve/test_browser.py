"""The playground page in headless Chromium against a real server: draw, run, watch, browse."""

from __future__ import annotations

import numpy as np

# canvas pixels that are neither the page's sky (#f4f7fb) nor transparent: the drawn robot/ground
_DRAWN = """(sel) => { const c = document.querySelector(sel);
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3] && !(d[i] === 0xf4 && d[i + 1] === 0xf7 && d[i + 2] === 0xfb)) n++; }
  return n; }"""


def open_playground(tab, server, query: str = ""):
    tab.page.goto(server.url + "/" + query)
    tab.page.wait_for_selector("body[data-ready='1']")
    return tab.page


def draw(page, rows: list[str], valid: bool) -> None:
    """Clear the grid, click every non-empty voxel of `rows` with its material and wait for the
    server's verdict on that body."""
    page.click("#clear")
    material = None
    for r, row in enumerate(rows):
        for c, ch in enumerate(row):
            if ch != ".":
                if ch != material:
                    page.click(f"#palette .material[data-material='{ch}']")
                    material = ch
                page.click(f"#grid .cell[data-row='{r}'][data-col='{c}']")
    checked = f"#body-status[data-body='{'/'.join(rows)}'][data-valid='{int(valid)}']"
    page.wait_for_selector(checked)


def test_a_drawn_body_walks_with_evaluates_fitness(tab, server, evaluate_fitness):
    page = open_playground(tab, server)
    rows = [".....", "..1..", "..3..", "44344", "3...3"]
    draw(page, rows, valid=True)
    assert page.inner_text("#body-status") == "valid: 9 voxels, 8 active"
    page.select_option("#ctrl-a", "dist:student")
    page.select_option("#ctrl-b", "")
    page.fill("#seed", "4")
    page.fill("#decisions", "20")
    page.click("#run")
    page.wait_for_selector("#view-a canvas[data-done='1']")
    canvas = page.locator("#view-a canvas")
    got = float(canvas.get_attribute("data-fitness"))
    text = "/".join(rows)
    want = evaluate_fitness(text, str(server.runs.dist / "student.npz"), 4, 20)
    assert got == want
    frames = int(canvas.get_attribute("data-frames"))
    assert frames == 21
    assert page.inner_text("#view-a .step") == "step 100 / 100, decision 20 / 20"
    assert f"fitness {want:.4f}" in page.inner_text("#view-a .fitness")
    assert page.evaluate(_DRAWN, "#view-a canvas") > 1000
    assert page.is_hidden("#view-b")
    assert tab.errors == []


def test_two_controllers_play_side_by_side_on_the_same_body_and_seed(tab, server, evaluate_fitness):
    worm = "...../...../...../33333/33333"
    page = open_playground(tab, server, "?body=" + worm)
    page.wait_for_selector(f"#body-status[data-body='{worm}'][data-valid='1']")
    page.select_option("#ctrl-a", "dist:student")
    page.select_option("#ctrl-b", "ctrls:file:ctrl.npz")
    page.fill("#seed", "6")
    page.fill("#decisions", "10")
    page.click("#run")
    page.wait_for_selector("#view-a canvas[data-done='1']")
    page.wait_for_selector("#view-b canvas[data-done='1']")
    fa = float(page.get_attribute("#view-a canvas", "data-fitness"))
    fb = float(page.get_attribute("#view-b canvas", "data-fitness"))
    assert fa == evaluate_fitness(worm, str(server.runs.dist / "student.npz"), 6, 10)
    assert fb == evaluate_fitness(worm, str(server.runs.ctrls / "ctrl.npz"), 6, 10)
    assert "ctrl.npz" in page.inner_text("#view-b .label")
    assert tab.errors == []


def test_an_invalid_body_shows_its_reason_and_runs_nothing(tab, server):
    page = open_playground(tab, server)
    draw(page, ["3...3", ".....", ".....", ".....", "....."], valid=False)
    assert page.inner_text("#body-status") == (
        "invalid: not connected (voxels must join through shared edges) (2 voxels, 2 active)"
    )
    assert page.is_disabled("#run")
    page.click("#run", force=True)
    page.evaluate("document.querySelector('#run').disabled = false")  # even a forced click
    page.click("#run")
    page.wait_for_timeout(300)
    assert not [u for u in tab.calls if u.endswith("/api/episode")]
    assert page.inner_text("#run-status").startswith("not run: not connected")
    draw(page, [".....", ".....", ".....", ".....", "11111"], valid=False)
    assert "too few actuators" in page.inner_text("#body-status")
    assert tab.errors == []


def test_a_map_cell_plays_its_elite_beside_the_student(tab, server):
    from morphdistill.distill.teachers import load_map
    from morphdistill.evaluation import evaluate

    page = open_playground(tab, server)
    page.fill("#seed", "2")
    page.fill("#decisions", "12")
    elites = load_map(server.runs.map)
    v, a = (int(x) for x in elites.cells[0])  # the best elite
    cell = f"#heatmap .hm[data-voxels='{v}'][data-active='{a}']"
    assert "filled" in page.get_attribute(cell, "class")
    assert page.locator("#heatmap .hm.filled").count() == len(elites)
    page.click(cell)
    page.wait_for_selector("#view-a canvas[data-done='1']")
    page.wait_for_selector("#view-b canvas[data-done='1']")
    want = evaluate(
        "walker", elites.bodies[:1], elites.params[:1], repeats=1, seed=2, max_decisions=12
    ).fitness[0]
    assert float(page.get_attribute("#view-a canvas", "data-fitness")) == want
    assert page.inner_text("#view-a .label") == f"map: elite of cell ({v}, {a})"
    assert page.inner_text("#view-b .label").startswith("dist: student")
    from morphdistill.bodies import format_body

    assert page.input_value("#body-text") == format_body(elites.bodies[0])
    # the drawn body is now that elite's: its cell is the closest one, outlined
    assert page.locator("#heatmap .hm.closest").count() == 1
    assert "selected" in page.get_attribute(cell, "class")
    assert "closest" in page.get_attribute(cell, "class")
    assert np.isfinite(want) and tab.errors == []


def test_the_served_report_links_to_the_playground(tab, server):
    page = tab.page
    page.goto(server.url + "/report/map")
    link = page.locator("a[href^='/?map=']")
    assert link.get_attribute("href") == "/?map=map"  # this server, whatever its port
    link.click()
    page.wait_for_selector("body[data-ready='1']")
    assert page.input_value("#map-run") == "map"
    assert "(report)" in page.inner_text("#server-note")
    assert tab.errors == []
