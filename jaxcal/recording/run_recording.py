"""Rerun recordings: ``.rrd`` file sinks, never a viewer or a network connection.

One :class:`Recording` per run: a ``jaxcal calibrate`` run folder's ``recording.rrd``, or an
experiment's (collection, training, refinement, evaluation, relocation in one file). Its
recording id is the run's name and start time (``m3-20261217-103000``), never a path. Entities
(simulator frame under ``world/``, screen pixels under ``px/``; ``PHASE``: ``collection``,
``evaluation``, ...):

- static: ``world/screen/plane`` (mesh) and ``world/screen/axes`` (pixel x / y axes),
  ``world/reference`` (when the phase touched reference points), ``world/workspace`` and
  ``px/workspace`` (the reachable polygon), ``world/heights`` (the height grid as a surface;
  unmeasured nodes in ``world/heights/missed``), ``{world,px}/PHASE/targets``;
- per touch, on the ``touch`` timeline (counted over the whole run, so that one phase's touches
  follow the other's): ``world/arm/BODY`` (each body of the arm's model posed by the read-back
  joints; static, the meshes they carry and a label saying what they are drawn from: see
  :mod:`jaxcal.recording.arm_visual`),
  ``{world,px}/PHASE/touch`` and ``.../error`` (the arrow target -> touch, coloured by the error
  on the fixed scale 0 .. :data:`ERROR_SCALE_MM`), ``{world,px}/PHASE/miss`` (the target of a
  touch that never came), ``errors/PHASE`` (the 2-D error [mm] in the located screen's metric),
  ``joints/PHASE/JOINT`` (goal minus read-back [deg of the joint]);
- static summaries, written when the phase ends: ``{world,px}/PHASE/all/touches``,
  ``.../all/errors`` and ``.../all/misses``: every touch at once, whatever the time cursor;
- ``training/MODEL/FOLD``: the training loss per epoch (the ``epoch`` timeline), and
  ``training_chart/MODEL``: the final fit's loss per epoch as a static bar chart (the viewer
  opens on ``touch``, and a time series shows only the data of the timeline it is on).

Per-touch data are buffered and sent with ``send_columns`` every ``batch`` touches and at the end.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from jaxcal.recording.arm_visual import arm_visual, body_poses, log_arm, send_arm_poses
from jaxcal.recording.parts import (  # noqa: F401  (the recording's API, in one place)
    EPOCH,
    ERROR_SCALE_MM,
    PHASES,
    TIMELINE,
    error_colors,
    log_screen,
    recording_id,
    run_blueprint,
)


class Recording:
    """One run's recording, written to ``path`` (``run_id``: see :func:`recording_id`).
    ``phases``: those the run will log (they shape the blueprint); ``extra_series``: more
    time-series views for the blueprint (see :func:`run_blueprint`). Phases log through
    :meth:`phase`; the touch timeline runs on from one phase to the next. A :meth:`part`
    (another process's phase) poses the arm but leaves its meshes to the recording it is merged
    into (:meth:`arm`)."""

    def __init__(
        self,
        path,
        run_id: str,
        phases=("collection",),
        extra_series=(),
        first_touch: int = 0,
        rename: dict | None = None,
        draw_arm: bool = True,
    ):
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.id = run_id
        self.phases = tuple(phases)
        self.rec = rr.RecordingStream("jaxcal", recording_id=run_id)
        self.rec.save(str(self.path), default_blueprint=run_blueprint(phases, extra_series))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.next_touch = int(first_touch)  # the first touch step of the next phase
        self.rename = dict(rename or {})  # phase name -> the name it is logged under
        self.draw_arm = draw_arm
        self._arm_drawn = False
        self._closed = False

    @classmethod
    def part(cls, spec: dict) -> Recording:
        """A part of a run's recording written by another process (``spec``: ``path``, ``id``,
        ``phase``, ``first_touch``; what :meth:`part_spec` gives), merged back with
        :meth:`merge`: its phase logged under ``spec["phase"]``, its touches from
        ``first_touch`` on."""
        names = {p: spec["phase"] for p in PHASES}
        return cls(
            spec["path"], spec["id"], (spec["phase"],), (), spec["first_touch"], names, False
        )

    def part_spec(self, path, phase: str, first_touch: int) -> dict:
        """What a worker process needs to write phase ``phase`` of this recording to ``path``
        (a plain dict: it crosses the process boundary)."""
        return {"path": str(path), "id": self.id, "phase": phase, "first_touch": int(first_touch)}

    def merge(self, part_path) -> None:
        """Append a part's data (same recording id) to this recording and remove the part."""
        part = Path(part_path)
        self.rec.send_chunks(self.rr.chunk.RrdReader(str(part)).stream())
        part.unlink()

    def phase(self, name: str, robot, batch: int = 25) -> Recorder:
        """A :class:`Recorder` of phase ``name`` whose touches follow the ones logged so far."""
        if self.draw_arm:
            self.arm(robot)
        return Recorder(self, self.rename.get(name, name), robot, self.next_touch, batch)

    def arm(self, robot) -> None:
        """Log the meshes of ``robot``'s arm (a :class:`jaxcal.robot.model.RobotModel`) under
        ``world/arm``, once per recording (the phases pose them)."""
        if not self._arm_drawn:
            self._arm_drawn = True
            visual = arm_visual(robot)
            log_arm(self.rr, self.rec, visual)
            self.rec.send_property(
                "arm", self.rr.AnyValues(source=visual.source, missing=list(visual.missing) or None)
            )

    def training(self, model: str, curves: dict) -> None:
        """Training curves of ``model``: ``{name: loss per epoch}`` (e.g. ``"fold 1"`` ..
        ``"all rows"``), on the ``epoch`` timeline, under ``training/MODEL/NAME`` (spaces as
        ``_``); and the last curve (the final fit) as a static bar chart per epoch under
        ``training_chart/MODEL``, which the viewer shows on any timeline (it opens on
        ``touch``, where the epoch series are not)."""
        rr, rec = self.rr, self.rec
        esc = rr.escape_entity_path_part
        name, loss = list(curves.items())[-1]
        loss = np.asarray(loss, float).reshape(-1)
        rec.log(
            f"training_chart/{esc(model.replace(' ', '_'))}",
            rr.BarChart(loss, abscissa=np.arange(1, len(loss) + 1), color=[31, 119, 180]),
            static=True,
        )
        colors = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189]]
        for k, (name, loss) in enumerate(curves.items()):
            loss = np.asarray(loss, float).reshape(-1)
            entity = f"training/{esc(model.replace(' ', '_'))}/{esc(str(name).replace(' ', '_'))}"
            last = name == "all rows"
            rec.log(
                entity,
                rr.SeriesLines(
                    names=f"{model} {name} (loss)",
                    colors=[240, 240, 240] if last else colors[k % len(colors)],
                    widths=3 if last else 1.5,
                ),
                static=True,
            )
            rec.send_columns(
                entity,
                indexes=[rr.TimeColumn(EPOCH, sequence=np.arange(1, len(loss) + 1))],
                columns=rr.Scalars.columns(scalars=loss),
            )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()


class Recorder:
    """One phase of a :class:`Recording` (what the procedure logs through): the screen, the
    workspace, the heights, the targets, and the touches, their touch steps shifted by
    ``offset`` (the touches logged before this phase)."""

    def __init__(self, recording: Recording, phase: str, robot, offset: int = 0, batch: int = 25):
        self.recording = recording
        self.rr, self.rec = recording.rr, recording.rec
        self.phase = phase
        self.offset = int(offset)
        self.robot = robot
        self.model = robot.mj_model
        self.data = mujoco.MjData(self.model)
        self.batch = batch
        self._buf: list[dict] = []
        self._seen: dict[int, tuple] = {}  # touch index -> (target px, touch px or NaN)
        self._frame = None
        esc = self.rr.escape_entity_path_part
        self._joints = [f"joints/{phase}/{esc(n)}" for n in robot.joint_names]
        for e, n in zip(self._joints, robot.joint_names):
            self.rec.log(e, self.rr.SeriesLines(names=f"{phase} {n} [deg]"), static=True)
        self.rec.log(
            f"errors/{phase}",
            self.rr.SeriesPoints(names=f"{phase} [mm]", markers="circle"),
            static=True,
        )

    def entity(self, space: str, name: str) -> str:
        """This phase's entity ``name`` in ``space`` (``world`` or ``px``)."""
        return f"{space}/{self.phase}/{name}"

    def step(self, index: int) -> int:
        """The touch timeline's step of this phase's touch ``index``."""
        return self.offset + int(index)

    # -- static -----------------------------------------------------------------------------------
    def screen(self, frame, ref_px, ref_m) -> None:
        rr, rec = self.rr, self.rec
        self._frame = frame
        log_screen(rr, rec, frame.origin, frame.u, frame.v, frame.resolution_px)
        if len(ref_m):
            labels = [f"ref {i + 1}" for i in range(len(ref_m))]
            rec.log(
                "world/reference",
                rr.Points3D(ref_m, radii=0.004, colors=[255, 200, 0], labels=labels),
                static=True,
            )
            rec.log(
                "px/reference",
                rr.Points2D(ref_px, radii=8, colors=[255, 200, 0], labels=labels),
                static=True,
            )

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
        a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
        tris = np.r_[np.c_[a.ravel(), b.ravel(), c.ravel()], np.c_[a.ravel(), c.ravel(), d.ravel()]]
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
            self.entity("px", "targets"),
            rr.Points2D(px, radii=4, colors=[230, 50, 50], labels=labels, show_labels=False),
            static=True,
        )
        rec.log(
            self.entity("world", "targets"),
            rr.Points3D(frame.to_sim(px), radii=0.0015, colors=[230, 50, 50]),
            static=True,
        )

    # -- per touch --------------------------------------------------------------------------------
    def touch(self, record: dict, frame) -> None:
        self._frame = frame
        self._buf.append(record)
        if len(self._buf) >= self.batch:
            self.flush()

    def flush(self) -> None:
        if not self._buf:
            return
        rr, rec, frame = self.rr, self.rec, self._frame
        recs, self._buf = self._buf, []
        idx = np.array([r["index"] for r in recs])
        steps = self.offset + idx
        self.recording.next_touch = max(self.recording.next_touch, int(steps.max()) + 1)
        target = np.array([r["target_px"] for r in recs], float)
        touch = np.array(
            [r["c_r"] if r["c_r"] is not None else [np.nan, np.nan] for r in recs], float
        )
        for i, t, c in zip(idx, target, touch):
            self._seen[int(i)] = (t, c)
        hit = np.all(np.isfinite(touch), axis=1)
        if np.any(hit):
            self._send_hits(steps[hit], target[hit], touch[hit], frame)
        if np.any(~hit):
            time = [rr.TimeColumn(TIMELINE, sequence=steps[~hit])]
            rec.send_columns(
                self.entity("px", "miss"),
                indexes=time,
                columns=rr.Points2D.columns(positions=target[~hit]),
            )
            rec.send_columns(
                self.entity("world", "miss"),
                indexes=time,
                columns=rr.Points3D.columns(positions=frame.to_sim(target[~hit])),
            )
        self._send_joints(recs)

    def _send_hits(self, steps, target, touch, frame) -> None:
        rr, rec = self.rr, self.rec
        time = [rr.TimeColumn(TIMELINE, sequence=steps)]
        t3, p3 = frame.to_sim(target), frame.to_sim(touch)
        err = np.linalg.norm(p3 - t3, axis=1) * 1e3
        col = error_colors(err)
        rec.send_columns(
            f"errors/{self.phase}", indexes=time, columns=rr.Scalars.columns(scalars=err)
        )
        for space, tgt, hit, points, arrows in (
            ("px", target, touch, rr.Points2D, rr.Arrows2D),
            ("world", t3, p3, rr.Points3D, rr.Arrows3D),
        ):
            rec.send_columns(
                self.entity(space, "touch"),
                indexes=time,
                columns=points.columns(positions=hit, colors=col),
            )
            rec.send_columns(
                self.entity(space, "error"),
                indexes=time,
                columns=arrows.columns(origins=tgt, vectors=hit - tgt, colors=col),
            )

    def _send_joints(self, recs) -> None:
        rr, rec = self.rr, self.rec
        rows = [
            r for r in recs if r.get("j_r") and all(x is not None for x in r["j_r"]) and r["j_s"]
        ]
        if not rows:
            return
        time = [rr.TimeColumn(TIMELINE, sequence=[self.step(r["index"]) for r in rows])]
        q = np.array([r["j_r"] for r in rows], float)
        diff = np.degrees(np.array([r["j_s"] for r in rows], float) - q)
        for j, e in enumerate(self._joints):
            rec.send_columns(e, indexes=time, columns=rr.Scalars.columns(scalars=diff[:, j]))
        pos, quat = body_poses(self.model, self.data, self.robot.qpos_adr, q)
        send_arm_poses(rr, rec, self.model, time, pos, quat)

    def _summary(self) -> None:
        """Every touch of the phase at once (static), whatever the time cursor."""
        if not self._seen or self._frame is None:
            return
        rr, rec, frame = self.rr, self.rec, self._frame
        target, touch = (np.array([v[k] for v in self._seen.values()], float) for k in (0, 1))
        hit = np.all(np.isfinite(touch), axis=1)
        t3, p3 = frame.to_sim(target), frame.to_sim(np.where(hit[:, None], touch, target))
        err = np.linalg.norm(p3 - t3, axis=1)[hit] * 1e3
        col = error_colors(err)
        labels = [f"{e:.1f} mm" for e in err]
        for space, tgt, got, points, arrows, radius in (
            ("px", target, touch, rr.Points2D, rr.Arrows2D, 3.0),
            ("world", t3, p3, rr.Points3D, rr.Arrows3D, 1e-3),
        ):
            if np.any(hit):
                rec.log(
                    self.entity(space, "all/touches"),
                    points(got[hit], radii=radius, colors=col, labels=labels, show_labels=False),
                    static=True,
                )
                rec.log(
                    self.entity(space, "all/errors"),
                    arrows(origins=tgt[hit], vectors=got[hit] - tgt[hit], colors=col),
                    static=True,
                )
            if np.any(~hit):
                rec.log(
                    self.entity(space, "all/misses"),
                    points(tgt[~hit], radii=3 * radius, colors=[255, 0, 255]),
                    static=True,
                )

    def close(self) -> None:
        """End the phase: send what is buffered and the summaries (the recording stays open
        for the next phase)."""
        self.flush()
        self._summary()
