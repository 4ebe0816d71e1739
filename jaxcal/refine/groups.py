"""What the refinement identifies: parameter groups, each switchable, with a Gaussian prior in
physical units and a physical range.

Every group is a deviation from the nominal robot and the screen guess (zero: nominal):

========================  =========  ===========================================================
group                     shape      meaning
========================  =========  ===========================================================
``joint_offset``          (n,)       joint zero offsets [rad]: real angle = gain * q + offset
``joint_gain_error``      (n,)       joint gain - 1 [-] (gear ratio / encoder scale; the gain
                                     itself is ``KinematicParams.q_gain``)
``body_offset``           (k, 3)     origin offsets of the named bodies in their parent's frame
                                     [m] (link lengths and joint positions)
``fingertip``             (3,)       the fingertip site's offset in its body's frame [m]
``screen_position``       (3,)       shift of the screen's pixel origin [m] (simulator frame)
``screen_rotation``       (3,)       rotation of the screen about its pixel origin [rad],
                                     a rotation vector in the screen guess's pixel frame
``pixel_pitch``           (2,)       relative change of the pixel pitch along px_x, px_y [-]
``skew``                  (1,)       shear of the pixel axes [rad] (0: perpendicular)
``servo_blend``           (n,)       how far each joint's real angle sits from its read-back
                                     toward its goal [-] (0: the encoder tells the link's angle;
                                     1: the link follows the goal, e.g. play past the encoder)
``gravity_compliance``    (n,)       deflection per gravity torque at the read-back pose
                                     [rad / (N m)] (gear and link compliance under the arm's
                                     own weight)
========================  =========  ===========================================================

A robot's priors are data: its description's ``[priors]`` in physical units (degrees,
millimetres), turned into these groups' units by :func:`priors_of`; the ``nico-right``
description says where NICO's come from.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxcal.errors import InvalidValueError, check_choice

#: every group the measurement model knows, in the order of the parameter vector
GROUPS = (
    "joint_offset",
    "joint_gain_error",
    "body_offset",
    "fingertip",
    "screen_position",
    "screen_rotation",
    "pixel_pitch",
    "skew",
    "servo_blend",
    "gravity_compliance",
)
#: what a refinement fits unless told otherwise
DEFAULT_GROUPS = (
    "joint_offset",
    "fingertip",
    "screen_position",
    "screen_rotation",
    "pixel_pitch",
    "servo_blend",
)
UNITS = {
    "joint_offset": "rad",
    "joint_gain_error": "-",
    "body_offset": "m",
    "fingertip": "m",
    "screen_position": "m",
    "screen_rotation": "rad",
    "pixel_pitch": "-",
    "skew": "rad",
    "servo_blend": "-",
    "gravity_compliance": "rad/(N m)",
}


@dataclasses.dataclass(frozen=True)
class Prior:
    """Gaussian prior ``mean +- sd`` of one group and the physical range ``[lower, upper]`` a
    fitted value must lie in to be plausible (arrays of the group's shape, physical units)."""

    mean: np.ndarray
    sd: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        arrs = [np.asarray(a, float) for a in (self.mean, self.sd, self.lower, self.upper)]
        shape = np.broadcast_shapes(*(a.shape for a in arrs))
        arrs = [np.broadcast_to(a, shape).copy() for a in arrs]
        mean, sd, lower, upper = arrs
        if not (np.all(np.isfinite(sd)) and np.all(sd > 0)):
            raise InvalidValueError(f"a prior's sd must be finite and > 0, got {sd}")
        if not np.all((lower <= mean) & (mean <= upper)):
            raise InvalidValueError(f"a prior's mean {mean} lies outside [{lower}, {upper}]")
        for name, a in zip(("mean", "sd", "lower", "upper"), arrs, strict=True):
            object.__setattr__(self, name, a)

    @classmethod
    def normal(cls, shape, sd: float, bound: float, mean: float = 0.0) -> Prior:
        """``mean +- sd`` everywhere, plausible within ``mean +- bound``."""
        z = np.zeros(shape)
        return cls(z + mean, z + sd, z + mean - bound, z + mean + bound)


def priors_of(robot, n_joints: int | None = None, n_bodies: int | None = None) -> dict[str, Prior]:
    """The priors a robot description gives (its ``[priors]``, in physical units: degrees and
    millimetres), in the units of the parameter groups (radians and metres); ``n_joints``,
    ``n_bodies``: for a model with other counts than the description's (default: its)."""
    p = robot.priors
    n = robot.n_joints if n_joints is None else int(n_joints)
    k = len(robot.prior_bodies) if n_bodies is None else int(n_bodies)
    deg, mm = np.pi / 180, 1e-3

    def normal(key, shape, scale=1.0):
        return Prior.normal(shape, p[key]["sd"] * scale, p[key]["bound"] * scale)

    def ranged(key):
        g = p[key]
        return Prior(np.zeros(n), np.full(n, g["sd"]), g["lower"], g["upper"])

    return {
        "joint_offset": normal("joint_offset_deg", n, deg),
        "joint_gain_error": normal("joint_gain_error", n),
        "body_offset": normal("body_offset_mm", (k, 3), mm),
        "fingertip": normal("fingertip_mm", 3, mm),
        "screen_position": normal("screen_position_mm", 3, mm),
        "screen_rotation": normal("screen_rotation_rad", 3),
        "pixel_pitch": normal("pixel_pitch", 2),
        "skew": normal("skew_deg", 1, deg),
        "servo_blend": ranged("servo_blend"),
        "gravity_compliance": ranged("gravity_compliance_rad_per_nm"),
    }


#: short names the command line takes for groups (a name of :data:`GROUPS` works too)
ALIASES = {
    "offsets": ("joint_offset",),
    "gains": ("joint_gain_error",),
    "links": ("body_offset",),
    "screen": ("screen_position", "screen_rotation"),
    "pitch": ("pixel_pitch",),
    "servo": ("servo_blend",),
    "gravity": ("gravity_compliance",),
    "default": DEFAULT_GROUPS,
    "all": GROUPS,
}


def parse_groups(spec: str) -> tuple[str, ...]:
    """Groups from a comma-separated list of group names and :data:`ALIASES`, e.g.
    ``'default,gains,links'`` or ``'offsets,screen,pitch'``."""
    names: list[str] = []
    for word in (w.strip() for w in str(spec).split(",")):
        if not word:
            continue
        if word not in ALIASES and word not in GROUPS:
            check_choice("parameter group", word, tuple(ALIASES) + GROUPS)
        names += ALIASES.get(word, (word,))
    return check_groups(names)


def check_groups(groups) -> tuple[str, ...]:
    """``groups`` as a tuple in :data:`GROUPS` order; unknown names refused with the valid ones."""
    groups = tuple(groups)
    for g in groups:
        check_choice("parameter group", g, GROUPS)
    if not groups:
        raise InvalidValueError(f"no parameter group to fit; choose from {list(GROUPS)}")
    return tuple(g for g in GROUPS if g in groups)


def parameter_names(groups, joint_names, body_names=()) -> list[str]:
    """One readable name per scalar parameter of ``groups``, in the parameter vector's order,
    e.g. ``joint_offset[r_shoulder_y]``, ``body_offset[right_wrist].x``, ``pixel_pitch.y``."""
    xyz = ("x", "y", "z")
    names: list[str] = []
    for g in check_groups(groups):
        if g in ("joint_offset", "joint_gain_error", "servo_blend", "gravity_compliance"):
            names += [f"{g}[{j}]" for j in joint_names]
        elif g == "body_offset":
            names += [f"{g}[{b}].{a}" for b in body_names for a in xyz]
        elif g in ("fingertip", "screen_position", "screen_rotation"):
            names += [f"{g}.{a}" for a in xyz]
        elif g == "pixel_pitch":
            names += [f"{g}.x", f"{g}.y"]
        else:
            names += [g]
    return names
