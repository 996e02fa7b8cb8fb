"""The web page in a real headless Chromium against a real ``jacquard serve``: upload a prediction file,
wait for it to finish, and find the success rate SGT gives and the scenes drawn green and red."""

from __future__ import annotations

import base64
import io
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from jacquard.formats.jacquard import JacquardDataset, group_grasps
from jacquard.grasp import Grasp
from jacquard.sgt.predictions import PEER_RESOLUTION, Prediction, write_jacquard_output
from jacquard.sgt.report import sgt_file
from jacquard.visualize import FAILURE_COLOUR, SUCCESS_COLOUR

from .test_service_scenes import generated_dataset

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
TOKEN = "s3cret-token-0123456789"
CHROME_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic")


def need_browser() -> None:
    """Skip without Chromium, its driver or Selenium; under CI (``CI`` set) fail instead."""
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.is_file()]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package")
    if missing:
        reason = (f"the browser test needs {', '.join(missing)} (Debian: apt-get install chromium "
                  "chromium-driver; pip install -e '.[test]')")
        if os.environ.get("CI"):
            pytest.fail(reason + "; CI must run it")
        pytest.skip(reason)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def running_server(dataset: Path, folder: Path, *args: str) -> Iterator[str]:
    """``jacquard serve`` in its own process on a free loopback port; its base URL."""
    port = free_port()
    log = (folder / "server.log").open("w")
    server = subprocess.Popen([sys.executable, "-m", "jacquard.cli", "serve", "--dataset", str(dataset),
                               "--port", str(port), "--db", str(folder / "service.sqlite"), *args],
                              stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            assert server.poll() is None, (folder / "server.log").read_text()
            try:
                if httpx.get(f"{url}/api/v1/health", timeout=1).status_code in (200, 401):
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, "the server did not answer within 60 s"
            time.sleep(0.2)
        yield url
    finally:
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        log.close()


@contextmanager
def chromium(profile: Path, width: int = 1280, height: int = 1000):
    """Debian's headless Chromium through its own chromedriver (Selenium downloads nothing)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in CHROME_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={profile}")
    options.add_argument(f"--window-size={width},{height}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})  # console errors: CSP violations
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    try:
        yield driver
    finally:
        driver.quit()


def prediction_file(dataset: Path, out: Path) -> Path:
    """Per scene: two labelled positions (mostly succeed), one shifted off the object (fails), in the
    peers' ``--jacquard-output`` format, so at 1024 px: the page must scale them to draw them."""
    predictions = []
    for scene in JacquardDataset(dataset):
        groups = group_grasps(scene.grasps)
        width = scene.rgb.shape[1]
        grasps = [Grasp(g.x, g.y, g.theta, g.opening, g.jaws[0]) for g in groups[:2]]
        grasps.append(Grasp(width * 0.1, width * 0.1, 30.0, width * 0.15, width * 0.05))
        factor = PEER_RESOLUTION / width
        predictions += [Prediction(scene.name, g.resized(factor), len(predictions)) for g in grasps]
    write_jacquard_output(predictions, out)
    return out


def wait_for(driver, condition, timeout: float, what: str):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout, poll_frequency=0.2).until(condition, message=what)


def upload_and_wait(driver, url: str, predictions: Path, resolution: int | None = None,
                    timeout: float = 180) -> str:
    """Open the page, upload ``predictions`` through its form, wait for its submission to be done and
    every scene picture to be drawn; the submission's id."""
    from selenium.webdriver.common.by import By

    driver.get(url + "/")
    wait_for(driver, lambda d: d.find_elements(By.ID, "upload-file"), 20, "the upload form")
    driver.find_element(By.ID, "upload-file").send_keys(str(predictions))
    if resolution is not None:
        driver.find_element(By.ID, "upload-resolution").send_keys(str(resolution))
    driver.find_element(By.ID, "upload-button").click()
    wait_for(driver, lambda d: "#/submissions/" in d.current_url, 30, "the submission page")
    wait_for(driver, lambda d: d.find_element(By.ID, "sub-status").text.lower() == "done", timeout,
             "the submission to finish")
    finished = ".scene-card img[data-drawn], .scene-card .no-image"  # drawn, or why not
    wait_for(driver, lambda d: d.find_elements(By.CSS_SELECTOR, ".scene-card") and len(
        d.find_elements(By.CSS_SELECTOR, finished)) == len(d.find_elements(By.CSS_SELECTOR, ".scene-card")),
        30, "every scene's picture")
    return driver.current_url.rsplit("/", 1)[-1]


def shown_picture(driver, scene: str) -> np.ndarray:
    """The picture the page shows for a scene, read back through a canvas (the page's content security
    policy lets no script fetch even its own blob URLs) and decoded."""
    script = """
        const img = document.querySelector(`.scene-card[data-scene="${arguments[0]}"] img`);
        const canvas = document.createElement("canvas");
        [canvas.width, canvas.height] = [img.naturalWidth, img.naturalHeight];
        canvas.getContext("2d").drawImage(img, 0, 0);
        return canvas.toDataURL("image/png").split(",")[1];"""
    data = base64.b64decode(driver.execute_script(script, scene))
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def pixels(image: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int((image == colour).all(axis=2).sum())


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return generated_dataset(tmp_path_factory)


def test_page_uploads_a_file_and_shows_sgt_success_rate_and_drawn_scenes(dataset, tmp_path):
    need_browser()
    from selenium.webdriver.common.by import By

    predictions = prediction_file(dataset, tmp_path / "predictions.txt")
    expected = sgt_file(dataset, predictions, resolution=PEER_RESOLUTION)
    assert 0 < expected.success_rate < 1  # both colours must be drawn
    with running_server(dataset, tmp_path) as url, chromium(tmp_path / "profile") as driver:
        sid = upload_and_wait(driver, url, predictions, resolution=PEER_RESOLUTION)
        api = httpx.get(f"{url}/api/v1/submissions/{sid}").json()
        assert api["status"] == "done" and api["done"] == api["predictions"] == len(expected.outcomes)
        assert api["success_rate"] == pytest.approx(expected.success_rate, abs=1e-12)
        shown = driver.find_element(By.ID, "success-rate")
        assert float(shown.get_attribute("data-value")) == pytest.approx(api["success_rate"], abs=1e-12)
        assert shown.text == f"{100 * expected.success_rate:.1f} %"
        rect = driver.find_element(By.ID, "rect-accuracy")
        assert float(rect.get_attribute("data-value")) == pytest.approx(api["rect_accuracy"])
        driver.save_screenshot(str(tmp_path / "page.png"))
        for scene in api["scenes"]:
            picture = shown_picture(driver, scene["scene"])
            assert picture.shape == (64, 64, 3)
            mine = [o for p, o in expected.rows() if p.scene == scene["scene"]]
            successes = sum(o.success for o in mine)
            assert (pixels(picture, SUCCESS_COLOUR) > 5) == (successes > 0), scene
            assert (pixels(picture, FAILURE_COLOUR) > 5) == (successes < len(mine)), scene
        log = [e["message"] for e in driver.get_log("browser")]
        refused = [m for m in log if "Content Security Policy" in m]
        assert refused == []  # the page works under its own policy: nothing of it is blocked
        listing = driver.find_element(By.LINK_TEXT, "Submissions")
        listing.click()
        wait_for(driver, lambda d: d.find_elements(By.CSS_SELECTOR, f'tr[data-id="{sid}"]'), 20, "the list")
        row = driver.find_element(By.CSS_SELECTOR, f'tr[data-id="{sid}"]')
        assert f"{100 * expected.success_rate:.1f} %" in row.text and "predictions.txt" in row.text


def test_page_asks_for_a_token_and_sends_it(dataset, tmp_path):
    need_browser()
    from selenium.webdriver.common.by import By

    (tmp_path / "tokens").write_text(TOKEN + "\n")
    with running_server(dataset, tmp_path, "--token-file", str(tmp_path / "tokens")) as url, \
            chromium(tmp_path / "profile") as driver:
        assert httpx.get(f"{url}/api/v1/submissions").status_code == 401
        driver.get(url + "/")
        wait_for(driver, lambda d: d.find_element(By.ID, "token-box").is_displayed(), 20, "the token box")
        driver.find_element(By.ID, "token-input").send_keys("wrong")
        driver.find_element(By.CSS_SELECTOR, "#token-form button").click()
        wait_for(driver, lambda d: "refused" in d.find_element(By.ID, "token-message").text, 20, "refusal")
        driver.find_element(By.ID, "token-input").send_keys(TOKEN)
        driver.find_element(By.CSS_SELECTOR, "#token-form button").click()
        wait_for(driver, lambda d: "scenes" in d.find_element(By.ID, "server-info").text, 20, "server line")
        assert not driver.find_element(By.ID, "token-box").is_displayed()
        assert driver.execute_script("return localStorage.getItem('jacquard.token')") == TOKEN
        driver.refresh()  # the token is kept
        wait_for(driver, lambda d: "scenes" in d.find_element(By.ID, "server-info").text, 20, "server line")
        assert not driver.find_element(By.ID, "token-box").is_displayed()

