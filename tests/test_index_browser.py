"""index.html in a real headless browser (Debian's chromium driven by playwright): every
image loads, every link resolves, and a screenshot is saved. Skips where either is absent."""

from __future__ import annotations

import shutil
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

playwright_api = pytest.importorskip("playwright.sync_api", reason="playwright not installed")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium (apt-get install chromium)")


def test_index_has_no_broken_image_or_link(tmp_path):
    from safecli.report import render
    from safecli.store.engine import make_engine

    out = tmp_path / "reports"
    engine = make_engine(f"sqlite:///{tmp_path / 'empty.db'}")
    render("all", engine, out)
    engine.dispose()
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto((out / "index.html").as_uri())
        page.wait_for_load_state("load")
        broken = page.eval_on_selector_all(
            "img", "imgs => imgs.filter(i => !i.complete || i.naturalWidth === 0).map(i => i.src)"
        )
        hrefs = page.eval_on_selector_all("a[href]", "as => as.map(a => a.href)")
        ids = set(page.eval_on_selector_all("[id]", "els => els.map(e => e.id)"))
        viewport = page.eval_on_selector("meta[name=viewport]", "m => m.content")
        page.screenshot(path=str(tmp_path / "index.png"), full_page=True)
        browser.close()
    assert broken == []
    assert len(hrefs) > 5
    for href in hrefs:
        url = urlparse(href)
        if url.fragment and url.path.endswith("index.html"):
            assert url.fragment in ids, href  # table-of-contents anchors
        else:
            assert url.scheme == "file" and Path(unquote(url.path)).is_file(), href
    assert "width=device-width" in viewport
    assert (tmp_path / "index.png").stat().st_size > 10_000
