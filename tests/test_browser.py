"""Real-browser check of the viewer: headless Chromium renders the robot (not a blank canvas)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    if os.environ.get("CI"):
        raise RuntimeError("CI needs Chromium for the browser test: apt-get install -y chromium")
    pytest.skip("Chromium not installed (apt-get install -y chromium)", allow_module_level=True)

from PIL import Image  # noqa: E402


def screenshot(url: str, out: Path, budget_ms: int = 8000) -> np.ndarray:
    """Load ``url`` in headless Chromium (software WebGL) and return the RGB screenshot.

    One retry on a timeout: Chromium's first launch on a fresh machine builds its font
    and shader caches, which on a slow 2-core runner has taken longer than the limit
    (seen once in CI; the same test then passed in 31 s)."""
    for attempt in range(2):
        with tempfile.TemporaryDirectory() as profile:
            try:
                subprocess.run(
                    [
                        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                        "--disable-quic", "--no-first-run", "--disable-background-networking",
                        "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={profile}", "--use-angle=swiftshader",
                        "--enable-unsafe-swiftshader", "--window-size=800,600",
                        f"--virtual-time-budget={budget_ms}", f"--screenshot={out}", url,
                    ],
                    check=True, capture_output=True, timeout=120,
                )  # fmt: skip
                break
            except subprocess.TimeoutExpired:
                if attempt == 1:
                    raise
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


def robot_pixels(img: np.ndarray) -> int:
    """Pixels of the default robot's orange links (lit, so a range around rgb(242,140,25))."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(
        np.count_nonzero((r > 150) & (g > 50) & (g < 0.8 * r) & (b < 0.45 * g) & (r - b > 100))
    )


def test_live_viewer_page_shows_the_robot(tmp_path: Path) -> None:
    """The meshcat page of a running demo shows the orange robot in a real browser."""
    demo = subprocess.Popen(
        [sys.executable, "-m", "qp_bimanual", "demo", "--duration", "400"],  # outlives a retry
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        url = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and url is None:
            line = demo.stdout.readline()
            if not line and demo.poll() is not None:
                break
            if line.startswith("meshcat viewer:"):
                url = line.split(":", 1)[1].strip()
        assert url, "the demo never printed its viewer URL"
        time.sleep(2.0)  # let the robot move a little
        img = screenshot(url, tmp_path / "live.png")
        assert robot_pixels(img) > 800, "the screenshot does not show the robot"
        assert img.std() > 10, "blank canvas"
    finally:
        demo.terminate()
        demo.wait(timeout=30)


def test_html_replay_is_self_contained_and_renders(tmp_path: Path) -> None:
    """`demo --headless --record` writes one HTML file that renders the robot offline."""
    html = tmp_path / "replay.html"
    subprocess.run(
        [sys.executable, "-m", "qp_bimanual", "demo", "--headless", "--duration", "2",
         "--record", str(html)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    text = html.read_text()
    assert "http://" not in text.replace("http://www.w3.org", "")  # nothing fetched from a server
    assert "animation" in text.lower()
    img = screenshot(html.as_uri(), tmp_path / "replay.png")
    assert robot_pixels(img) > 800
