"""Loading a MuJoCo model and naming its parts (host side, numpy only).

``RobotModel`` is the one place where names (joints, bodies, sites) become indices. Everything
downstream (kinematics, twin, hardware) takes a ``RobotModel`` so that a wrong name is caught once,
with the list of valid names.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from jaxcal.errors import ModelError, NameNotFoundError

if TYPE_CHECKING:
    from jaxcal.robot.description import RobotDescription

_OBJ = {
    "joint": mujoco.mjtObj.mjOBJ_JOINT,
    "body": mujoco.mjtObj.mjOBJ_BODY,
    "site": mujoco.mjtObj.mjOBJ_SITE,
    "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR,
    "geom": mujoco.mjtObj.mjOBJ_GEOM,
    "keyframe": mujoco.mjtObj.mjOBJ_KEY,
}
_COUNT = {
    "joint": "njnt",
    "body": "nbody",
    "site": "nsite",
    "actuator": "nu",
    "geom": "ngeom",
    "keyframe": "nkey",
}


def names_of(model: mujoco.MjModel, kind: str) -> list[str]:
    """All names of one kind of object ('joint', 'body', 'site', ...) in ``model``."""
    n = getattr(model, _COUNT[kind])
    return [mujoco.mj_id2name(model, _OBJ[kind], i) or "" for i in range(n)]


def name_to_id(model: mujoco.MjModel, kind: str, name: str) -> int:
    """Index of a named object; raises NameNotFoundError listing the valid names."""
    idx = mujoco.mj_name2id(model, _OBJ[kind], name)
    if idx < 0:
        raise NameNotFoundError(kind, name, [n for n in names_of(model, kind) if n])
    return idx


@dataclasses.dataclass(frozen=True, eq=False)
class RobotModel:
    """A compiled MuJoCo model plus the ordered list of joints that we command.

    Attributes:
        mj_model: the compiled ``mujoco.MjModel``.
        joint_names: the commanded joints, in the order of every ``q`` array [rad or m].
        joint_ids: their MuJoCo joint indices.
        qpos_adr: their addresses in ``qpos``.
        lower, upper: joint limits [rad], shape (n,); +-inf where a joint has no limit.
        source: the file the model was read from, if any.
        description: the robot description it was built from (its tool, servos, priors), if
            any (:meth:`jaxcal.robot.description.RobotDescription.model`).
    """

    mj_model: mujoco.MjModel
    joint_names: tuple[str, ...]
    joint_ids: np.ndarray
    qpos_adr: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    source: Path | None = None
    description: RobotDescription | None = None

    @classmethod
    def from_xml(cls, path: str | Path, joint_names: Sequence[str] | None = None) -> RobotModel:
        """Compile an MJCF (or URDF) file. ``joint_names`` defaults to all hinge/slide joints."""
        path = Path(path)
        if not path.exists():
            raise ModelError(f"model file not found: {path}")
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as exc:
            raise ModelError(f"MuJoCo cannot compile {path}: {exc}") from exc
        return cls.from_mj_model(model, joint_names, source=path)

    @classmethod
    def from_mj_model(
        cls,
        model: mujoco.MjModel,
        joint_names: Sequence[str] | None = None,
        source: Path | None = None,
        description: RobotDescription | None = None,
    ) -> RobotModel:
        movable = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        if joint_names is None:
            joint_names = [
                mujoco.mj_id2name(model, _OBJ["joint"], j)
                for j in range(model.njnt)
                if int(model.jnt_type[j]) in movable
            ]
        ids = np.array([name_to_id(model, "joint", n) for n in joint_names], dtype=int)
        for n, j in zip(joint_names, ids):
            if int(model.jnt_type[j]) not in movable:
                raise ModelError(
                    f"joint {n!r} is not a hinge or slide joint; only those are commanded"
                )
        if len(set(joint_names)) != len(joint_names):
            raise ModelError(f"joint names repeat: {list(joint_names)}")
        limited = model.jnt_limited[ids].astype(bool)
        lower = np.where(limited, model.jnt_range[ids, 0], -np.inf)
        upper = np.where(limited, model.jnt_range[ids, 1], np.inf)
        return cls(
            mj_model=model,
            joint_names=tuple(joint_names),
            joint_ids=ids,
            qpos_adr=model.jnt_qposadr[ids].astype(int),
            lower=lower,
            upper=upper,
            source=source,
            description=description,
        )

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def frame_id(self, name: str) -> tuple[str, int]:
        """Resolve a frame name: a site first, else a body. Returns (kind, index)."""
        model = self.mj_model
        if mujoco.mj_name2id(model, _OBJ["site"], name) >= 0:
            return "site", name_to_id(model, "site", name)
        if mujoco.mj_name2id(model, _OBJ["body"], name) >= 0:
            return "body", name_to_id(model, "body", name)
        valid = [n for n in names_of(model, "site") + names_of(model, "body") if n]
        raise NameNotFoundError("frame (site or body)", name, valid)

    def keyframe(self, name: str = "home") -> np.ndarray:
        """The commanded joints' values in a named keyframe [rad], shape (n,)."""
        k = name_to_id(self.mj_model, "keyframe", name)
        return self.mj_model.key_qpos[k, self.qpos_adr].copy()

    def sample_configurations(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` joint vectors drawn uniformly inside the limits, shape (n, n_joints) [rad].

        Joints without limits are drawn in [-pi, pi]."""
        rng = np.random.default_rng(seed)
        lo = np.where(np.isfinite(self.lower), self.lower, -np.pi)
        hi = np.where(np.isfinite(self.upper), self.upper, np.pi)
        return rng.uniform(lo, hi, size=(n, self.n_joints))


def tool_site(robot: RobotModel) -> str:
    """The site that touches: its description's tool site (``fingertip`` for a model without a
    description)."""
    return "fingertip" if robot.description is None else robot.description.tool.site


def tool_pad(robot: RobotModel) -> str | None:
    """The geom of the tool's pad: its description's (None for a model without one)."""
    return None if robot.description is None else robot.description.tool.pad_geom
