"""The HTML replays open in a real browser and show the robot.

Needs Debian's chromium (.ci/run installs it); marked `browser`, so the plain test
command leaves it out and CI runs it as a step of its own (`pytest -m browser`).
"""

import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from balance_mpc.diagrams.cli import main

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(html_path, png_path, tmp_path):
    """Headless Chromium's screenshot of a local HTML file (no network)."""
    assert CHROMIUM, "chromium is needed: apt-get install chromium (CI installs it)"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking",
           "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'chrome'}", "--window-size=1000,700",
           "--virtual-time-budget=10000", f"--screenshot={png_path}",
           f"file://{html_path}"]
    subprocess.run(cmd, capture_output=True, timeout=120, check=False)
    return np.asarray(Image.open(png_path).convert("RGB"), float)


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
