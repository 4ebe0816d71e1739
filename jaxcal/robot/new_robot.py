"""``jaxcal robot init``: a robot description for a user's own arm, written from its model.

:func:`init_robot` reads the model (MJCF, or URDF converted to MJCF beside the description),
finds the joints along the chain from the base to the tip's body, takes their limits from the
model, adds the touching tip (a site and a small sphere pad at the given offset), gives joints
that no actuator drives a position servo for the twin (stiff enough that gravity sags them
about half a degree), places a screen where the arm reaches all of it
(:func:`jaxcal.robot.placement.place_screen`), sets ``home`` above the screen, derives the
priors from the link lengths and writes a servo table of placeholders, each marked ``todo``.
The description then runs on the twin as it is; the Dynamixel backend refuses it until the
servo table is filled in. ``docs/new_robot.md`` walks through it.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import mujoco
import numpy as np

from jaxcal.errors import InvalidValueError, ModelError
from jaxcal.kinematics.reach import reach_for
from jaxcal.modelio import convert_urdf
from jaxcal.robot.assembly import compile_spec, load_spec
from jaxcal.robot.description import load_robot
from jaxcal.robot.description_parts import TODO_FIELDS
from jaxcal.robot.new_robot_text import description_text
from jaxcal.robot.placement import place_screen

#: the tip's added site and pad
TIP_SITE, TIP_PAD = "jaxcal_tip", "jaxcal_tip_pad"
#: the sag [rad] under the worst gravity load a servo's stiffness is chosen for
SAG_RAD = 0.01
#: the servo fields ``robot init`` cannot know (each left ``todo``)
TEMPLATE_TODO = ("id", "model", "direction", "offset_deg", "limit_deg")
assert set(TEMPLATE_TODO) <= set(TODO_FIELDS)


@dataclasses.dataclass(frozen=True)
class InitResult:
    """What :func:`init_robot` wrote and what the user must still do."""

    path: Path
    model_path: Path
    joints: tuple[str, ...]
    placement: object
    added_servos: tuple[str, ...]
    todo: tuple[str, ...]
    warnings: tuple[str, ...] = ()


def parse_tip(text: str) -> tuple[str, tuple[float, float, float]]:
    """``BODY:X,Y,Z`` -> (body, (x, y, z) [m])."""
    body, sep, xyz = str(text).rpartition(":")
    try:
        pos = tuple(float(v) for v in xyz.split(","))
    except ValueError:
        pos = ()
    if not sep or not body or len(pos) != 3:
        raise InvalidValueError(
            f"--tip takes BODY:X,Y,Z (the tip's offset in BODY's frame [m]), e.g. "
            f"link6:0,0,0.05; got {text!r}"
        )
    return body, pos


def parse_axis(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    try:
        axis = tuple(float(v) for v in text.split(","))
    except ValueError:
        axis = ()
    if len(axis) != 3 or not np.linalg.norm(axis) > 0:
        raise InvalidValueError(f"--tip-axis takes X,Y,Z (a direction), got {text!r}")
    return axis


def chain_joints(m: mujoco.MjModel, body: str) -> tuple[list[str], list[str]]:
    """(joints, bodies with joints) from the base to ``body``, base first; refuses a chain with
    a free or ball joint and joints without limits."""
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    if b < 0:
        names = [m.body(i).name for i in range(1, m.nbody)]
        raise InvalidValueError(f"--tip: {body!r} is not a body of the model; bodies: {names}")
    joints, bodies = [], []
    while b > 0:
        own = range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
        for j in reversed(own):
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ModelError(
                    f"joint {m.joint(j).name!r} of body {m.body(b).name!r} is not a hinge: robot "
                    "init writes the servo table of an arm of hinges (write a description by "
                    "hand for others)"
                )
            joints.append(m.joint(j).name)
        if len(own):
            bodies.append(m.body(b).name)
        b = m.body_parentid[b]
    joints.reverse()
    bodies.reverse()
    if len(joints) < 2:
        raise InvalidValueError(f"the chain to {body!r} has {len(joints)} joint(s); an arm has 2+")
    unnamed = [j for j in joints if not j]
    if unnamed:
        raise ModelError("every joint on the chain needs a name in the model")
    free = [j for j in joints if not m.joint(j).limited or np.ptp(m.joint(j).range) <= 0]
    if free:
        raise ModelError(f"joints {free} have no limits in the model: give each a range")
    return joints, bodies


def servo_stiffness(m: mujoco.MjModel, joints: list[str], seed: int = 0) -> dict[str, float]:
    """For each of ``joints``: the stiffness [N m/rad] that sags it :data:`SAG_RAD` under the
    largest gravity torque it meets over random postures, at least a fifth of the stiffest's
    (servos of one family) and 1."""
    d = mujoco.MjData(m)
    ids = [m.joint(j).id for j in joints]
    lo, hi = m.jnt_range[ids, 0], m.jnt_range[ids, 1]
    rng = np.random.default_rng(seed)
    worst = np.zeros(len(ids))
    for _ in range(256):
        d.qpos[:] = m.qpos0
        d.qpos[m.jnt_qposadr[ids]] = rng.uniform(lo, hi)
        mujoco.mj_forward(m, d)
        worst = np.maximum(worst, np.abs(d.qfrc_bias[m.jnt_dofadr[ids]]))
    kp = np.maximum(worst / SAG_RAD, max(0.2 * float(worst.max()) / SAG_RAD, 1.0))
    return {j: float(f"{k:.3g}") for j, k in zip(joints, kp)}


def link_lengths(m: mujoco.MjModel, joints: list[str]) -> np.ndarray:
    """Distances [m] between consecutive joints' anchors, reference pose."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    anchors = np.array([d.xanchor[m.joint(j).id] for j in joints])
    return np.linalg.norm(np.diff(anchors, axis=0), axis=1)


def _name(model: Path, name: str | None) -> str:
    name = name or re.sub(r"[^a-z0-9_.-]+", "-", model.stem.lower()).strip("-._") or "arm"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        raise InvalidValueError(f"--name {name!r}: letters, digits, '-', '_' and '.' only")
    return name


def _model_file(model: Path, out: Path, name: str) -> Path:
    """The MJCF the description names: the model itself, or a URDF converted beside it."""
    if model.suffix.lower() == ".urdf":
        xml = out / f"{name}.xml"
        convert_urdf(model, xml)
        return xml
    if model.suffix.lower() != ".xml":
        raise InvalidValueError(f"{model}: robot init reads an MJCF (.xml) or a URDF (.urdf)")
    return model


def init_robot(
    model,
    tip: str,
    out,
    *,
    tip_axis: str | None = None,
    name: str | None = None,
    overwrite: bool = False,
) -> InitResult:
    """Write a description for the arm of ``model`` touching with ``tip`` (``BODY:X,Y,Z``)
    into the folder ``out`` (see the module docstring); returns what it wrote and the TODOs."""
    model, out = Path(model), Path(out)
    if not model.is_file():
        raise InvalidValueError(f"{model}: no such model file")
    body, tip_pos = parse_tip(tip)
    axis = parse_axis(tip_axis)
    name = _name(model, name)
    path = out / f"{name}.toml"
    if path.exists() and not overwrite:
        raise InvalidValueError(f"{path} exists; give another --out or --name (or --force)")
    out.mkdir(parents=True, exist_ok=True)
    xml = _model_file(model, out, name)
    m = compile_spec(load_spec(xml, warn=True), xml)
    joints, bodies = chain_joints(m, body)
    driven = {int(m.actuator_trnid[a, 0]) for a in range(m.nu) if m.actuator_trntype[a] == 0}
    kp = {j: k for j, k in servo_stiffness(m, joints).items() if m.joint(j).id not in driven}
    # the parts that must stay above the tip: the tip body's parent and every moving link
    # before it but the first (it turns about the base, beside it), not the tip's own body
    tip = m.body(body).id
    above = {m.body(b).id for b in bodies[1:]} | {int(m.body_parentid[tip])}
    clearance = [
        m.geom(g).name
        for g in range(m.ngeom)
        if m.geom_bodyid[g] in above - {tip}
        and m.geom(g).name
        and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]
    lo = m.jnt_range[[m.joint(j).id for j in joints], 0]
    hi = m.jnt_range[[m.joint(j).id for j in joints], 1]
    home = np.clip(np.zeros(len(joints)), lo, hi)  # for now: the IK's rest while placing
    parts = dict(
        name=name,
        model_ref=os.path.relpath(xml.resolve(), out.resolve()),
        source=model.name,
        joints=joints,
        bodies=bodies,
        limits=(lo, hi),
        tip=(body, tip_pos, axis),
        kp=kp,
        links=link_lengths(m, joints),
        parent=m.body(int(m.body_parentid[tip])).name,
        clearance=clearance,
    )
    path.write_text(description_text(**parts, home=home, placement=None))
    desc = load_robot(path)
    reach = reach_for(desc.model(), desc)
    placement = place_screen(reach)
    above = np.asarray(placement.center_m) + [0.0, 0.0, 0.1]
    q, res = reach.solve(above[None])
    warnings = []
    if res[0] < 1e-3:
        home = q[0]
    else:
        warnings.append(
            f"the tip cannot reach 10 cm above the screen's centre ({res[0] * 1e3:.0f} mm off): "
            "home is the joints' zero (clipped into the limits); set joints.home_rad"
        )
    path.write_text(description_text(**parts, home=home, placement=placement))
    desc = load_robot(path)  # the final file, checked as every description is
    todo = tuple(f"servos.joints.{j}: {', '.join(TEMPLATE_TODO)}" for j in joints)
    warnings += touching(desc)
    return InitResult(path, xml, tuple(joints), placement, tuple(kp), todo, tuple(warnings))


def touching(desc) -> tuple[str, ...]:
    """The pairs of the arm's geoms that touch at ``home``: the twin's servos cannot move a
    joint whose links press on each other (the model wants an ``<exclude>`` or other
    ``contype``, ``conaffinity``)."""
    robot = desc.model()
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[robot.qpos_adr] = robot.keyframe("home")
    mujoco.mj_forward(m, d)
    pairs = {
        tuple(
            sorted((m.geom(c.geom1).name or f"#{c.geom1}", m.geom(c.geom2).name or f"#{c.geom2}"))
        )
        for c in d.contact[: d.ncon]
        if c.dist < 0
    }
    return tuple(f"geoms {a} and {b} touch at home" for a, b in sorted(pairs))
