"""How continuously an IK's posture follows its target: solve a dense grid of targets over the
screen and compare every pair of grid neighbours (:func:`posture_jumps`, :func:`screen_grid`).

A posture choice that jumps (another elbow, another wrist turn) between two targets a millimetre
apart makes "target -> real touch" non-smooth, which no smooth correction model can learn, and
makes a controller that follows a moving target jerk. The figures: the largest joint change per
millimetre of target over all neighbour pairs both solved, and the share of pairs whose largest
joint change exceeds a threshold (2 degrees).
"""

from __future__ import annotations

import numpy as np

#: a neighbour pair "jumps" when one of its joints differs by more than this [deg]
JUMP_DEG = 2.0


def screen_grid(frame, spacing_mm: float, heights_m=(0.0,)):
    """Targets on a grid of ``spacing_mm`` over the screen ``frame`` (a
    :class:`~jaxcal.geometry.screen.ScreenFrame`), at each height above the glass (along its
    normal): points (h, nx, ny, 3) [m]."""
    w, h = frame.resolution_px
    pitch_mm = 1e3 * np.array([np.linalg.norm(frame.u), np.linalg.norm(frame.v)])
    step_px = spacing_mm / pitch_mm
    xs = np.arange(step_px[0] / 2, w, step_px[0])
    ys = np.arange(step_px[1] / 2, h, step_px[1])
    px = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
    glass = frame.to_sim(px.reshape(-1, 2)).reshape(len(xs), len(ys), 3)
    return np.stack([glass + z * frame.normal for z in heights_m])


def posture_jumps(q, ok, spacing_mm: float, jump_deg: float = JUMP_DEG) -> dict:
    """Neighbour pairs (along both grid axes) of solutions ``q`` (..., nx, ny, n_joints) [rad]
    whose targets are ``spacing_mm`` apart, counting pairs where both are ``ok`` (..., nx, ny):
    the largest joint change per mm (``max_jump_deg_per_mm``), the share of pairs whose largest
    joint change is over ``jump_deg`` (``jump_share``), the share over 5 deg, and the count."""
    q, ok = np.asarray(q, float), np.asarray(ok, bool)
    steps = []
    for axis in (-3, -2):  # the grid's two axes (q's last axis is the joints)
        a = np.swapaxes(q, axis, -3)
        m = np.swapaxes(ok, axis + 1, -2)
        d = np.degrees(np.abs(np.diff(a, axis=-3))).max(axis=-1)
        both = m[..., 1:, :] & m[..., :-1, :]
        steps.append(d[both])
    d = np.concatenate(steps)
    if not len(d):
        return {
            "pairs": 0,
            "max_jump_deg_per_mm": None,
            "jump_share": None,
            "share_over_5deg": None,
        }
    return {
        "pairs": int(len(d)),
        "max_jump_deg_per_mm": float(d.max() / spacing_mm),
        "jump_share": float(np.mean(d > jump_deg)),
        "share_over_5deg": float(np.mean(d > 5.0)),
    }
