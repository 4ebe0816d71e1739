"""What a refinement hands the user: a calibrated MJCF of the arm, the parameters with their
intervals as JSON, and the joint offsets as motor-config offsets and ticks.

- MJCF (the input file edited, every other element kept): each joint's ``ref`` moves by minus
  its fitted offset (MuJoCo turns a hinge by ``qpos - ref``, so the commanded angle ``q`` turns
  it by ``q + offset``); the fitted bodies' ``pos`` and the fingertip site (and the finger pad
  geom at it) move by their offsets. Joint gains cannot be written into MJCF kinematics: a fit
  with gains other than 1 refuses the MJCF (they are in the JSON and the motor table), and so
  does a fitted gravity compliance (a deflection that follows the pose: aim with
  ``refined.json``'s targets, :func:`jaxcal.refine.aim.load_refined`).
- JSON: every fitted parameter with its value, sd, 95 % interval and prior (see
  :meth:`jaxcal.refine.observe.Observability.to_dict`).
- Motor offsets: a read-back that jaxcal turns into ``q`` is really ``q + offset``; NICO's
  motor config maps raw degrees ``m`` to NICO degrees ``d = sign * m - offset_cfg``, so the
  corrected config has ``offset_cfg - offset * scale`` [NICO deg] (``scale`` the joint's NICO
  degrees per degree) and the driver then reads and commands the real angle.
- A fit that did not converge, or whose touches it leaves unexplained (mean error on the glass
  above ``max_forward_mm``), refuses every export, with the reason.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from xml.etree import ElementTree

import mujoco
import numpy as np

from jaxcal.errors import InvalidValueError, ModelError
from jaxcal.refine.touch_model import TouchModel
from jaxcal.robot.assembly import compile_spec, load_spec, tool_parts
from jaxcal.robot.motor import joint_to_ticks
from jaxcal.robot.servo_table import MotorConfig

#: a refinement whose mean touch error on the glass exceeds this does not export [mm]
MAX_FORWARD_MM = 8.0
#: gains closer to 1 than this count as 1 for the MJCF (float64 round-off)
GAIN_TOL = 1e-12


class ExportRefused(InvalidValueError):
    """The fit is not good enough to hand out (the message says why)."""


def check_exportable(converged: bool, forward_mm: float, max_forward_mm=MAX_FORWARD_MM) -> None:
    """Raise :class:`ExportRefused` unless the fit converged and explains its touches."""
    if not bool(converged):
        raise ExportRefused(
            "the refinement did not converge (Levenberg-Marquardt ran out of steps or failed): "
            "nothing exported; more or better spread touches, or fewer parameter groups, help"
        )
    if not np.isfinite(forward_mm) or forward_mm > max_forward_mm:
        raise ExportRefused(
            f"the refined model leaves its touches {forward_mm:.2f} mm off on average (limit "
            f"{max_forward_mm:g} mm): the data are not explained, nothing exported; look at the "
            "outliers and the residual figure"
        )


def calibrated_xml(model: TouchModel, theta: dict, xml_path) -> str:
    """The robot's MJCF ``xml_path`` with the fitted kinematics of ``theta`` written in (every
    other element and attribute as it was; numbers at full float64 precision)."""
    gains = np.asarray(theta["joint_gain_error"], float)
    if np.any(np.abs(gains) > GAIN_TOL):
        raise ExportRefused(
            f"joint gains {(1 + gains).round(6).tolist()} differ from 1: MJCF kinematics has no "
            "joint gain; they are in params.json and the motor table (or fit without "
            "joint_gain_error)"
        )
    compliance = np.asarray(theta.get("gravity_compliance", 0.0), float)
    if np.any(compliance != 0.0):
        raise ExportRefused(
            f"gravity compliance {compliance.round(6).tolist()} rad/(N m): MJCF kinematics has no "
            "deflection that follows the pose's gravity torque; aim with refined.json's targets "
            "(jaxcal.refine.aim.load_refined), or fit without gravity_compliance"
        )
    tree = ElementTree.parse(xml_path)
    root = tree.getroot()

    def element(tag: str, name: str) -> ElementTree.Element:
        found = root.find(f".//{tag}[@name='{name}']")
        if found is None:
            raise InvalidValueError(f"{xml_path} has no <{tag} name='{name}'>")
        return found

    def shift(el: ElementTree.Element, attr: str, delta) -> None:
        old = np.array([float(x) for x in el.get(attr, "0 0 0").split()])
        el.set(attr, " ".join(repr(float(x)) for x in old + np.asarray(delta, float)))

    if root.find(".//compiler[@angle='radian']") is None:
        raise InvalidValueError(f"{xml_path}: the export writes joint refs in radians only")
    _assets_from(root, Path(xml_path).parent)
    desc = model.robot.description
    if desc is not None:
        _write_assembled(root, desc, model.robot.mj_model, element)
    for name, off in zip(model.joint_names, np.asarray(theta["joint_offset"], float), strict=True):
        joint = element("joint", name)
        joint.set("ref", repr(float(joint.get("ref", "0")) - float(off)))
    for name, delta in zip(model.bodies, np.asarray(theta["body_offset"], float), strict=True):
        shift(element("body", name), "pos", delta)
    tip = np.asarray(theta["fingertip"], float)
    shift(element("site", model.fk.frame), "pos", tip)
    pad_name = desc.tool.pad_geom if desc is not None else "right_index_pad"
    pad = root.find(f".//geom[@name='{pad_name}']")
    if pad is not None:
        shift(pad, "pos", tip)
    return ElementTree.tostring(root, encoding="unicode")


def _text(value) -> str:
    if isinstance(value, str | int):
        return str(value)
    return " ".join(repr(float(v)) for v in np.ravel(value))


def _assets_from(root: ElementTree.Element, folder: Path) -> None:
    """Make the model's asset folders absolute: the calibrated file lives elsewhere."""
    compiler = root.find("compiler")
    if compiler is None:
        compiler = ElementTree.SubElement(root, "compiler")
    given = [a for a in ("assetdir", "meshdir", "texturedir") if compiler.get(a)]
    for attr in given:
        if not Path(compiler.get(attr)).is_absolute():
            compiler.set(attr, str((folder / compiler.get(attr)).resolve()))
    if not given:
        compiler.set("assetdir", str(folder.resolve()))


def _write_assembled(root, desc, m: mujoco.MjModel, element) -> None:
    """What the description adds to its model (:mod:`jaxcal.robot.assembly`), written into the
    MJCF: the tool, the twin's servos (and their armature), ``home`` (values from the
    assembled model ``m``)."""
    tool = desc.tool
    if tool.body is not None and root.find(f".//site[@name='{tool.site}']") is None:
        body = element("body", tool.body)
        for kind, attrs in tool_parts(tool):
            ElementTree.SubElement(body, kind, {k: _text(v) for k, v in attrs.items()})
    if desc.servo_kp is not None:
        acts = root.find("actuator")
        acts = ElementTree.SubElement(root, "actuator") if acts is None else acts
        driven = {el.get("joint") for el in acts}
        for joint, kp in zip(desc.joint_names, desc.servo_kp):
            if joint in driven:
                continue
            ElementTree.SubElement(
                acts, "position", name=f"{joint}_servo", joint=joint, kp=repr(float(kp))
            )
            el = element("joint", joint)
            if el.get("armature") is None:
                el.set("armature", repr(float(m.dof_armature[m.jnt_dofadr[m.joint(joint).id]])))
    if desc.home_rad is not None:
        keys = root.find("keyframe")
        keys = ElementTree.SubElement(root, "keyframe") if keys is None else keys
        for old in keys.findall("key[@name='home']"):
            keys.remove(old)
        k = m.key("home")
        attrs = {"name": "home", "qpos": _text(k.qpos)}
        if m.nu:
            attrs["ctrl"] = _text(k.ctrl)
        ElementTree.SubElement(keys, "key", attrs)


def calibrated_model(model: TouchModel, theta: dict, xml_path) -> mujoco.MjModel:
    """The calibrated MJCF (see :func:`calibrated_xml`) compiled as jaxcal loads a model: its
    missing meshes stood in for (its asset folders are absolute, so any folder holds it)."""
    with tempfile.TemporaryDirectory(prefix="jaxcal-calibrated-") as tmp:
        path = Path(tmp) / "calibrated.xml"
        path.write_text(calibrated_xml(model, theta, xml_path))
        return compile_spec(load_spec(path, warn=False), path)


def write_mjcf(model: TouchModel, theta: dict, xml_path, out_path) -> Path:
    """Write the calibrated MJCF (see :func:`calibrated_xml`) to ``out_path``; MuJoCo must
    compile it."""
    text = calibrated_xml(model, theta, xml_path)
    out = Path(out_path)
    out.write_text(text)
    try:  # as jaxcal loads a model: its missing meshes stood in for
        compile_spec(load_spec(out, warn=False), out)
    except ModelError:
        out.unlink()
        raise
    return out


def motor_offsets(model: TouchModel, theta: dict, config: MotorConfig) -> list[dict]:
    """Per joint: the fitted offset [rad, deg], the config's offset before and after [NICO deg]
    and the correction in raw ticks (what a Dynamixel driver adds to the position it reads)."""
    rows = []
    for name, off in zip(model.joint_names, np.asarray(theta["joint_offset"], float), strict=True):
        motor = config.motor(name)
        new = motor.offset_deg - np.rad2deg(off) * motor.deg_scale
        ticks = float(joint_to_ticks(motor, off) - joint_to_ticks(motor, 0.0))
        rows.append(
            {
                "joint": name,
                "offset_rad": float(off),
                "offset_deg": float(np.rad2deg(off)),
                "config_offset_nico_deg": float(motor.offset_deg),
                "corrected_offset_nico_deg": float(new),
                "ticks": ticks,
            }
        )
    return rows


def write_motor_config(rows: list[dict], config_json, out_path) -> Path:
    """NICO's motor-config JSON ``config_json`` with the arm joints' offsets corrected (the rest
    of the file as it was)."""
    doc = json.loads(Path(config_json).read_text())
    for row in rows:
        doc["motors"][row["joint"]]["offset"] = round(row["corrected_offset_nico_deg"], 4)
    out = Path(out_path)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    return out


def write_params_json(observability, out_path, extra: dict | None = None) -> Path:
    """The fitted parameters with their intervals (an :class:`Observability`) as JSON."""
    out = Path(out_path)
    out.write_text(json.dumps({**observability.to_dict(), **(extra or {})}, indent=2) + "\n")
    return out
