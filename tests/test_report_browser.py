"""results/report.html in a real headless browser (Debian's chromium): every figure loads, every table
renders, no link is broken, and the report stage writes report.png (the first screen) beside it.

Skips with a reason where chromium is not installed, except under CI (CI=true), where .ci/run installs it:
there a missing browser fails."""
from __future__ import annotations

import os
import re
import struct
from pathlib import Path

import pytest

from synbench.report.browser import WINDOW, check_page, find_chromium
from test_report import _report, make_runs


def _chromium() -> str:
    c = find_chromium()
    if c is None:
        if os.environ.get("CI"):
            pytest.fail("CI: chromium is not installed (.ci/run installs Debian's chromium package)")
        pytest.skip("chromium is not installed (apt-get install chromium, or SYNBENCH_CHROMIUM=/path/to/chromium)")
    return c


def _png_size(p: Path) -> tuple[int, int]:
    head = p.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{p} is not a PNG"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    _chromium()
    root = tmp_path_factory.mktemp("browser")
    make_runs(root)
    out = _report(root, "report.n_boot=200", "report.screenshot=true")
    assert out["screenshot"] == str(root / "results" / "report.png")
    return root / "results"


def test_report_opens_in_chromium_whole(report):
    html = (report / "report.html").read_text()
    n_img, n_tab = len(re.findall(r"<img\b", html)), len(re.findall(r"<table\b", html))
    assert n_img >= 2 and n_tab >= 8                  # training + crash figures; claims, tests, Tables I-V, SSIM
    c = check_page(report / "report.html", _chromium())
    assert c.ok, c.problems
    assert len(c.images) == n_img and all(i["width"] > 0 and i["height"] > 0 for i in c.images)
    assert len(c.tables) == n_tab and all(t["rows"] >= 2 and t["height"] > 0 for t in c.tables)


def test_report_stage_writes_a_screenshot_of_the_first_screen(report):
    png = report / "report.png"
    assert _png_size(png) == WINDOW
    assert png.stat().st_size > 20_000                 # a drawn page (text, tables), not a blank screen


def test_check_page_finds_a_missing_figure_an_empty_table_and_a_broken_link(report, tmp_path):
    _chromium()
    page = report / "broken.html"
    page.write_text("<!doctype html><html><head><meta charset='utf-8'></head><body>"
                    "<img src='figures/training.png'><img src='figures/nowhere.png'>"
                    "<table></table><table><tr><td>x</td></tr></table>"
                    "<a href='figures/training.png'>ok</a><a href='missing.html'>gone</a>"
                    "<a href='#nothere'>anchor</a></body></html>")
    try:
        c = check_page(page)
    finally:
        page.unlink()
    text = "\n".join(c.problems)
    assert "figures/nowhere.png did not load" in text and "figures/training.png did not" not in text
    assert "table 1 did not render" in text and "table 2" not in text
    assert "missing.html" in text and "#nothere" in text and "link figures/training.png" not in text
    assert len(c.problems) == 4, c.problems
