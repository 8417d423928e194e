"""The report opened in a real browser (headless Chromium): renders, no console
errors, every image present and non-blank. Skipped when chromium is not installed."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from genanalysis.viz.report import report_stage
from genanalysis.viz.synthetic import make_synthetic_workspace

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed "
                                "(apt-get install -y chromium) so the report cannot be opened in a browser")

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--allow-file-access-from-files"]


def _chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp / f"profile_{len(list(tmp.glob('profile_*')))}"
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=120)


def _distinct_colours(path: Path) -> int:
    a = np.asarray(Image.open(path).convert("RGB"))
    return len(np.unique(a.reshape(-1, 3), axis=0))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    ws = make_synthetic_workspace(root / "ws", count=3, n=100, steps=3)
    return report_stage(ws.root, size=120), root


def test_report_renders_in_chromium_without_console_errors(report):
    result, root = report
    url = result.index.resolve().as_uri()
    shot = root / "shot.png"
    run = _chromium(root, "--enable-logging=stderr", "--v=0", f"--screenshot={shot}", "--window-size=1200,2400",
                    url)
    assert shot.exists(), f"chromium wrote no screenshot (rc {run.returncode}): {run.stderr[-2000:]}"
    # the page has no script, so any console message from it (Chromium logs console.error and
    # uncaught exceptions alike as "INFO:CONSOLE") is a fault
    page_errors = [line for line in run.stderr.splitlines()
                   if "Uncaught" in line or ":CONSOLE" in line or "net::ERR_" in line]
    assert page_errors == [], "\n".join(page_errors)
    assert _distinct_colours(shot) > 100  # a rendered page with pictures, not a blank one


def test_dom_images_exist_and_are_not_blank(report):
    result, root = report
    run = _chromium(root, "--dump-dom", result.index.resolve().as_uri())
    dom = run.stdout
    assert "<h1>GenAnalysis report</h1>" in dom, run.stderr[-2000:]
    for anchor in ("collection", "correspondences", "fields", "interpolation", "training", "metrics"):
        assert f'id="{anchor}"' in dom
    srcs = re.findall(r'<img src="([^"]+)"', dom)
    assert len(srcs) == result.images > 10
    for s in srcs:
        path = result.index.parent / s
        assert path.is_file(), f"{s} referenced but missing"
        assert _distinct_colours(path) > 1, f"{s} is a single colour"
