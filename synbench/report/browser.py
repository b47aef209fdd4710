"""results/report.html in a real headless browser (Chromium): a screenshot of the first screen, and a check
that every figure loads, every table renders and no link is broken.

Chromium is Debian's ``chromium`` package (``apt-get install chromium``; CI's .ci/run installs it), found on
PATH as chromium, chromium-browser or headless_shell, or named by ``SYNBENCH_CHROMIUM``. Without it,
:func:`find_chromium` returns None and the report stage writes no screenshot (one line says so).

The check loads a copy of the page (in a temporary folder, with ``<base href>`` pointing at the report's
folder so relative figure paths resolve as they do for the report itself) with a small script that, once
the page has loaded, writes what the browser rendered into the DOM; ``--dump-dom`` hands it back.
"""
from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlparse

NAMES = ("chromium", "chromium-browser", "headless_shell", "chromium-headless-shell")
WINDOW = (1280, 900)

_PROBE = """<script>
window.addEventListener('load', () => {
  const r = e => e.getBoundingClientRect();
  const out = {
    images: [...document.images].map(i => ({src: i.getAttribute('src'), url: i.currentSrc || i.src,
      complete: i.complete, width: i.naturalWidth, height: i.naturalHeight, shown_w: r(i).width, shown_h: r(i).height})),
    tables: [...document.querySelectorAll('table')].map(t => ({rows: t.rows.length,
      cells: t.querySelectorAll('td,th').length, width: r(t).width, height: r(t).height})),
    links: [...document.querySelectorAll('a[href]')].map(a => ({href: a.getAttribute('href'), url: a.href})),
    ids: [...document.querySelectorAll('[id]')].map(e => e.id),
  };
  const pre = document.createElement('pre');
  pre.id = 'synbench-browser-check';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def find_chromium() -> str | None:
    """Path of a Chromium binary, or None."""
    env = os.environ.get("SYNBENCH_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for name in NAMES:
        p = shutil.which(name)
        if p:
            return p
    return None


def _run(chromium: str, args: list[str], timeout: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="synbench-chromium-") as profile:
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
               "--no-first-run", "--no-default-browser-check", "--hide-scrollbars", "--mute-audio",
               f"--user-data-dir={profile}", f"--window-size={WINDOW[0]},{WINDOW[1]}", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              env={**os.environ, "HOME": profile})


def screenshot(page: Path, png: Path, chromium: str | None = None, timeout: float = 120) -> Path:
    """PNG of the first screen (1280 x 900) of ``page`` as Chromium draws it."""
    chromium = chromium or find_chromium()
    if chromium is None:
        raise FileNotFoundError("no chromium on PATH")
    page, png = Path(page).resolve(), Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_name(f".{png.name}.tmp.png")
    r = _run(chromium, [f"--screenshot={tmp}", "--virtual-time-budget=10000", page.as_uri()], timeout)
    if r.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"chromium --screenshot of {page} failed (exit {r.returncode}): {r.stderr.strip()[-500:]}")
    os.replace(tmp, png)
    return png


@dataclass
class PageCheck:
    """What the browser rendered, and every problem found (empty: the page is whole)."""
    images: list[dict] = field(default_factory=list)
    tables: list[dict] = field(default_factory=list)
    links: list[dict] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def check_page(page: Path, chromium: str | None = None, timeout: float = 120) -> PageCheck:
    """Open ``page`` headless and report every image that did not load, every table that did not render
    (no rows, or drawn with zero size) and every broken link (a local file that is missing, an anchor with
    no element). The counts are also checked against the tags in the HTML source."""
    chromium = chromium or find_chromium()
    if chromium is None:
        raise FileNotFoundError("no chromium on PATH")
    page = Path(page).resolve()
    src = page.read_text(encoding="utf-8")
    base = f"<base href='{html.escape(page.parent.as_uri() + '/')}'>"
    probe = re.sub(r"<head>", lambda m: m.group(0) + base, src, count=1, flags=re.I) \
        if re.search(r"<head>", src, re.I) else base + src
    probe = re.sub(r"</body>", lambda m: _PROBE + m.group(0), probe, count=1, flags=re.I) \
        if re.search(r"</body>", probe, re.I) else probe + _PROBE
    with tempfile.TemporaryDirectory(prefix="synbench-check-") as d:
        f = Path(d) / "check.html"
        f.write_text(probe, encoding="utf-8")
        r = _run(chromium, ["--dump-dom", "--virtual-time-budget=10000", f.as_uri()], timeout)
    m = re.search(r"<pre id=\"synbench-browser-check\">(.*?)</pre>", r.stdout, re.S)
    if r.returncode != 0 or not m:
        return PageCheck(problems=[f"chromium --dump-dom of {page} gave no result (exit {r.returncode}): "
                                   f"{r.stderr.strip()[-500:]}"])
    got = json.loads(html.unescape(m.group(1)))
    out = PageCheck(got["images"], got["tables"], got["links"])
    n_img, n_tab = len(re.findall(r"<img\b", src, re.I)), len(re.findall(r"<table\b", src, re.I))
    if len(out.images) != n_img:
        out.problems.append(f"{n_img} <img> in the source, {len(out.images)} in the rendered page")
    if len(out.tables) != n_tab:
        out.problems.append(f"{n_tab} <table> in the source, {len(out.tables)} in the rendered page")
    for i in out.images:
        if not (i["complete"] and i["width"] > 0 and i["height"] > 0):
            out.problems.append(f"image {i['src']} did not load (naturalWidth {i['width']})")
        elif not (i["shown_w"] > 0 and i["shown_h"] > 0):
            out.problems.append(f"image {i['src']} is drawn with zero size")
    for k, t in enumerate(out.tables):
        if t["rows"] < 1 or t["cells"] < 1 or t["width"] <= 0 or t["height"] <= 0:
            out.problems.append(f"table {k + 1} did not render ({t['rows']} rows, {t['width']:.0f}x{t['height']:.0f} px)")
    ids = set(got["ids"])
    for a in out.links:
        url = urlparse(a["url"])
        if a["href"].startswith("#"):
            if a["href"][1:] and a["href"][1:] not in ids:
                out.problems.append(f"link {a['href']}: no element with that id")
        elif url.scheme == "file":
            target = Path(unquote(url.path))
            if not target.exists():
                out.problems.append(f"link {a['href']}: {target} does not exist")
        elif url.scheme not in ("http", "https", "mailto"):
            out.problems.append(f"link {a['href']}: unexpected scheme {url.scheme!r}")
    return out
