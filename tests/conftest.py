"""Shared fixtures: a virtual display for the PyBullet GUI (render_mode="human"), small env helpers."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Iterator

import pytest


@pytest.fixture(scope="session")
def display() -> Iterator[str | None]:
    """A usable X display: the caller's, or an Xvfb started for the session; None if neither exists."""
    if os.environ.get("DISPLAY"):
        yield os.environ["DISPLAY"]
        return
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        yield None
        return
    for number in range(90, 110):
        if os.path.exists(f"/tmp/.X11-unix/X{number}") or os.path.exists(f"/tmp/.X{number}-lock"):
            continue
        proc = subprocess.Popen([xvfb, f":{number}", "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for _ in range(50):
            if os.path.exists(f"/tmp/.X11-unix/X{number}"):
                break
            time.sleep(0.1)
        if proc.poll() is None:
            os.environ["DISPLAY"] = f":{number}"
            try:
                yield os.environ["DISPLAY"]
            finally:
                del os.environ["DISPLAY"]
                proc.terminate()
                proc.wait(timeout=10)
            return
    yield None
