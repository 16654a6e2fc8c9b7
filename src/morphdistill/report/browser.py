"""Open a report page in a real browser (headless Chromium through playwright) and say whether it
rendered: console errors, script errors, failed requests, and whether every image decodes.

Only tests and `make`-level checks use this; playwright is a dev dependency and the browser is the
system's Chromium (Debian's `chromium`, installed by `scripts/install-chromium`); playwright's own
browser download is never needed.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from morphdistill.errors import MorphdistillError

# Flags that work as root in a container without a GPU or network.
CHROMIUM_FLAGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)

_DECODE_ALL = """async () => Promise.all([...document.images].map(img => img.decode().then(
    () => ({src: img.src.slice(0, 40), ok: img.naturalWidth > 0, width: img.naturalWidth,
            error: ""}),
    e => ({src: img.src.slice(0, 40), ok: false, width: 0, error: String(e)}))))"""


class BrowserUnavailable(MorphdistillError, RuntimeError):
    """No Chromium or no playwright here; the message says how to install them."""


@dataclass
class PageCheck:
    """What the browser saw.

    Attributes:
        errors: console errors, uncaught script errors and failed requests, in order.
        images: one dict per <img>: src (first 40 characters), ok, width (natural), error.
    """

    errors: list[str] = field(default_factory=list)
    images: list[dict] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors and all(i["ok"] for i in self.images)


def find_chromium() -> str | None:
    """$MORPHDISTILL_CHROMIUM, else Debian's `chromium` (or `chromium-browser`, `google-chrome`)."""
    env = os.environ.get("MORPHDISTILL_CHROMIUM")
    if env:
        return env
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def check_page(page: str | Path, chromium: str | None = None, timeout_s: float = 60.0) -> PageCheck:
    """Load `page` (a local HTML file) in headless Chromium and check it.

    Raises:
        BrowserUnavailable: playwright is not installed or no Chromium was found.
    """
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise BrowserUnavailable(
            "playwright is not installed: pip install -e '.[dev]' (make setup)"
        ) from None
    exe = chromium or find_chromium()
    if exe is None:
        raise BrowserUnavailable(
            "no Chromium found: run scripts/install-chromium (apt-get install chromium; "
            "`make setup` does it as root on Debian/Ubuntu) or set MORPHDISTILL_CHROMIUM"
        )
    seen = PageCheck()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=list(CHROMIUM_FLAGS))
        try:
            tab = browser.new_page()
            tab.set_default_timeout(timeout_s * 1000)
            tab.on(
                "console",
                lambda m: (
                    seen.errors.append(f"console.error: {m.text}") if m.type == "error" else None
                ),
            )
            tab.on("pageerror", lambda e: seen.errors.append(f"page error: {e}"))
            tab.on("requestfailed", lambda r: seen.errors.append(f"request failed: {r.url[:80]}"))
            tab.goto(Path(page).resolve().as_uri(), wait_until="load")
            seen.images = tab.evaluate(_DECODE_ALL)
        finally:
            browser.close()
    return seen
