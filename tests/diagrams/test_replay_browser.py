"""The HTML replays open in a real browser and show the robot.

Needs Debian's chromium (.ci/run installs it); marked `browser`, so the plain test
command leaves it out and CI runs it as a step of its own (`pytest -m browser`).
"""

import os
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest
from PIL import Image

from balance_mpc.diagrams.cli import main

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(html_path, png_path, tmp_path, attempts=3, timeout_s=90.0):
    """Headless Chromium's screenshot of a local HTML file (no network).

    The screenshot is taken `--timeout` (8 s) after the page starts loading, or once
    it has loaded. (With `--virtual-time-budget` instead, Chromium 156 hung without a
    screenshot on 4 of 6 tries of the whole-body replay, whose animation keeps the page
    busy; with `--timeout` it wrote one on 5 of 5, in ~3 s.) Should it hang all the
    same, each attempt runs in its own process group with a fresh profile, is over when
    the PNG is written and has stopped growing (or Chromium exits), and is killed, group
    and all, after `timeout_s`; then it is tried again, up to `attempts` times. The
    image is checked by the caller, never here."""
    assert CHROMIUM, "chromium is needed: apt-get install chromium (CI installs it)"
    log = []
    for attempt in range(attempts):
        png_path.unlink(missing_ok=True)
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking",
               "--disable-component-update", "--disable-sync",
               f"--user-data-dir={tmp_path / f'chrome{attempt}'}", "--window-size=1000,700",
               "--timeout=8000", f"--screenshot={png_path}",
               f"file://{html_path}"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        start, size = time.monotonic(), -1
        while time.monotonic() - start < timeout_s:
            time.sleep(0.5)
            new_size = png_path.stat().st_size if png_path.exists() else -1
            if (new_size > 0 and new_size == size) or proc.poll() is not None:
                break
            size = new_size
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        if png_path.exists() and png_path.stat().st_size > 0:
            return np.asarray(Image.open(png_path).convert("RGB"), float)
        log.append(f"attempt {attempt + 1}: no screenshot after "
                   f"{time.monotonic() - start:.0f} s (exit {proc.returncode})")
    raise AssertionError("Chromium wrote no screenshot: " + "; ".join(log))


def coloured_fraction(img):
    """Share of strongly coloured pixels (max - min channel > 60). Meshcat's
    background, floor and grid are grey; the robots' links are coloured."""
    return float(np.mean((img.max(axis=2) - img.min(axis=2)) > 60))


THRESHOLD = 0.003  # a blank scene gives ~0.0004 (the axis triad), a robot ~0.006


def test_a_blank_scene_does_not_pass(tmp_path, allow_meshcat):
    """The control: an empty Meshcat scene stays below the threshold, so the check
    below can fail."""
    from pydrake.geometry import Meshcat
    html = tmp_path / "blank.html"
    html.write_text(Meshcat().StaticHtml())
    assert coloured_fraction(screenshot(html, tmp_path / "blank.png", tmp_path)) \
        < THRESHOLD / 3


@pytest.mark.parametrize("model", ["reduced", "whole_body"])
def test_replay_shows_the_robot(tmp_path, allow_meshcat, model):
    """`balance-mpc push` writes replay.html; Chromium renders it with the robot in
    view: coloured pixels (links) cover more than THRESHOLD of the image."""
    out = tmp_path / "out"
    main(["push", "--out", str(out), "--quiet", "--model", model, "--duration", "2.0"])
    html = out / "replay.html"
    assert html.exists()
    img = screenshot(html, tmp_path / "shot.png", tmp_path)
    assert img.shape[0] > 100 and img.std() > 5
    assert coloured_fraction(img) > THRESHOLD
