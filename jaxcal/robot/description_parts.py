"""A robot description's parts, each read from its table of the description file: the tool
that touches (:class:`Tool`), where the screen is expected (:class:`Screen`), what the twin
needs (:class:`Twin`), one servo of the servo table (:func:`read_servo`), the procedure's reach
limits (:func:`read_reach_limits`), how recordings draw the arm (:class:`Visual`); and how the
file names the files it refers to (:func:`resolve_file`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from jaxcal.errors import InvalidValueError
from jaxcal.paths import shared_path
from jaxcal.robot.motor import Motor
from jaxcal.robot.toml_table import Table, numbers, per_joint


def resolve_file(path: Path, name: str) -> Path:
    """A model file named in the description: ``shared:REL`` in ``../shared``, else beside it."""
    if name.startswith("shared:"):
        return shared_path(*name.removeprefix("shared:").split("/"))
    return (path.parent / name).resolve()


@dataclasses.dataclass(frozen=True)
class Tool:
    """The touching point: ``site`` (the pad's centre), the ``pad_geom`` that meets the glass,
    and the ``clearance_geoms`` that must stay ``min_clearance_m`` above the pad; the screen
    senses the pad and the tool's ``side_geoms`` (a finger's side, a stylus).

    A tool the model lacks (a stylus held in a gripper) is added to ``body``: the site and a
    sphere pad of ``pad_radius_m`` at ``pos_m`` in the body's frame, and where ``stylus_from_m``
    is given, the stylus from there to the pad (geom ``<site>_stylus``).

    ``axis`` (optional): the direction, in the site's frame, that the tool points along (a
    stylus's length): the procedure's IK then touches with it pointing down, at most
    ``max_tilt_deg`` off the vertical (without one: any posture whose hand stays above the pad,
    as a finger touches)."""

    site: str
    pad_geom: str
    clearance_geoms: tuple[str, ...]
    min_clearance_m: float
    side_geoms: tuple[str, ...] = ()
    body: str | None = None
    pos_m: tuple[float, float, float] | None = None
    pad_radius_m: float = 0.004
    stylus_from_m: tuple[float, float, float] | None = None
    axis: tuple[float, float, float] | None = None
    max_tilt_deg: float = 30.0


@dataclasses.dataclass(frozen=True)
class Screen:
    """Where the touchscreen is expected: its touch surface's centre ``center_m`` in the base
    frame and its yaw, its pixel pitch and resolution; in the scene, the site at its pixel origin
    and the geom of its active area. A description without a scene file gets this screen on a
    table (:func:`jaxcal.robot.assembly.add_screen`)."""

    origin_site: str
    active_geom: str
    resolution_px: tuple[int, int]
    pixel_pitch_mm: tuple[float, float]
    center_m: tuple[float, float, float]
    yaw_rad: float = 0.0


@dataclasses.dataclass(frozen=True)
class Twin:
    """What the twin needs besides the scene: its ``default_profile`` (a profile file; None: the
    nominal arm), the ``bodies`` whose origins a profile may offset (chain order), the
    ``finger_body`` that may give way when it presses (None: a rigid tool), the spread of the
    joints' gains in a random profile at severity 1, the bodies that can never reach the
    table (their contacts are not computed), and the touch noise its physics has shown
    (``touch_noise_mm``: per axis on the glass, measured by ``bench fleet``; None: not measured)."""

    default_profile: Path | None
    bodies: tuple[str, ...]
    finger_body: str | None
    gain_sd: tuple[float, ...]
    unreachable_from_table: tuple[str, ...] = ()
    touch_noise_mm: float | None = None


@dataclasses.dataclass(frozen=True)
class Visual:
    """How recordings draw the arm (``[visual]``): the visual meshes of the URDF ``urdf``
    (``shared:REL`` or beside the description; by default the description's ``urdf``), each of
    its links on the model's body of the same name, or of the name ``links`` gives it (URDF link
    -> MJCF body, where the names differ). Without a URDF, or where its meshes are missing, the
    model's own geoms are drawn (see :mod:`jaxcal.recording.arm_visual`)."""

    urdf: str | None = None
    links: tuple[tuple[str, str], ...] = ()


def read_visual(t: Table | None, urdf: str | None) -> Visual:
    """``[visual]`` (optional; ``urdf``: the description's own, the default)."""
    if t is None:
        return Visual(urdf)
    source = t.get("urdf", str, urdf)
    links = t.table("links", required=False)
    pairs = ()
    if links is not None:
        pairs = tuple((k, links.get(k, str)) for k in list(links.doc))
        links.done()
    t.done()
    if pairs and source is None:
        raise InvalidValueError(f"{t.path}: visual.links needs a URDF (visual.urdf or urdf)")
    return Visual(source, pairs)


def read_tool(t: Table) -> Tool:
    site, pad = t.get("site", str), t.get("pad_geom", str)
    clearance = tuple(t.get("clearance_geoms", list, []))
    min_clearance = float(t.get("min_clearance_m", (int, float)))
    side = tuple(t.get("side_geoms", list, []))
    pointing = _pointing(t)
    body = t.get("body", str, None)
    if body is None:
        given = sorted({"pos_m", "pad_radius_m", "stylus_from_m"} & set(t.doc))
        if given:
            raise InvalidValueError(
                f"{t.path}: tool.{given[0]} places a tool the model lacks: it needs tool.body"
            )
        t.done()
        return Tool(site, pad, clearance, min_clearance, side, **pointing)
    stylus = numbers(t, "stylus_from_m", 3, None)
    tool = Tool(
        site,
        pad,
        clearance,
        min_clearance,
        side + ((f"{site}_stylus",) if stylus is not None else ()),
        body,
        numbers(t, "pos_m", 3),
        float(t.get("pad_radius_m", (int, float), 0.004)),
        stylus,
        **pointing,
    )
    t.done()
    return tool


def _pointing(t: Table) -> dict:
    """``axis`` (a unit vector) and ``max_tilt_deg`` of a tool table (see :class:`Tool`)."""
    axis = numbers(t, "axis", 3, None)
    tilt = float(t.get("max_tilt_deg", (int, float), 30.0))
    if axis is None:
        return {}
    norm = sum(a * a for a in axis) ** 0.5
    if not norm > 0:
        raise InvalidValueError(f"{t.path}: tool.axis {list(axis)} has no direction")
    if not 0 < tilt < 90:
        raise InvalidValueError(f"{t.path}: tool.max_tilt_deg {tilt:g} not in (0, 90)")
    return {"axis": tuple(float(a) / norm for a in axis), "max_tilt_deg": tilt}


def read_screen(sc: Table | None) -> Screen | None:
    if sc is None:
        return None
    screen = Screen(
        sc.get("origin_site", str, "screen_px_origin"),
        sc.get("active_geom", str, "screen_active"),
        tuple(int(v) for v in numbers(sc, "resolution_px", 2)),
        numbers(sc, "pixel_pitch_mm", 2),
        numbers(sc, "center_m", 3),
        float(sc.get("yaw_rad", (int, float), 0.0)),
    )
    sc.done()
    return screen


def read_twin(tw: Table | None, names: tuple[str, ...], prior_bodies: tuple[str, ...]) -> Twin:
    if tw is None:
        return Twin(None, prior_bodies, None, (0.02,) * len(names))
    profile = tw.get("default_profile", str, None)
    gains = tw.table("gain_sd", required=False)
    twin = Twin(
        None if profile is None else resolve_file(tw.path, profile),
        tuple(tw.get("bodies", list, list(prior_bodies))),
        tw.get("finger_body", str, None),
        (0.02,) * len(names) if gains is None else per_joint(gains, names),
        tuple(tw.get("unreachable_from_table", list, [])),
        tw.get("touch_noise_mm", (int, float), None),
    )
    if twin.touch_noise_mm is not None and not twin.touch_noise_mm > 0:
        raise InvalidValueError(f"{tw.path}: twin.touch_noise_mm must be > 0 [mm]")
    tw.done()
    if twin.default_profile is not None and not twin.default_profile.is_file():
        raise InvalidValueError(f"{tw.path}: twin.default_profile {profile!r} does not exist")
    return twin


def read_reach_limits(t: Table | None, names: tuple[str, ...]):
    """``[procedure.reach_limits_rad]``: joint name -> [lo, hi] for some of ``names``."""
    if t is None:
        return None
    extra = sorted(set(t.doc) - set(names))
    if extra:
        raise InvalidValueError(
            f"{t.path}: {t.where} has {', '.join(extra)}, which joints.names does not list "
            f"({', '.join(names)})"
        )
    out = []
    for n in names:
        lo, hi = numbers(t, n, 2, (-np.inf, np.inf))
        if not lo < hi:
            raise InvalidValueError(f"{t.path}: {t.key_path(n)} must be [lo, hi] with lo < hi")
        out.append((lo, hi))
    return tuple(out)


def read_servo(table: Table, joint: str) -> Motor:
    """The servo of ``joint`` in ``[servos.joints]`` (``table``)."""
    t = table.table(joint)
    direction = t.get("direction", int)
    if direction not in (1, -1):
        raise InvalidValueError(f"{t.path}: {t.where}.direction must be 1 or -1, got {direction}")
    shadows = []
    for k, sh in enumerate(t.get("shadows", list, [])):
        st = Table(sh, f"{t.where}.shadows[{k}]", t.path)
        shadows.append((st.get("id", int), st.get("direction", int)))
        st.done()
    try:
        servo = Motor(
            joint,
            t.get("id", int),
            t.get("model", str),
            float(t.get("offset_deg", (int, float))),
            "direct" if direction == 1 else "indirect",
            numbers(t, "limit_deg", 2),
            float(t.get("deg_scale", (int, float), 1.0)),
            tuple(shadows),
            t.get("drive_mode", str, "normal"),
            _todo(t),
        )
    except InvalidValueError as exc:
        if str(exc).startswith(str(t.path)):
            raise
        raise InvalidValueError(f"{t.path}: {t.where}: {exc}") from exc
    t.done()
    return servo


#: the servo fields a description may mark as still to fill in (``todo = [...]``)
TODO_FIELDS = ("id", "model", "direction", "offset_deg", "limit_deg", "drive_mode", "shadows")


def _todo(t: Table) -> tuple[str, ...]:
    todo = tuple(t.get("todo", list, []))
    bad = [f for f in todo if f not in TODO_FIELDS]
    if bad:
        raise InvalidValueError(
            f"{t.path}: {t.where}.todo names {bad}; valid fields: {', '.join(TODO_FIELDS)}"
        )
    return todo
