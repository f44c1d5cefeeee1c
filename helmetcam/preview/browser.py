"""Headless Chromium: render a page (the static preview, report.html) to a PNG screenshot.

Used by the browser test and handy for a look at a preview without a display.  WebGL runs in
software (SwiftShader); no network, no GPU, a throw-away profile.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from ..errors import InputError

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable on PATH, or None."""
    for name in CANDIDATES:
        p = shutil.which(name)
        if p:
            return p
    return None


def screenshot(page, png, width: int = 1000, height: int = 700, budget_ms: int = 8000,
               timeout_s: float = 120.0, chromium: str | None = None, fragment: str = "") -> Path:
    """Render ``page`` (an HTML file, or an http:// URL) in headless Chromium to ``png``; returns the PNG path.

    budget_ms: virtual time given to the page (scripts, first frames) before the shot.
    fragment: appended to the URL after ``#`` (the preview page hides its note for ``#no-note``).
    Raises InputError when no Chromium is installed or it produced no image.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise InputError("no Chromium found (install the Debian package: apt-get install -y chromium)")
    url = str(page) if str(page).startswith(("http://", "https://")) else Path(page).resolve().as_uri()
    png = Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    png.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="helmetcam-chromium-") as profile:
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
               "--enable-unsafe-swiftshader", "--no-first-run", "--no-default-browser-check",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-extensions", "--disable-default-apps", "--metrics-recording-only",
               "--proxy-server=127.0.0.1:9",  # no network: every remote request fails (loopback is exempt)
               f"--user-data-dir={profile}", f"--window-size={width},{height}",
               f"--virtual-time-budget={budget_ms}", f"--screenshot={png}",
               url + (f"#{fragment}" if fragment else "")]
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=timeout_s, text=True)
    if not png.is_file():
        tail = (proc.stderr or "").strip().splitlines()[-3:]
        raise InputError(f"chromium wrote no screenshot (exit {proc.returncode}): {' | '.join(tail)}")
    return png
