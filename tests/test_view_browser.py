"""The live view in a real browser (headless Chromium through chromium-driver and selenium): while
``formation demo --view`` flies scenario 1, the page loads, shows the scenario's 5 vehicles, obstacles and
waypoints, reports positions that change and agree with the ground station's run directory at matching
times, and its screenshot lands in the demo's report.html; ``formation report RUN --view`` shows the same
run at a time typed into its slider.

The page's own state is read (``#formation-view-state``, the frame it drew), not pixels. .ci/run installs
Debian's chromium and chromium-driver; without them these tests skip, saying so on stderr."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import browser

from rundir import DEMO_GCS_DIR, REPORT_HTML, VIEW_PNG, load_trajectory, read_summary

ROOT = Path(__file__).resolve().parents[1]
FORMATION = str(Path(sys.executable).with_name("formation"))
BASE_PORT = 34000  # vehicles 34000+i, joystick +100, the page +200 (the demo tests use 33000-33500)
VIEW_PORT = BASE_PORT + 200
REPLAY_PORT = BASE_PORT + 201
TOLERANCE_M = 0.2  # the issue's: page vs run directory at matching times

if not browser.available():
    msg = (f"CHROMIUM MISSING: {browser.CHROMIUM} / {browser.CHROMEDRIVER} not found, so the live view's "
           "browser tests DO NOT RUN (apt-get install chromium chromium-driver; .ci/run installs them)")
    print(msg, file=sys.stderr)
    pytestmark = pytest.mark.skip(reason=msg)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """Fly scenario 1 at speed-up 4 with --view while a browser watches; returns what the page said."""
    out = tmp_path_factory.mktemp("view") / "run"
    cmd = [FORMATION, "demo", str(ROOT / "configs" / "scenario1.yaml"), "--speedup", "4", "--run-dir", str(out),
           "--ports", "base", "--base-port", str(BASE_PORT), "--joystick-port", str(BASE_PORT + 100),
           "--view", f"127.0.0.1:{VIEW_PORT}", "--quiet"]
    samples: list[dict] = []
    first = None
    resources: list[str] = []
    shot = False
    demo = None
    # the browser starts before the flight: its own start-up (a second or two of both cores) is not the
    # view's cost, and on a loaded 2-core machine it can make the flight's ticks late (a hold, as it should)
    with browser.headless_chromium() as driver:
        try:
            demo = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            browser.wait_for_port("127.0.0.1", VIEW_PORT, 90, alive=lambda: demo.poll() is None)
            driver.get(f"http://127.0.0.1:{VIEW_PORT}/")
            first = browser.wait_state(driver, lambda s: s.get("t_s") is not None, 60)
            browser.record_states(driver)
            deadline = time.monotonic() + 150
            while demo.poll() is None and time.monotonic() < deadline:
                st = browser.page_state(driver)
                if (not shot and st and st.get("clock") == "mission" and st.get("phase") == "engaged"
                        and st["t_s"] > 8.0):  # in flight, before the demo writes its report
                    browser.hide_notices(driver)
                    driver.save_screenshot(str(out / VIEW_PNG))
                    shot = True
                time.sleep(0.1)
            for st in browser.recorded_states(driver):  # every frame the page drew, kept by the page itself
                if st.get("clock") == "mission" and st.get("phase") == "engaged" and (
                        not samples or st["t_s"] != samples[-1]["t_s"]):
                    samples.append(st)
            resources = driver.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
        finally:
            log = ""
            if demo is not None:
                if demo.poll() is None:
                    demo.send_signal(signal.SIGINT)
                log, _ = demo.communicate(timeout=60)
    return {"out": out, "rc": demo.returncode, "log": log, "first": first, "samples": samples, "resources": resources}


@pytest.mark.slow
def test_the_live_page_shows_the_flight_as_the_run_directory_has_it(flown) -> None:
    # the demo's outcome is not this test's business (a machine too loaded for speed-up 5 holds and lands,
    # as it should): that it flew, engaged and wrote its run directory is
    assert flown["rc"] in (0, 1) and (flown["out"] / DEMO_GCS_DIR / "summary.json").exists(), flown["log"][-3000:]
    first = flown["first"]
    assert (first["vehicles"], first["obstacles"], first["waypoints"]) == (5, 3, 3)  # scenario1.yaml's
    assert first["sysids"] == [1, 2, 3, 4, 5]
    samples = flown["samples"]
    # every frame the page drew while engaged, recorded by the page itself (browser.record_states); how many
    # it draws depends on the machine's load (9 beside stress-ng --cpu 1, dozens on a quiet one), what is
    # checked does not: several frames spread over the flight, moving, each on a tick of the run directory
    assert len(samples) >= 3, f"the page drew only {len(samples)} engaged frames: {flown['log'][-2000:]}"
    t = np.array([s["t_s"] for s in samples])
    p = np.array([s["positions_m"] for s in samples])  # (k, 5, 3)
    assert p.shape[1:] == (5, 3)
    assert t[-1] - t[0] > 5.0
    assert float(np.max(np.linalg.norm(p[-1] - p[0], axis=1))) > 3.0  # the formation moved
    traj = load_trajectory(flown["out"] / DEMO_GCS_DIR / "trajectory.csv", 5)
    k = np.argmin(np.abs(traj.t_s[None, :] - t[:, None]), axis=1)  # the row logged at the page's time
    dt = np.abs(traj.t_s[k] - t)
    assert float(dt.max()) < 1e-3, "the page's times are the run directory's tick times"
    err = np.linalg.norm(traj.positions_m[k] - p, axis=-1)
    assert float(err.max()) < TOLERANCE_M, f"page vs trajectory.csv: max {err.max():.3f} m"
    # the waypoints turn reached as the run says, and nothing was fetched from anywhere (all inline)
    reached = read_summary(flown["out"] / DEMO_GCS_DIR / "summary.json")["waypoints_reached_gcs_s"]  # the law's own
    for st in samples:
        assert st["waypoints_reached"] == [x is not None and x <= st["t_s"] + 0.05 for x in reached]
    assert all(r.startswith(f"http://127.0.0.1:{VIEW_PORT}/") for r in flown["resources"]), flown["resources"]


@pytest.mark.slow
def test_the_screenshot_is_in_the_demos_report(flown) -> None:
    png = flown["out"] / VIEW_PNG
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    html = (flown["out"] / REPORT_HTML).read_text()
    assert f'src="{VIEW_PNG}"' in html


@pytest.mark.slow
def test_the_replay_page_shows_the_run_at_a_chosen_time(flown) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    run = flown["out"] / DEMO_GCS_DIR
    traj = load_trajectory(run / "trajectory.csv", 5)
    chosen = round(float(traj.t_s[0] + 0.5 * (traj.t_s[-1] - traj.t_s[0])), 1)  # mid-run, whatever its length
    proc = subprocess.Popen([FORMATION, "report", str(run), "--view", str(REPLAY_PORT)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        browser.wait_for_port("127.0.0.1", REPLAY_PORT, 60, alive=lambda: proc.poll() is None)
        with browser.headless_chromium() as driver:
            driver.get(f"http://127.0.0.1:{REPLAY_PORT}/")
            st0 = browser.wait_state(driver, lambda s: s.get("t_s") is not None, 60)
            assert st0["source"] == "replay" and abs(st0["t_s"] - traj.t_s[0]) < 1e-6
            box = browser.wait_for(lambda: _slider_box(driver, By), 30)
            box.send_keys(Keys.CONTROL, "a")
            box.send_keys(f"{chosen}", Keys.ENTER)
            st = browser.wait_state(driver, lambda s: abs(s["t_s"] - chosen) < 0.06, 30)
            # play moves the replay on from there; pause holds it
            _button(driver, By, "play").click()
            played = browser.wait_state(driver, lambda s: s["t_s"] > chosen + 1.0, 30)
            _button(driver, By, "pause").click()
            time.sleep(1.0)
            held = browser.page_state(driver)["t_s"]
            time.sleep(1.5)
            assert browser.page_state(driver)["t_s"] == held and held >= played["t_s"]
    finally:
        proc.send_signal(signal.SIGINT)
        log, _ = proc.communicate(timeout=30)
    assert proc.returncode == 130, log
    k = int(np.argmin(np.abs(traj.t_s - st["t_s"])))
    err = np.linalg.norm(traj.positions_m[k] - np.array(st["positions_m"]), axis=-1)
    assert float(err.max()) < TOLERANCE_M


def _slider_box(driver, by):
    """The number box beside the replay's time slider (the page's first visible number box)."""
    boxes = [e for e in driver.find_elements(by.CSS_SELECTOR, "input.mantine-NumberInput-input") if e.is_displayed()]
    return boxes[0] if boxes else None


def _button(driver, by, text: str):
    return next(b for b in driver.find_elements(by.TAG_NAME, "button") if b.text.strip() == text and b.is_displayed())
