"""Headless Chromium (Debian's ``chromium`` and ``chromium-driver``) driven by selenium, for the tests of
the live view. The machine's network is closed: every flag that would reach out is off, and the profile
is a fresh directory that is removed afterwards."""

from __future__ import annotations

import contextlib
import json
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--window-size=1400,850")
STATE_JS = "const e = document.getElementById('formation-view-state'); return e ? e.dataset.state : null;"


def available() -> bool:
    return Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()


@contextlib.contextmanager
def headless_chromium() -> Iterator[Any]:
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="formation-chromium-")
    opts = Options()
    opts.binary_location = CHROMIUM
    for flag in (*FLAGS, f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(options=opts, service=Service(CHROMEDRIVER))
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def wait_for_port(host: str, port: int, timeout_s: float, alive: Any = None) -> None:
    """Until something accepts TCP connections on host:port (``alive()`` False: its process died)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if alive is not None and not alive():
            raise RuntimeError(f"the process serving {host}:{port} exited before serving it")
        with socket.socket() as s:
            s.settimeout(0.5)
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing served {host}:{port} within {timeout_s} s")


RECORD_JS = """
window.__views = []; window.__lastView = null;
window.__viewTimer = setInterval(() => {
  const e = document.getElementById('formation-view-state');
  const s = e ? e.dataset.state : null;
  if (s && s !== window.__lastView && window.__views.length < 20000) { window.__lastView = s; window.__views.push(s); }
}, 20);
"""


def record_states(driver: Any) -> None:
    """From now on the page itself keeps every frame it draws (a timer in the page reads its own state every
    20 ms): how many frames the test sees no longer depends on how fast WebDriver round trips are on a
    loaded machine. :func:`recorded_states` returns them."""
    driver.execute_script(RECORD_JS)


def recorded_states(driver: Any) -> list[dict]:
    return [json.loads(x) for x in driver.execute_script("return window.__views || []")]


def page_state(driver: Any) -> dict | None:
    """The frame the page last drew (``#formation-view-state``), or None before the page has one."""
    raw = driver.execute_script(STATE_JS)
    return json.loads(raw) if raw else None


def wait_state(driver: Any, pred: Any, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    st = None
    while time.monotonic() < deadline:
        st = page_state(driver)
        if st is not None and pred(st):
            return st
        time.sleep(0.1)
    raise TimeoutError(f"the page's state did not get there within {timeout_s} s; last: {st}")


def wait_for(fn: Any, timeout_s: float) -> Any:
    """``fn()`` until it returns something truthy."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = fn()
        if got:
            return got
        time.sleep(0.2)
    raise TimeoutError(f"not there within {timeout_s} s")


def hide_notices(driver: Any) -> None:
    """Hide the page's pop-up notices (viser warns that WebGL runs in software here) before a screenshot."""
    driver.execute_script("document.querySelectorAll('.mantine-Notification-root, .mantine-Notifications-root')"
                          ".forEach(e => e.style.display = 'none')")
