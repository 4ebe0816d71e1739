"""The screenshot script's test of an empty view, on pictures made here: a view with nothing but
its background is empty, one with a plot's worth of lines is not (the real-viewer run is in
tests/experiments/test_experiments.py)."""

import importlib.util
import io
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "screenshot_recording.py"


@pytest.fixture(scope="module")
def shots():
    spec = importlib.util.spec_from_file_location("screenshot_recording", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _png(img: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img.astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def test_a_view_of_its_background_only_is_empty_and_one_with_lines_is_not(shots):
    h, w = 1000, 1600
    empty = np.full((h, w, 3), 250)
    empty[:40] = 230  # the viewer's top bar and the title bar are not counted
    empty[40:70, :300] = 20
    assert shots.ink(_png(empty)) == 0.0
    faint = empty.copy()
    faint[100:900:80, :] = 240  # a grid a shade off the background: still empty
    assert shots.ink(_png(faint)) <= shots.MIN_INK
    plot = empty.copy()
    x = np.arange(100, 1500)
    y = (500 + 300 * np.sin(x / 90)).astype(int)
    for dy in range(-2, 3):
        plot[y + dy, x] = (30, 120, 200)  # one curve, 5 px wide
    assert shots.ink(_png(plot)) > shots.MIN_INK
