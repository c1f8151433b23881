"""A run's trace opened with the shipped layout (docs/foxglove_layout.json) in a real viewer:
Lichtblick, the open-source fork of Foxglove Studio, served on 127.0.0.1 and shown in headless
Chromium; the fish's bodies must be drawn in the 3D panel (body-coloured pixels about the
followed head) and each plot must draw its series (pixels of the series' colours).

It runs only where ROBOFISH_LICHTBLICK_WEB names a built Lichtblick web app (the `web/.webpack`
folder its `yarn web:build:prod` writes), with Debian's chromium and chromium-driver and the
PyPI packages selenium and rangehttpserver (Lichtblick reads a remote file by HTTP range
requests); CI has none of them and skips it: tests/test_scene_render.py checks the same scene
and plots drawn from the trace by figures/scene_render.py.  docs/foxglove.md, "Seen in
Lichtblick", says how the build was made.  ROBOFISH_LICHTBLICK_SCREENSHOT=FILE keeps the
screenshot the test checked."""
from __future__ import annotations

import functools
import os
import shutil
import threading
import time
import urllib.parse
from http.server import ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

WEB = os.environ.get("ROBOFISH_LICHTBLICK_WEB", "")
pytestmark = pytest.mark.skipif(not (WEB and (Path(WEB) / "index.html").is_file()
                                     and shutil.which("chromium") and shutil.which("chromedriver")),
                                reason="no built Lichtblick (ROBOFISH_LICHTBLICK_WEB) or no chromium/chromedriver")

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / "docs" / "foxglove_layout.json"
SCENARIO = ROOT / "scenarios" / "actuator_fault.toml"
SEEK = 12.0          # s: 2 s after the fault starts
WINDOW = (1600, 900)
TIMEOUT = 240.0      # s for the app to load, read the trace and draw
# Lichtblick's first series colours (the layout gives the joints' own) and the joints'
SERIES_RGB = {"Plot!speeds": [(0x4e, 0x98, 0xe2), (0xf5, 0x77, 0x4d)], "Plot!power": [(0x4e, 0x98, 0xe2)],
              "Plot!joints": [(0x1f, 0x77, 0xb4), (0xff, 0x7f, 0x0e), (0x2c, 0xa0, 0x2c), (0xd6, 0x27, 0x28)]}
MIN_BODY_PIXELS = 150    # of the orange bodies, seen from the layout's camera 2.5 m away
MIN_SERIES_PIXELS = 150  # of each series' line


def body_pixels(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the bodies' orange (BODY_COLOR, lit and shaded by the 3D panel)."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return (r > 190) & (g > 90) & (g < 185) & (b < 110) & (r - g > 40)


def near(rgb: np.ndarray, colour, tol: int = 30) -> np.ndarray:
    return np.abs(rgb.astype(int) - np.array(colour)).max(axis=-1) <= tol


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """The build, the trace of scenarios/actuator_fault.toml and the layout, served on 127.0.0.1."""
    range_server = pytest.importorskip("RangeHTTPServer")
    from robofish_cosim.experiments.single_run.run import run_scenario
    base = tmp_path_factory.mktemp("lichtblick")
    assert run_scenario(SCENARIO, base / "run", plots=False).status == "complete"
    site = base / "site"
    site.mkdir()
    for f in Path(WEB).iterdir():
        (site / f.name).symlink_to(f.resolve())
    shutil.copy(base / "run" / "trace.mcap", site / "trace.mcap")
    shutil.copy(LAYOUT, site / "foxglove_layout.json")
    handler = functools.partial(range_server.RangeRequestHandler, directory=str(site))
    handler.log_message = lambda *a, **k: None
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()


def screenshot(driver) -> np.ndarray:
    import io
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB"))


def panel_boxes(driver) -> dict[str, tuple[int, int, int, int]]:
    """panel id -> (x, y, width, height) in CSS pixels (the device's pixel ratio is 1)."""
    boxes = driver.execute_script(
        "return [...document.querySelectorAll('[data-testid^=\"panel-mouseenter-container \"]')].map(e => {"
        "const r = e.getBoundingClientRect(); return [e.getAttribute('data-testid').split(' ')[1],"
        " r.x, r.y, r.width, r.height];});")
    return {b[0]: tuple(int(round(v)) for v in b[1:]) for b in boxes}


def crop(img: np.ndarray, box) -> np.ndarray:
    x, y, w, h = box
    return img[y + 30:y + h, x:x + w]  # below the panel's toolbar


def headless_chromium():
    """Debian's Chromium driven by chromedriver, headless at WINDOW, WebGL in software, and no
    network beyond loopback (the flags keep Chromium from calling out)."""
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium")
    for flag in ("--headless=new", "--no-sandbox", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-dev-shm-usage",
                 f"--window-size={WINDOW[0]},{WINDOW[1]}", "--force-device-scale-factor=1"):
        opts.add_argument(flag)
    return webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)


def test_lichtblick_draws_the_fish_and_the_plots_of_the_shipped_layout(served):
    driver = headless_chromium()
    try:
        query = {"ds": "remote-file", "ds.url": served + "trace.mcap", "layoutUrl": served + "foxglove_layout.json",
                 "time": f"1970-01-01T00:00:{SEEK:06.3f}Z"}
        driver.get(served + "?" + urllib.parse.urlencode(query))
        deadline, img, boxes = time.monotonic() + TIMEOUT, None, {}
        while time.monotonic() < deadline:
            time.sleep(3.0)
            boxes = panel_boxes(driver)
            if not {"3D!fish", *SERIES_RGB} <= set(boxes):
                continue
            img = screenshot(driver)
            drawn = body_pixels(crop(img, boxes["3D!fish"])).sum() >= MIN_BODY_PIXELS and all(
                near(crop(img, boxes[p]), c).sum() >= MIN_SERIES_PIXELS for p, cs in SERIES_RGB.items() for c in cs)
            if drawn:
                time.sleep(3.0)  # let the last frames settle
                img = screenshot(driver)
                break
        assert img is not None, f"the layout's panels never appeared (panels: {sorted(boxes)})"
        keep = os.environ.get("ROBOFISH_LICHTBLICK_SCREENSHOT")
        if keep:
            from PIL import Image
            Image.fromarray(img).save(keep)
        three_d = crop(img, boxes["3D!fish"])
        bodies = body_pixels(three_d)
        assert bodies.sum() >= MIN_BODY_PIXELS, f"{bodies.sum()} body-coloured pixels in the 3D panel"
        rows, cols = np.nonzero(bodies)
        h, w = bodies.shape
        # the camera follows the head: the fish is about the middle of the panel
        assert 0.25 < cols.mean() / w < 0.75 and 0.25 < rows.mean() / h < 0.75, (cols.mean() / w, rows.mean() / h)
        for panel, colours in SERIES_RGB.items():
            for c in colours:
                n = near(crop(img, boxes[panel]), c).sum()
                assert n >= MIN_SERIES_PIXELS, f"{panel}: {n} pixels of the series colour {c}"
    finally:
        driver.quit()
