"""The report opened in a real headless browser: every figure loads, the page reports no breakage,
and a screenshot is saved for a person to look at (tmp dir, copied to /tmp/report_screenshot.png)."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run", "--hide-scrollbars", "--virtual-time-budget=10000"]


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine (Debian package: chromium)")
def test_report_loads_in_headless_chromium(weak_run, tmp_path):
    _, _, out = weak_run
    page = (out / "report.html").resolve().as_uri()
    shot = tmp_path / "report.png"
    # one browser run: the DOM after the load event (the page's own image check has run) and a screenshot
    done = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}",
                           "--window-size=1280,4000", "--dump-dom", page], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    marker = re.search(r'<p id="load-check"[^>]*>', done.stdout)
    assert marker, "the page's load check did not run"
    tag = marker.group(0)
    assert 'data-status="ok"' in tag and 'data-broken="0"' in tag, tag
    n = int(re.search(r'data-images="(\d+)"', tag).group(1))
    assert n == done.stdout.count("<img") and n >= 5
    assert shot.exists() and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 50_000
    try:
        shutil.copy(shot, Path("/tmp/report_screenshot.png"))
    except OSError:
        pass
