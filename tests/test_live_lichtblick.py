"""The live view (`robofish run --live`) in a real viewer: Lichtblick, served on 127.0.0.1 and
shown in headless Chromium, connected to the run's WebSocket server with the shipped layout;
the fish's bodies must be drawn in the 3D panel and each plot must draw its series while
the run swims (pixels, as tests/test_lichtblick_view.py checks the trace).

It runs only where ROBOFISH_LICHTBLICK_WEB names a built Lichtblick web app, with Debian's
chromium and chromium-driver and selenium (tests/test_lichtblick_view.py says more); CI has
none of them and skips it: tests/test_live_view.py checks the protocol itself.
ROBOFISH_LICHTBLICK_SCREENSHOT=FILE keeps the screenshot (docs/foxglove_live.png is one)."""
from __future__ import annotations

import functools
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import urllib.parse
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from test_lichtblick_view import (LAYOUT, MIN_BODY_PIXELS, MIN_SERIES_PIXELS, ROOT, SERIES_RGB, WEB,
                                  body_pixels, crop, headless_chromium, near, panel_boxes, pytestmark,
                                  screenshot)  # noqa: F401

SCENARIO = ROOT / "scenarios" / "actuator_fault.toml"
TIMEOUT = 240.0  # s for the app to load, connect and draw (software WebGL on a loaded machine)


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def _shot(driver):
    """A screenshot; Chromium's renderer, busy with the stream, may miss the first requests."""
    for _ in range(5):
        try:
            return screenshot(driver)
        except Exception:  # (selenium's TimeoutException)
            time.sleep(2.0)
    return screenshot(driver)


def test_lichtblick_draws_the_live_run_with_the_shipped_layout(tmp_path):
    pytest.importorskip("selenium.webdriver")
    site = tmp_path / "site"
    site.mkdir()
    for f in Path(WEB).iterdir():
        (site / f.name).symlink_to(f.resolve())
    shutil.copy(LAYOUT, site / "foxglove_layout.json")
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(site)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    served = f"http://127.0.0.1:{httpd.server_address[1]}/"
    run = subprocess.Popen([sys.executable, "-m", "robofish_cosim.cli", "run", str(SCENARIO), "--out",
                            str(tmp_path / "run"), "--quiet", "--duration", "60", "--live", "--live-port", "0",
                            "--realtime", "0.5", "--live-hold", "30"],
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    driver = None
    try:
        line = run.stderr.readline()
        found = re.match(r"live view: (ws://127\.0\.0\.1:\d+)$", line.strip())
        assert found, line
        driver = headless_chromium()
        query = {"ds": "foxglove-websocket", "ds.url": found.group(1), "layoutUrl": served + "foxglove_layout.json"}
        driver.get(served + "?" + urllib.parse.urlencode(query))
        deadline, img, boxes, drawn = time.monotonic() + TIMEOUT, None, {}, False
        while time.monotonic() < deadline and not drawn:
            time.sleep(4.0)
            boxes = panel_boxes(driver)
            if {"3D!fish", *SERIES_RGB} <= set(boxes):
                img = _shot(driver)
                drawn = body_pixels(crop(img, boxes["3D!fish"])).sum() >= MIN_BODY_PIXELS and all(
                    near(crop(img, boxes[p]), c).sum() >= MIN_SERIES_PIXELS for p, cs in SERIES_RGB.items()
                    for c in cs)
        assert img is not None, f"the layout's panels never appeared (panels: {sorted(boxes)})"
        keep = os.environ.get("ROBOFISH_LICHTBLICK_SCREENSHOT")
        if keep:
            from PIL import Image
            Image.fromarray(img).save(keep)
        bodies = body_pixels(crop(img, boxes["3D!fish"])).sum()
        assert bodies >= MIN_BODY_PIXELS, f"{bodies} body-coloured pixels in the 3D panel"
        for panel, colours in SERIES_RGB.items():
            for c in colours:
                n = near(crop(img, boxes[panel]), c).sum()
                assert n >= MIN_SERIES_PIXELS, f"{panel}: {n} pixels of the series colour {c}"
    finally:
        if driver is not None:
            driver.quit()
        run.terminate()
        run.wait(timeout=30)
        httpd.shutdown()
        httpd.server_close()
