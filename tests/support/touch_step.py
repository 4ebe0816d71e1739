"""A short calibration step for the hardware-in-the-loop tests: the same moves through any
``Arm`` and ``Touchscreen`` (the in-process twin, or the twin served as hardware)."""

import numpy as np


def touch_step(arm, screen, goals):
    """For each target of ``goals`` (targets, above: joint goals (n, n_joints) each): above it,
    then down onto it (2-s moves), then the touch and the joints. Returns (touches, joints)."""
    targets, above = goals
    screen.flush()
    touches, joints = [], []
    for q_target, q_above in zip(targets, above):
        arm.move_to(q_above, 2.0)
        arm.move_to(q_target, 2.0)
        touches.append(screen.wait_touch(2.0))
        joints.append(arm.read_joints())
    return touches, np.array(joints)
