"""What a refinement reads of a calibration dataset: its usable rows as
:class:`~jaxcal.refine.touch_model.TouchData`, and where its screen was believed to be (reading the
dataset from a run folder or file: :func:`jaxcal.runs.folder.load_dataset`)."""

from __future__ import annotations

import numpy as np

from jaxcal.data.dataset import CalibrationDataset
from jaxcal.errors import InvalidValueError, check_choice
from jaxcal.geometry.screen import ScreenFrame
from jaxcal.refine.touch_model import TouchData
from jaxcal.robot.description import load_recorded
from jaxcal.robot.nominal_scene import nominal_screen_frame


def usable_rows(ds: CalibrationDataset) -> np.ndarray:
    """Which rows of ``ds`` a refinement can use: touches and misses with read-back joints."""
    return np.isin(ds.status, ("touch", "miss")) & np.all(np.isfinite(ds.j_r), axis=1)


JOINTS = ("readback", "goal")


def touches_of(
    ds: CalibrationDataset, rows=None, robot=None, joints: str = "readback"
) -> TouchData:
    """The rows of ``ds`` a refinement can use (optionally only ``rows``, a boolean mask or
    indices): touches with their pixel, and misses (read-back joints, no pixel: the finger
    stayed above the glass), with their joint goals; with ``robot``, the gravity torques too.
    Rows without read-back joints (timeouts; the real 1-s and 3-s sessions) are refused: they
    say nothing about the arm. ``joints='goal'``: the touches as functions of the joint goals
    alone (the read-backs replaced by the goals), for a model that aims from goals (what a
    controller knows before the move)."""
    check_choice("joints", joints, JOINTS)
    sel = np.zeros(len(ds), bool)
    sel[np.arange(len(ds)) if rows is None else rows] = True
    usable = usable_rows(ds)
    if not usable[sel].any():
        raise InvalidValueError(
            "none of the chosen rows has read-back joints (j_r): a refinement needs them; the "
            "real NICO data have them in the 2-s runs only"
        )
    sel &= usable
    px = np.where((ds.status[sel] == "touch")[:, None], ds.c_r[sel], np.nan)
    q = ds.j_r[sel] if joints == "readback" else ds.j_s[sel]
    return TouchData.from_arrays(q, px, q_goal=ds.j_s[sel], robot=robot)


def screen_guess_of(ds: CalibrationDataset) -> ScreenFrame:
    """Where the dataset's screen was believed to be: the plane and pixel axes its calibration
    located, else our scene's placement; with the panel's pixel pitch (the dataset's
    ``pixel_pitch_mm`` if recorded, else our scene's panel), since the refinement's pitch prior
    is the datasheet's (a pitch located from three reference touches is good to about 10 %)."""
    scene = nominal_screen_frame(load_recorded(ds.meta))
    res = tuple(int(r) for r in ds.meta.get("resolution_px") or scene.resolution_px)
    pitch_mm = ds.meta.get("pixel_pitch_mm")
    if pitch_mm is None:
        scale = np.array(scene.resolution_px, float) / np.array(res, float)
        pitch_mm = scene.pitch_mm * scale
    pitch = np.broadcast_to(np.asarray(pitch_mm, float), (2,)) * 1e-3
    located = ScreenFrame.from_dict(ds.meta["screen"]) if ds.meta.get("screen") else scene
    u = located.u / np.linalg.norm(located.u) * pitch[0]
    v = located.v / np.linalg.norm(located.v) * pitch[1]
    centre = np.asarray(res, float) / 2  # the located screen's middle stays where it was
    origin = located.to_sim(centre) - centre[0] * u - centre[1] * v
    return ScreenFrame(origin, u, v, res)
