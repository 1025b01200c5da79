"""Load a page from disk in headless Chromium: which images loaded, what text shows, a screenshot.

A copy of the page with a small probe script is written beside it (so relative image paths
resolve the same way); on ``load`` the script writes, into the DOM, every image's ``complete``
and ``naturalWidth`` and the page's visible text; ``chromium --dump-dom`` returns that DOM.
"""
from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Dict, Optional

import pytest

REPO = Path(__file__).resolve().parents[1]
PROBE = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.map.call(document.images, function (i) {
    return {src: i.getAttribute("src"), complete: i.complete, naturalWidth: i.naturalWidth};
  });
  var pre = document.createElement("pre");
  pre.id = "haul-probe";
  pre.textContent = JSON.stringify({images: imgs, text: document.body.innerText});
  document.body.appendChild(pre);
});
</script>"""


def chromium() -> str:
    """The Chromium executable, or skip the test with the reason."""
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    pytest.skip("headless Chromium is not installed (apt-get install chromium; .ci/run installs it)")


def _run(args, timeout=120) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="haul-chromium-") as profile:
        cmd = [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
               "--no-first-run", f"--user-data-dir={profile}", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def load(page: Path) -> Dict:
    """``{"images": [{"src", "complete", "naturalWidth"}], "text": str}`` as Chromium shows ``page``."""
    page = Path(page).resolve()
    probe = page.with_name(f".probe-{page.name}")
    text = page.read_text(encoding="utf-8")
    probe.write_text(text.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    try:
        p = _run(["--virtual-time-budget=15000", "--dump-dom", probe.as_uri()])
    finally:
        probe.unlink(missing_ok=True)
    m = re.search(r'<pre id="haul-probe">(.*?)</pre>', p.stdout, re.S)
    assert m, f"Chromium returned no probe result (rc {p.returncode}):\n{p.stderr[-2000:]}"
    return json.loads(html.unescape(m.group(1)))


def artifacts_dir() -> Path:
    d = Path(os.environ.get("HAUL_TEST_ARTIFACTS", REPO / "outputs" / "test-artifacts"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def screenshot(page: Path, name: str, height: int = 3000) -> Optional[Path]:
    """A PNG of ``page`` (1280 px wide) under the test-artifact folder; its path is printed."""
    out = artifacts_dir() / name
    _run([f"--window-size=1280,{height}", "--virtual-time-budget=15000", f"--screenshot={out}",
          Path(page).resolve().as_uri()])
    assert out.is_file() and out.stat().st_size > 0, f"no screenshot written to {out}"
    print(f"screenshot: {out}")
    return out


def assert_page_ok(page: Path, must_show, shot: str) -> Dict:
    """Every image loads (complete, naturalWidth > 0) and each of ``must_show`` is visible text."""
    res = load(page)
    assert res["images"], f"{page} shows no image"
    broken = [i["src"] for i in res["images"] if not (i["complete"] and i["naturalWidth"] > 0)]
    assert not broken, f"broken images in {page}: {broken}"
    for s in must_show:
        assert s in res["text"], f"{s!r} is not shown on {page}"
    screenshot(page, shot)
    return res
