"""The posture-continuity figures on fields made here: a smooth field has no jump and its
largest change per mm is its slope; one flipped node is found, and a node not solved is not
counted; the grid's spacing and heights are those asked for."""

import numpy as np
import pytest

from jaxcal.kinematics.posture import posture_jumps, screen_grid
from jaxcal.robot.nominal_scene import nominal_screen_frame


def _field(nx=12, ny=9, slope_deg=0.5, spacing_mm=1.0):
    x, y = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    q = np.zeros((nx, ny, 6))
    q[..., 0] = np.radians(slope_deg * spacing_mm * x)
    q[..., 3] = np.radians(0.3 * slope_deg * spacing_mm * y)
    return q


def test_a_smooth_field_has_no_jump_and_its_slope_is_the_largest_change():
    q = _field()
    got = posture_jumps(q, np.ones(q.shape[:-1], bool), 1.0)
    assert got["jump_share"] == 0.0 and got["share_over_5deg"] == 0.0
    assert got["max_jump_deg_per_mm"] == pytest.approx(0.5)
    assert got["pairs"] == 11 * 9 + 12 * 8


def test_a_flipped_node_is_found_and_an_unsolved_one_is_left_out():
    q = _field()
    q[5, 4, 2] += np.radians(40.0)  # another elbow at one target: its 4 neighbour pairs jump
    ok = np.ones(q.shape[:-1], bool)
    got = posture_jumps(q, ok, 1.0)
    assert got["max_jump_deg_per_mm"] == pytest.approx(40.0, abs=0.6)
    assert got["jump_share"] == pytest.approx(4 / got["pairs"])
    ok[5, 4] = False  # not solved: its pairs are not counted
    assert posture_jumps(q, ok, 1.0)["jump_share"] == 0.0
    stacked = posture_jumps(np.stack([q, _field()]), np.ones((2, *q.shape[:-1]), bool), 1.0)
    assert stacked["pairs"] == 2 * got["pairs"]  # heights: each its own grid


def test_the_grid_over_the_screen_has_the_spacing_and_heights_asked_for():
    frame = nominal_screen_frame()
    pts = screen_grid(frame, 10.0, (0.0, 0.02))
    assert pts.shape[0] == 2 and pts.shape[-1] == 3
    np.testing.assert_allclose(np.linalg.norm(pts[0, 1, 0] - pts[0, 0, 0]), 0.010, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pts[0, 0, 1] - pts[0, 0, 0]), 0.010, rtol=1e-9)
    np.testing.assert_allclose((pts[1] - pts[0]) @ frame.normal, 0.02, atol=1e-12)
