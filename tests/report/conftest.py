"""A real headless Chromium (Debian's ``chromium`` + ``chromium-driver``) driven by selenium.

Skipped when the browser, its driver or selenium is missing, except in CI
(``PIEZOAVC_CI=1``, set by ``.ci/run``, which installs them): there a missing browser fails.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from piezoavc.cli import app

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-dev-shm-usage", "--window-size=1200,1600",
    # nothing may leave the page; a request that tries is still logged and fails the test
    "--host-resolver-rules=MAP * ~NOTFOUND",
]


def _find(*names: str) -> str | None:
    for n in names:
        p = shutil.which(n) or (n if os.path.isfile(n) else None)
        if p:
            return p
    return None


def _unavailable(reason: str):
    if os.environ.get("PIEZOAVC_CI") == "1":
        pytest.fail(f"headless browser test cannot run in CI: {reason}")
    pytest.skip(reason)


class Page:
    """What the browser saw of one report: requests, console, images, a screenshot."""

    def __init__(self, driver, url: str) -> None:
        self.driver = driver
        driver.get_log("performance")  # drop what came before
        driver.get_log("browser")
        driver.get(url)
        self.url = url
        self.title = driver.title
        # wait for every image to decode (or fail); an image that cannot decode rejects
        self.images = driver.execute_async_script("""
            const done = arguments[arguments.length - 1];
            const imgs = Array.from(document.images);
            Promise.all(imgs.map(i => i.decode().then(() => null, e => String(e)))).then(errs =>
                done(imgs.map((i, k) => ({alt: i.alt, complete: i.complete,
                                          width: i.naturalWidth, height: i.naturalHeight,
                                          scheme: i.src.split(':')[0], error: errs[k]}))));
        """)
        self.requests = []
        for entry in driver.get_log("performance"):
            msg = json.loads(entry["message"])["message"]
            if msg.get("method") == "Network.requestWillBeSent":
                self.requests.append(msg["params"]["request"]["url"])
        self.console = driver.get_log("browser")
        self.text = driver.find_element("tag name", "body").text

    def network_requests(self) -> list[str]:
        """Requests other than the report file itself and its data: URIs."""
        return [u for u in self.requests if not u.startswith("data:") and u != self.url]

    def screenshot(self, path: Path) -> Path:
        """Full-page PNG screenshot (Chrome DevTools ``Page.captureScreenshot``)."""
        metrics = self.driver.execute_cdp_cmd("Page.getLayoutMetrics", {})
        size = metrics.get("cssContentSize") or metrics["contentSize"]
        shot = self.driver.execute_cdp_cmd("Page.captureScreenshot", {
            "format": "png", "captureBeyondViewport": True,
            "clip": {"x": 0, "y": 0, "width": size["width"],
                     "height": min(size["height"], 12000), "scale": 1}})
        path.write_bytes(base64.b64decode(shot["data"]))
        return path


@pytest.fixture(scope="session")
def browser(tmp_path_factory):
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        _unavailable("selenium is not installed")
    chromium = _find("chromium", "/usr/bin/chromium", "chromium-browser")
    driver_bin = _find("chromedriver", "/usr/bin/chromedriver")
    if not chromium or not driver_bin:
        _unavailable("Debian's chromium and chromium-driver are not installed")
    os.environ.setdefault("SE_OFFLINE", "true")  # selenium manager must never download
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=driver_bin), options=opts)
    driver.set_page_load_timeout(60)
    driver.set_script_timeout(60)
    try:
        yield lambda path: Page(driver, Path(path).resolve().as_uri())
    finally:
        driver.quit()


# -- a result folder of every kind, made by the real commands (short runs) ------------------
TINY_SWEEP = """
[sweep]
name = "load"
seed = 5
[run]
seconds = 0.5
f0 = 110.0
[grid]
run.controller = ["A1", "H"]
"""


def _cli(*args) -> None:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, (args, r.output)


@pytest.fixture(scope="session")
def made(tmp_path_factory) -> dict[str, tuple[Path, object]]:
    """kind -> (folder, what the command returned or None)."""
    from piezoavc.simulation.rig import RigParams
    from piezoavc.studies.experiment import run_experiment_study
    from piezoavc.studies.reproduce import reproduce_table1
    from piezoavc.studies.simulate import run_simulation
    from piezoavc.sweeps.runner import run_sweep

    base = tmp_path_factory.mktemp("kinds")
    out: dict[str, tuple[Path, object]] = {}
    out["simulate"] = (base / "simulate", run_simulation(
        "A1", out=base / "simulate", seconds=0.5, f0=130.0, fs=2000.0, figures=False))
    out["table1"] = (base / "table1", reproduce_table1(base / "table1", seconds=0.3,
                                                       figures=False))
    params = RigParams(f0=120.0, fs=2000.0)
    out["experiment"] = (base / "experiment", run_experiment_study(
        out=base / "experiment", seeds=(0,), seconds=0.6, controllers=("A1e", "H"),
        params=params, figures=False))
    spec = base / "SWEEP.toml"
    spec.write_text(TINY_SWEEP)
    out["sweep"] = (base / "sweep", run_sweep(spec, base / "sweep", backend="serial",
                                              progress=False, figures=False))
    _cli("measure", "synth", "--out", base / "bench.csv")
    _cli("identify", "preisach", base / "bench.csv", "--out", base / "identify")
    out["identify"] = (base / "identify", None)
    _cli("actuator", "--out", base / "actuator", "--amplitude", 80, "--frequency", 90)
    out["actuator"] = (base / "actuator", None)
    _cli("run", "--controller", "A1", "--seconds", 0.5, "--out", base / "run")
    out["run"] = (base / "run", None)
    _cli("calibrate", "--backend", "virtual", "--seconds", 1, "--out", base / "calibrate")
    out["calibrate"] = (base / "calibrate", None)
    _cli("identify", "path", "--backend", "virtual", "--seconds", 2, "--out", base / "path")
    out["path"] = (base / "path", None)
    _cli("simulate", "--plant", "platform", "--controller", "A1", "--seconds", 1.5, "--out",
         base / "platform")
    out["platform"] = (base / "platform", None)
    _cli("study", "platform", "sensors", "--seconds", 4, "--out", base / "platform-study")
    out["platform-study"] = (base / "platform-study", None)
    from piezoavc.results import KINDS

    # the kinds only a multichannel backend writes (calibrate / identify path --backend
    # jack-multi) are made, loaded and reported in tests/realtime/test_multichannel_cli.py
    assert set(out) | {"calibrate-multi", "multipath"} == set(KINDS)
    return out
