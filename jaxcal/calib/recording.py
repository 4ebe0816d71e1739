"""Rerun recording of a calibration run: a ``.rrd`` file sink, never a viewer or a network
connection. Entities (simulator frame under ``world/``, screen pixels under ``px/``):

- ``world/screen/plane`` (mesh), ``world/screen/axes`` (pixel x / y axes), ``world/reference``;
- ``world/workspace`` and ``px/workspace`` (the reachable polygon);
- ``world/heights`` (the height grid as a surface; unmeasured nodes in ``world/heights/missed``);
- ``world/targets`` / ``px/targets`` (all targets, static), and per touch (timeline ``touch``):
  ``world/arm`` (the MJCF's capsules posed by the read-back joints), ``world/touches`` and
  ``px/touches``, ``world/deviation`` and ``px/deviation`` (arrows target -> touch),
  ``px/misses``, ``errors/touch_mm`` (the 2-D error in the located screen's metric).

Per-touch data are buffered and sent with ``send_columns`` every ``batch`` touches and at the end.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

TIMELINE = "touch"


def _blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="simulator frame"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/px", name="screen pixels"),
                rrb.TimeSeriesView(origin="/errors", name="touch error [mm]"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def log_screen(rr, rec, origin, u, v, resolution_px) -> None:
    """Log the screen (static) to ``rec``: its plane as a mesh and its pixel axes under
    ``world/screen``, from the pixel origin ``origin`` [m] and pixel axes ``u``, ``v`` [m/px]."""
    origin, u, v = (np.asarray(a, float) for a in (origin, u, v))
    w, h = resolution_px
    px = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    corners = origin + px[:, :1] * u + px[:, 1:] * v
    rec.log(
        "world/screen/plane",
        rr.Mesh3D(
            vertex_positions=corners,
            triangle_indices=[[0, 1, 2], [0, 2, 3]],
            albedo_factor=[40, 60, 110, 160],
        ),
        static=True,
    )
    rec.log(
        "world/screen/axes",
        rr.Arrows3D(
            origins=[origin] * 2,
            vectors=[u * w, v * h],
            labels=["px_x", "px_y"],
            colors=[[230, 60, 60], [60, 200, 60]],
        ),
        static=True,
    )


def arm_capsules(model, data, qpos_adr, q, caps=None):
    """The capsule geoms of ``model`` posed at joints ``q`` (the others at ``qpos0``; ``data``
    is overwritten): (start points (k, 3), quaternions xyzw (k, 4), lengths (k,), radii (k,))."""
    if caps is None:
        caps = np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE)
    data.qpos[:] = model.qpos0
    data.qpos[qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    R = data.geom_xmat[caps].reshape(-1, 3, 3)
    half = model.geom_size[caps, 1]
    start = data.geom_xpos[caps] - R[:, :, 2] * half[:, None]
    quat = np.empty((len(caps), 4))
    for k, Rk in enumerate(R):
        mujoco.mju_mat2Quat(quat[k], Rk.ravel())
    return start, quat[:, [1, 2, 3, 0]], 2 * half, model.geom_size[caps, 0]


class Recorder:
    """Writes the run's recording to ``path``."""

    def __init__(self, path: Path, recording_id: str, robot, batch: int = 25):
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.rec = rr.RecordingStream("jaxcal-calibrate", recording_id=recording_id)
        self.rec.save(str(self.path), default_blueprint=_blueprint())
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.robot = robot
        self.model = robot.mj_model
        self.data = mujoco.MjData(self.model)
        self.caps = np.flatnonzero(self.model.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE)
        self.batch = batch
        self._buf: list[dict] = []
        self._frame = None

    # -- static -----------------------------------------------------------------------------------
    def screen(self, frame, ref_px, ref_m) -> None:
        rr, rec = self.rr, self.rec
        self._frame = frame
        log_screen(rr, rec, frame.origin, frame.u, frame.v, frame.resolution_px)
        rec.log(
            "world/reference",
            rr.Points3D(
                ref_m,
                radii=0.004,
                colors=[255, 200, 0],
                labels=[f"ref {i + 1}" for i in range(len(ref_m))],
            ),
            static=True,
        )
        rec.log("px/reference", rr.Points2D(ref_px, radii=8, colors=[255, 200, 0]), static=True)

    def workspace(self, ws, frame) -> None:
        rr, rec = self.rr, self.rec
        loop = np.r_[ws.polygon_px, ws.polygon_px[:1]]
        rec.log("px/workspace", rr.LineStrips2D([loop], colors=[200, 200, 200]), static=True)
        rec.log(
            "world/workspace",
            rr.LineStrips3D([frame.to_sim(loop)], colors=[200, 200, 200]),
            static=True,
        )

    def heights(self, grid, missed) -> None:
        rr, rec = self.rr, self.rec
        nx, ny = grid.shape
        verts = np.c_[grid.nodes(), grid.z.ravel()]
        idx = np.arange(nx * ny).reshape(nx, ny)
        tris = [
            [idx[i, j], idx[i + 1, j], idx[i + 1, j + 1]]
            for i in range(nx - 1)
            for j in range(ny - 1)
        ]
        tris += [
            [idx[i, j], idx[i + 1, j + 1], idx[i, j + 1]]
            for i in range(nx - 1)
            for j in range(ny - 1)
        ]
        rec.log(
            "world/heights",
            rr.Mesh3D(
                vertex_positions=verts, triangle_indices=tris, albedo_factor=[220, 140, 40, 140]
            ),
            static=True,
        )
        rec.log(
            "world/heights/nodes",
            rr.Points3D(verts, radii=0.002, colors=[220, 140, 40]),
            static=True,
        )
        if np.any(missed):
            rec.log(
                "world/heights/missed",
                rr.Points3D(verts[missed.ravel()], radii=0.004, colors=[255, 0, 0]),
                static=True,
            )

    def targets(self, sets, frame) -> None:
        rr, rec = self.rr, self.rec
        px = np.concatenate([p for _, p in sets])
        labels = np.concatenate([[n] * len(p) for n, p in sets]).tolist()
        rec.log(
            "px/targets",
            rr.Points2D(px, radii=5, colors=[230, 50, 50], labels=labels, show_labels=False),
            static=True,
        )
        rec.log(
            "world/targets",
            rr.Points3D(frame.to_sim(px), radii=0.002, colors=[230, 50, 50]),
            static=True,
        )

    # -- per touch --------------------------------------------------------------------------------
    def touch(self, record: dict, frame) -> None:
        self._frame = frame
        self._buf.append(record)
        if len(self._buf) >= self.batch:
            self.flush()

    def _arm_capsules(self, q):
        return arm_capsules(self.model, self.data, self.robot.qpos_adr, q, self.caps)

    def flush(self) -> None:
        if not self._buf:
            return
        rr, rec, frame = self.rr, self.rec, self._frame
        recs, self._buf = self._buf, []
        idx = np.array([r["index"] for r in recs])
        target = np.array([r["target_px"] for r in recs], float)
        touch = np.array(
            [r["c_r"] if r["c_r"] is not None else [np.nan, np.nan] for r in recs], float
        )
        hit = np.all(np.isfinite(touch), axis=1)
        time = [rr.TimeColumn(TIMELINE, sequence=idx[hit])]
        if np.any(hit):
            t3, p3 = frame.to_sim(target[hit]), frame.to_sim(touch[hit])
            err = np.linalg.norm(p3 - t3, axis=1) * 1e3
            rec.send_columns(
                "errors/touch_mm", indexes=time, columns=rr.Scalars.columns(scalars=err)
            )
            rec.send_columns(
                "px/touches", indexes=time, columns=rr.Points2D.columns(positions=touch[hit])
            )
            rec.send_columns(
                "px/deviation",
                indexes=time,
                columns=rr.Arrows2D.columns(origins=target[hit], vectors=touch[hit] - target[hit]),
            )
            rec.send_columns(
                "world/touches", indexes=time, columns=rr.Points3D.columns(positions=p3)
            )
            rec.send_columns(
                "world/deviation",
                indexes=time,
                columns=rr.Arrows3D.columns(origins=t3, vectors=p3 - t3),
            )
        if np.any(~hit):
            rec.send_columns(
                "px/misses",
                indexes=[rr.TimeColumn(TIMELINE, sequence=idx[~hit])],
                columns=rr.Points2D.columns(positions=target[~hit]),
            )
        posed = [
            (r["index"], self._arm_capsules(np.asarray(r["j_r"], float)))
            for r in recs
            if r["j_r"] and all(x is not None for x in r["j_r"])
        ]
        if posed:
            n = len(self.caps)
            cols = [np.concatenate([p[1][k] for p in posed]) for k in range(4)]
            rec.send_columns(
                "world/arm",
                indexes=[rr.TimeColumn(TIMELINE, sequence=[p[0] for p in posed])],
                columns=rr.Capsules3D.columns(
                    translations=cols[0], quaternions=cols[1], lengths=cols[2], radii=cols[3]
                ).partition([n] * len(posed)),
            )

    def close(self) -> None:
        self.flush()
        self.rec.flush()
        self.rec.disconnect()
