"""A short calibration step for the hardware-in-the-loop tests: the same moves through any
``Arm`` and ``Touchscreen`` (the in-process twin, or the twin served as hardware)."""

import numpy as np


def touch_step(arm, screen, goals, lift: bool = False):
    """For each target of ``goals`` (targets, above: joint goals (n, n_joints) each): above it,
    then down onto it (2-s moves), the touch and the joints; with ``lift``, up above it again
    (where a move from one pressed target straight to the next would drag the tip over the
    glass). Returns (touches, joints)."""
    targets, above = goals
    screen.flush()
    touches, joints = [], []
    for q_target, q_above in zip(targets, above):
        arm.move_to(q_above, 2.0)
        arm.move_to(q_target, 2.0)
        touches.append(screen.wait_touch(2.0))
        joints.append(arm.read_joints())
        if lift:
            arm.move_to(q_above, 2.0)
    return touches, np.array(joints)
