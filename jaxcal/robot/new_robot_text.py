"""The text of the description ``jaxcal robot init`` writes (:func:`description_text`): TOML
with a comment on every number that says where it came from and what a user must still fill in
for real hardware."""

from __future__ import annotations

import numpy as np

#: the priors jaxcal cannot derive from a model: the WidowX's (mjcf/wx250s/wx250s.toml)
FIXED_PRIORS = """joint_offset_deg = { sd = 2.0, bound = 10.0 }
joint_gain_error = { sd = 0.01, bound = 0.05 }
screen_position_mm = { sd = 30.0, bound = 150.0 }
screen_rotation_rad = { sd = 0.05, bound = 0.3 }
pixel_pitch = { sd = 0.005, bound = 0.03 }
skew_deg = { sd = 0.2, bound = 1.0 }
servo_blend = { sd = 0.5, lower = -0.25, upper = 1.25 }
gravity_compliance_rad_per_nm = { sd = 0.02, lower = -0.02, upper = 0.1 }"""


def _list(values, fmt: str = "{!r}") -> str:
    return "[" + ", ".join(fmt.format(v) for v in values) + "]"


def _strings(values) -> str:
    return "[" + ", ".join(f'"{v}"' for v in values) + "]"


def _per_joint(joints, values, fmt: str = "{:.6g}") -> str:
    return "\n".join(f"{j} = {fmt.format(float(v))}" for j, v in zip(joints, values))


def description_text(
    *,
    name,
    model_ref,
    source,
    joints,
    bodies,
    limits,
    tip,
    kp,
    links,
    parent,
    clearance,
    home,
    placement,
) -> str:
    """The description (see :mod:`jaxcal.robot.new_robot`); ``placement`` None: without a
    screen (the first pass, which only places one)."""
    body, pos, axis = tip
    lo, hi = (np.degrees(np.asarray(v, float)) for v in limits)
    mean_mm = float(np.mean(links)) * 1e3
    body_sd = max(0.5, round(0.01 * mean_mm, 1))
    tip_sd = max(2.0, round(0.05 * float(np.linalg.norm(pos)) * 1e3, 1))
    out = [
        f"# {name}: written by `jaxcal robot init` from {source}. It runs on the twin as it is;",
        "# for the real arm, fill in every servo's `todo` fields and the joint speeds (see",
        "# docs/new_robot.md).",
        "schema = 1",
        f'name = "{name}"',
        f'summary = "{len(joints)} joints from {source}; the tip on {body}"',
        f'model = "{model_ref}"',
        "",
        "[joints]",
        "# the hinges from the base to the tip's body, base first",
        f"names = {_strings(joints)}",
        "",
        "[joints.max_speed_rad_s]",
        "# the fastest jaxcal commands [rad/s]: a cautious 1 rad/s; for hardware, a third of the",
        "# servos' no-load speed or less",
        _per_joint(joints, [1.0] * len(joints)),
        "",
        "[joints.home_rad]",
        "# where the arm starts and rests [rad]: the tip 10 cm above the screen's centre",
        _per_joint(joints, home, "{:.6f}"),
    ]
    if kp:
        out += [
            "",
            "[joints.servo_kp_nm_per_rad]",
            "# position servos for the twin, added to the joints no actuator drives:",
            f"# {', '.join(kp)}; stiff enough that the worst gravity load sags each about",
            "# 0.6 deg, a fifth of the stiffest's at least [N m/rad]",
            _per_joint(joints, _all(joints, kp)),
        ]
    out += [
        "",
        "[tool]",
        f"# the tip: a site and a 4 mm sphere pad added to {body} at its offset [m]",
        f'body = "{body}"',
        'site = "jaxcal_tip"',
        'pad_geom = "jaxcal_tip_pad"',
        f"pos_m = {_list(pos, '{:.6g}')}",
        "pad_radius_m = 0.004",
        f"# the named collision geoms of {parent}, which must stay 1 cm above the pad",
        f"clearance_geoms = {_strings(clearance)}",
        "min_clearance_m = 0.01",
    ]
    if axis is not None:
        out += [
            "# the tip points along this axis of its site: down onto the glass",
            f"axis = {_list(axis, '{:.6g}')}",
        ]
    out += [
        "",
        "[servos]",
        "# a template: every servo's `todo` fields are placeholders (ids in chain order, XM430s,",
        "# zero offsets, the model's limits); the Dynamixel backend refuses them until filled in",
        "protocol = 2.0",
        "ticks_per_rev = 4096",
        'unit = "motor_deg"',
    ]
    for k, j in enumerate(joints):
        out += [
            "",
            f"[servos.joints.{j}]",
            f"id = {k + 1}",
            'model = "XM430-W350"',
            "direction = 1",
            "offset_deg = 0.0",
            f"limit_deg = [{max(lo[k], -180.0):.3f}, {min(hi[k], 179.912):.3f}]",
            'todo = ["id", "model", "direction", "offset_deg", "limit_deg"]',
        ]
    if placement is not None:
        p = placement.panel
        w, h = p.resolution_px
        c = placement.center_m
        out += [
            "",
            "[screen]",
            f"# a {p.name} panel ({w} x {h} px, {p.pixel_pitch_mm} mm pitch) lying flat in front",
            "# of the arm: the largest of jaxcal's panels the tip reaches all over, lowest first;",
            f"# the joints stay {placement.margin_deg:.0f} deg or more inside their limits on it",
            f"resolution_px = [{w}, {h}]",
            f"pixel_pitch_mm = [{p.pixel_pitch_mm}, {p.pixel_pitch_mm}]",
            f"center_m = {_list(c, '{:.4f}')}",
        ]
    out += [
        "",
        "[procedure]",
        "height_grid = [4, 9]",
        "",
        "[priors]",
        f"# from the link lengths (mean {mean_mm:.0f} mm): body origins to 1 % of it, the tip to",
        "# 5 % of its offset (2 mm at least); the rest as for the WidowX 250",
        f"bodies = {_strings(bodies[1:])}",
        f"body_offset_mm = {{ sd = {body_sd:g}, bound = {5 * body_sd:g} }}",
        f"fingertip_mm = {{ sd = {tip_sd:g}, bound = {4 * tip_sd:g} }}",
        FIXED_PRIORS,
        "",
        "[twin]",
        "# the nominal arm (`jaxcal twin profile --robot THIS.toml` draws plausible others)",
        f"bodies = {_strings(bodies)}",
        "",
        "[twin.gain_sd]",
        _per_joint(joints, [0.01] * len(joints)),
        "",
    ]
    return "\n".join(out)


def _all(joints, kp: dict) -> list[float]:
    """Every joint's stiffness (a driven joint's is unused: 1)."""
    return [kp.get(j, 1.0) for j in joints]
