"""Opening a report page in headless Chromium (Debian's ``chromium``): console messages, remote
requests (from Chromium's net log, less those a blank page makes: the browser's own), DOM."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from matplotlib.image import imread

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install -y chromium): the page is not "
    "opened in a real browser")


def _chromium(page: Path, profile: Path, netlog: Path) -> tuple[str, str]:
    assert CHROMIUM is not None
    r = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={profile}",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
         "--disable-default-apps", "--disable-extensions", "--enable-logging=stderr", "--v=0",
         f"--log-net-log={netlog}", "--virtual-time-budget=3000", "--window-size=1200,2400",
         f"--screenshot={page.parent / 'screenshot.png'}", "--dump-dom", page.resolve().as_uri()],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout, r.stderr


def _remote_hosts(netlog: Path) -> set[str]:
    urls = re.findall(r'"url":"(https?://[^"/]+)', netlog.read_text(errors="replace"))
    return set(urls)


def console_messages(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ":CONSOLE" in ln]


def check_page_in_chromium(page: Path, tmp_path: Path) -> str:
    """Open ``page``; assert no console message, no remote request beyond the browser's own,
    the scrubber initialised, the trajectory and any strip rendered (images decoded)."""
    blank = tmp_path / "blank.html"
    blank.write_text("<!doctype html><html><body>x</body></html>")
    _chromium(blank, tmp_path / "profile", tmp_path / "net0.json")
    dom, err = _chromium(page, tmp_path / "profile", tmp_path / "net1.json")
    assert console_messages(err) == []
    assert _remote_hosts(tmp_path / "net1.json") - _remote_hosts(tmp_path / "net0.json") == set()
    assert 'data-scrubber="ready"' in dom
    shown = re.search(r'data-images="(\d+) shown, (\d+) broken"', dom)
    assert shown is not None and int(shown[2]) == 0 and int(shown[1]) >= 5, shown
    assert re.search(r'id="scrub-info">t = [0-9.]+ s', dom)
    for src in re.findall(r'<img[^>]+src="([^"]+)"', dom):
        assert not re.match(r"[a-z]+://", src), src  # every image is a local file
        assert (page.parent / src).exists(), src
    shot = imread(page.parent / "screenshot.png")
    assert shot.shape[0] >= 2000 and float(shot[..., :3].std()) > 0.05
    return dom
