"""Real-browser check of the viewer: headless Chromium renders the robot (not a blank canvas)."""

from __future__ import annotations

import http.server
import os
import shutil
import subprocess
import sys
import tempfile
import threading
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


def screenshot(url: str, out: Path, budget_ms: int = 8000, live: bool = False) -> np.ndarray:
    """Load ``url`` in headless Chromium (software WebGL) and return the RGB screenshot.

    A static page renders within a virtual-time budget. A live meshcat page never goes
    idle (its websocket stays open, and current Chromium then never ends a virtual-time
    budget), so it is loaded in an iframe of a local page whose ``load`` event a slow
    image holds back ``budget_ms``: the screenshot is taken once the scene has streamed
    in (``--timeout`` only bounds the whole load).

    One retry on a timeout: Chromium's first launch on a fresh machine builds its font
    and shader caches, which on a slow 2-core runner has taken longer than the limit
    (seen once in CI; the same test then passed in 31 s)."""
    holder = _DelayedPage(url, budget_ms / 1e3) if live else None
    timing = ["--timeout=60000"] if live else [f"--virtual-time-budget={budget_ms}"]
    try:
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
                            *timing, f"--screenshot={out}",
                            holder.url if holder else url,
                        ],
                        check=True, capture_output=True, timeout=120,
                    )  # fmt: skip
                    break
                except subprocess.TimeoutExpired:
                    if attempt == 1:
                        raise
    finally:
        if holder is not None:
            holder.close()
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


class _DelayedPage:
    """A local page showing ``url`` in a full-window iframe, whose load event a hidden
    image delays by ``delay_s`` (served by a thread of this process)."""

    def __init__(self, url: str, delay_s: float) -> None:
        page = (
            '<html><body style="margin:0;overflow:hidden">'
            f'<iframe src="{url}" style="border:0;width:800px;height:600px"></iframe>'
            '<img src="/slow" style="display:none"></body></html>'
        ).encode()

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:
                if self.path.startswith("/slow"):
                    time.sleep(delay_s)
                    body, kind = b"GIF89a\x01\x00\x01\x00\x00\x00\x00;", "image/gif"
                else:
                    body, kind = page, "text/html"
                self.send_response(200)
                self.send_header("Content-Type", kind)
                self.end_headers()
                self.wfile.write(body)

        self._server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()
        self.url = f"http://127.0.0.1:{self._server.server_address[1]}/"

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()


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
        img = screenshot(url, tmp_path / "live.png", live=True)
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
