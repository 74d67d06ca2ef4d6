"""The recorded review in a browser, as an engineer opens it: ``bench review FILE --web`` on 127.0.0.1,
Debian's Chromium (headless, software rendering) driven by playwright. After loading, the heading and
error plots are drawn: the truth's blue and the unit's orange series are on the page. And a campaign's
HTML page, opened from its file: the outcome matrix and every case's error plot drawn."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bench import cli
from bench.output.viz import TRUTH_COLOR, UNIT_COLOR
from bench.paths import SCENARIOS

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM = shutil.which("chromium")


def color_share(png: bytes, rgb: tuple[int, int, int], tol: int = 40) -> float:
    """The share of the screenshot's pixels within ``tol`` of ``rgb``."""
    import io

    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    near = np.all(np.abs(a - np.asarray(rgb, dtype=np.int16)) <= tol, axis=-1)
    return float(near.mean())


def test_recorded_review_draws_its_plots_in_a_browser(tmp_path: Path) -> None:
    if CHROMIUM is None:
        pytest.fail("chromium is not installed: run `make deps` (as root), which installs Debian's chromium")
    from playwright.sync_api import sync_playwright

    rrd = tmp_path / "run.rrd"
    assert (
        cli.main(["run", str(SCENARIOS / "section4.toml"), "--in-process", "--duration-s", "20", "--rrd", str(rrd)])
        == 0
    )
    review = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", "review", str(rrd), "--web"],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        url = ""
        deadline = time.monotonic() + 60
        assert review.stderr is not None
        while time.monotonic() < deadline and not url:
            line = review.stderr.readline()
            m = re.search(r"web viewer: (\S+)", line)
            url = m.group(1) if m else ""
        assert url.startswith("http://127.0.0.1:"), "bench review printed no web viewer address"
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=CHROMIUM,
                args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--headless=new"],
            )
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.goto(url)
            shot, blue, orange = b"", 0.0, 0.0
            deadline = time.monotonic() + 150  # the wasm bundle and the recording load slowly here
            while time.monotonic() < deadline:
                page.wait_for_timeout(5000)
                shot = page.screenshot()
                blue, orange = color_share(shot, TRUTH_COLOR), color_share(shot, UNIT_COLOR)
                if blue > 1e-4 and orange > 1e-4:
                    break
            (tmp_path / "review.png").write_bytes(shot)
            browser.close()
        assert blue > 1e-4 and orange > 1e-4, f"plots not drawn: blue {blue:.2e}, orange {orange:.2e} ({tmp_path})"
    finally:
        os.killpg(review.pid, signal.SIGTERM)
        review.wait(timeout=10)


def test_a_campaign_page_draws_its_matrix_and_plots_in_a_browser(tmp_path: Path) -> None:
    if CHROMIUM is None:
        pytest.fail("chromium is not installed: run `make deps` (as root), which installs Debian's chromium")
    from playwright.sync_api import sync_playwright

    out = tmp_path / "campaign"
    cases = ("section4", "fault-drop", "fault-restart")
    args = ["campaign", "--quick", "--out", str(out), "--workers", "1", *(a for c in cases for a in ("--case", c))]
    assert cli.main(args) == 0
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--headless=new"])
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.goto((out / "campaign.html").as_uri())
        rows = page.locator("#matrix tr").count()
        outcomes = page.locator("#matrix td.o").all_inner_texts()
        boxes = [page.locator("polyline.series").nth(i).bounding_box() for i in range(2 * len(cases))]
        page.locator("#case-section4").scroll_into_view_if_needed()
        shot = page.screenshot()
        browser.close()
    (tmp_path / "campaign.png").write_bytes(shot)
    assert rows == len(cases) + 1 and outcomes == ["passed"] * len(cases)
    assert all(b is not None and b["width"] > 40 and b["height"] > 1 for b in boxes), boxes  # a restart stops early
    assert color_share(shot, (0x15, 0x65, 0xC0), tol=30) > 1e-4  # the heading error's blue, drawn
