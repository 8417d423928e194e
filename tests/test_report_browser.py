"""The report opened in a real browser (headless Chromium, software WebGL), copied alone to
another folder and with every host name unresolvable: it draws its 3-D views, the
correspondence view answers a hover, and nothing logs an error. Skipped when chromium
is not installed."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from genanalysis.viz import data
from genanalysis.viz.report import report_stage
from genanalysis.viz.synthetic import make_synthetic_workspace

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed "
                                "(apt-get install -y chromium) so the report cannot be opened in a browser")

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
         "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--host-resolver-rules=MAP * ~NOTFOUND", "--virtual-time-budget=20000"]


def _chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp / f"profile_{len(list(tmp.glob('profile_*')))}"
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=180)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    ws = make_synthetic_workspace(root / "ws", count=3, n=100, steps=3)
    result = report_stage(ws.root, size=120)
    alone = root / "elsewhere" / "copy.html"  # the file alone, away from the workspace
    alone.parent.mkdir()
    shutil.copy(result.index, alone)
    weight = float(data.read_match(ws, "table_00", "table_01").weight[3])
    shutil.rmtree(ws.root)  # nothing the page shows may come from the workspace
    return weight, alone, root


def test_report_draws_its_views_and_answers_a_hover(report):
    weight, page, root = report
    run = _chromium(root, "--dump-dom", page.resolve().as_uri() + "#selftest")
    dom = run.stdout
    body = re.search(r"<body[^>]*>", dom)
    assert body, f"no page (rc {run.returncode}): {run.stderr[-2000:]}"
    # four figures drawn (collection, correspondences, fields, training), no error seen by the page
    assert 'data-plots="4"' in body.group(0) and 'data-errors="0"' in body.group(0), body.group(0)
    assert dom.count("<canvas") >= 3  # the WebGL scenes exist
    # the hover on source sample 3 of the first pair drew its match and printed its weight
    status = re.search(r'<p id="corr-status" data-sample="3">([^<]*)</p>', dom)
    assert status, "the correspondence view did not answer the hover"
    assert status.group(1).startswith("table_00 sample 3 \u2192 table_01: weight ")
    shown = float(re.search(r"weight ([0-9.]+)", status.group(1)).group(1))
    assert shown == pytest.approx(weight, abs=1e-3)  # the weight in the match file


def test_report_screenshot_shows_pictures_and_no_console_error(report):
    _, page, root = report
    shot = root / "shot.png"
    run = _chromium(root, "--enable-logging=stderr", "--v=0", f"--screenshot={shot}", "--window-size=1200,2400",
                    page.resolve().as_uri())
    assert shot.exists(), f"chromium wrote no screenshot (rc {run.returncode}): {run.stderr[-2000:]}"
    page_errors = [line for line in run.stderr.splitlines()
                   if "Uncaught" in line or "net::ERR_" in line or ("CONSOLE" in line and "rror" in line
                                                                     and "GL Driver" not in line)]
    assert page_errors == [], "\n".join(page_errors)
    a = np.asarray(Image.open(shot).convert("RGB"))
    assert len(np.unique(a.reshape(-1, 3), axis=0)) > 100  # a rendered page with pictures, not a blank one
