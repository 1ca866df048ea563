"""The page of ``las2 serve`` in a real browser: Debian's Chromium, headless, driven by Playwright.

It opens the page, uploads scikit-image's Motorcycle pair with a camera, waits for the colour disparity and the
3-D view, checks that the view is drawn and turns when dragged, that an error shows the CLI's line, and saves a
screenshot (``$LAS2_SERVE_SCREENSHOT``, when set, receives a 256-colour copy for the README).
Skips when no Chromium is installed (``apt-get install chromium``) or Playwright is missing.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from serve_helpers import ServerThread

pytest.importorskip("fastapi", reason="las2 serve needs the [serve] extra (FastAPI)")

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

# about the Middlebury 2014 Motorcycle camera at the quarter resolution scikit-image ships (741×500)
CAMERA = {"fx": "995", "cx": "311", "cy": "255", "baseline": "0.193", "doffs": "31"}

BACKGROUND = (0x10, 0x13, 0x1A)  # the 3-D view's empty colour


def chromium() -> str:
    """The Chromium executable ($LAS2_CHROMIUM or the first on PATH), or skip saying how to get one."""
    path = os.environ.get("LAS2_CHROMIUM") or next(filter(None, map(shutil.which, CHROMIUM_NAMES)), None)
    if not path:
        pytest.skip(
            "no Chromium found (looked for $LAS2_CHROMIUM and " + ", ".join(CHROMIUM_NAMES) + " on PATH); "
            "install it with `apt-get install chromium` to run the browser test"
        )
    return path


def canvas_stats(page) -> dict:
    """Pixels of the 3-D canvas that are not background, and a checksum of the canvas."""
    return page.evaluate(
        """([r, g, b]) => {
            const canvas = document.getElementById('cloud');
            const data = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
            let lit = 0, sum = 0;
            for (let i = 0; i < data.length; i += 4) {
                if (data[i] !== r || data[i + 1] !== g || data[i + 2] !== b) lit++;
                sum = (sum * 31 + data[i] + 7 * data[i + 1] + 13 * data[i + 2]) % 1000000007;
            }
            return { lit, total: data.length / 4, sum };
        }""",
        list(BACKGROUND),
    )


@pytest.mark.slow
def test_page_shows_disparity_and_a_turning_point_cloud(matcher, tmp_path: Path) -> None:
    executable = chromium()
    playwright = pytest.importorskip("playwright.sync_api", reason="the browser test needs playwright (las2[dev])")
    from skimage.data import stereo_motorcycle

    from las2.serve.app import create_app

    left, right, _ = stereo_motorcycle()
    Image.fromarray(left).save(tmp_path / "im0.png")
    Image.fromarray(right).save(tmp_path / "im1.png")
    Image.fromarray(np.ascontiguousarray(right[:, :700])).save(tmp_path / "narrow.png")
    shot = tmp_path / "serve-page.png"

    with ServerThread(create_app(matcher)) as server, playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable, headless=True, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.goto(server.url + "/")
            page.wait_for_function("document.getElementById('health').textContent.startsWith('model')")
            page.set_input_files("#left-file", str(tmp_path / "im0.png"))
            page.set_input_files("#right-file", str(tmp_path / "im1.png"))
            page.click("#camera summary")
            page.select_option("#camera-kind", "numbers")
            for name, value in CAMERA.items():
                page.fill(f"#{name}", value)
            page.click("#run")
            page.wait_for_selector("#results[data-shown]", state="attached", timeout=180_000)

            assert page.evaluate("document.getElementById('disparity-img').naturalWidth") == 741
            assert page.evaluate("document.getElementById('confidence-img').naturalHeight") == 500
            assert int(page.get_attribute("#cloud", "data-drawn")) > 50_000
            before = canvas_stats(page)
            assert before["lit"] > 0.2 * before["total"], before  # the canvas is not blank
            assert page.is_hidden("#error")
            assert "px" in page.text_content("#range-hi") and "s for this pair" in page.text_content("#timing")
            assert page.get_attribute("#download-ply", "download") == "im0.ply"
            assert "metres" in page.text_content("#cloud-note")

            page.locator("#cloud").scroll_into_view_if_needed()
            box = page.locator("#cloud").bounding_box()
            x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            page.mouse.move(x, y)
            page.mouse.down()
            page.mouse.move(x - 45, y - 12, steps=6)
            page.mouse.up()
            page.wait_for_timeout(200)
            turned = canvas_stats(page)
            assert turned["sum"] != before["sum"] and turned["lit"] > 0.1 * turned["total"]  # it rotated
            page.screenshot(path=str(shot), full_page=True)
            page.mouse.wheel(0, -300)
            page.wait_for_timeout(200)
            assert canvas_stats(page)["sum"] != turned["sum"]  # it zoomed
            print(f"page: pair shown {page.get_attribute('#results', 'data-seconds')} s after sending")

            # an error appears on the page as the CLI's one line
            page.set_input_files("#right-file", str(tmp_path / "narrow.png"))
            page.click("#run")
            page.wait_for_selector("#error:not([hidden])", timeout=60_000)
            message = page.text_content("#error")
            assert message.startswith("las2: error: left and right images differ in size: 741×500 vs 700×500")
        finally:
            browser.close()

    assert shot.stat().st_size > 10_000
    target = os.environ.get("LAS2_SERVE_SCREENSHOT")
    if target:  # the README's copy: 960 px wide, 256 colours
        image = Image.open(shot).convert("RGB")
        image = image.resize((960, round(image.height * 960 / image.width)), Image.LANCZOS)
        image.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(target, optimize=True)
