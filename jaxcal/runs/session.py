"""A run folder's session: its settings written (a new run) or read back (a resume), and the
backend, journal and recording opened around the work of a collection and closed after it. The
collection functions (:func:`jaxcal.runs.collect.calibrate`, ``evaluate``, ``collect_spread``,
:func:`jaxcal.runs.active.collect_active`) are built on it."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import jax

from jaxcal._version import __version__
from jaxcal.backends.open import BackendSpec, check_spec, open_backend
from jaxcal.calib.journal import Journal, JournaledIO, check_same_meta
from jaxcal.calib.procedure import Calibration, CalibrationConfig
from jaxcal.data.dataset import file_sha256
from jaxcal.errors import InvalidValueError, require_float64
from jaxcal.recording.run_recording import Recording, recording_id
from jaxcal.robot import RobotDescription, load_robot
from jaxcal.robot.description import robot_ref
from jaxcal.runs.folder import RunFolder


def spec_robot(spec: BackendSpec) -> RobotDescription:
    """The robot a run's backend spec names (none: ``nico-right``)."""
    return load_robot(spec.robot)


def _meta(spec: BackendSpec, screen, extra: dict) -> dict:
    robot = spec_robot(spec)
    size = getattr(screen, "size_mm", None)
    res = list(screen.resolution_px)
    return {
        "robot": f"{robot.summary or robot.name} ({robot.model_path.name})",
        "mjcf_sha256": file_sha256(robot.model_path),
        # the robot's description: its name and the hash of its files (a resume must match)
        "robot_name": robot.name,
        "robot_sha256": robot.sha256,
        "robot_ref": robot_ref(robot),
        "resolution_px": res,
        "pixel_pitch_mm": None if not size else [size[0] / res[0], size[1] / res[1]],
        "backend": spec.backend,
        "software_version": __version__,
        "twin_profile_id": None,
        "float64": bool(jax.config.jax_enable_x64),  # IK and models; a resume must match
        **extra,
    }


def prepare_run(
    out: Path,
    resume: bool,
    backend: BackendSpec | str,
    config: CalibrationConfig | None,
    task: dict | None = None,
) -> tuple[BackendSpec, CalibrationConfig, dict]:
    """The run folder's settings ``(backend spec, procedure config, task)``: read back
    (``resume``: ``backend`` and ``config`` are the saved ones) or written (a new run). For the
    collection functions (``calibrate``, ``evaluate``, ``collect_spread``, ``collect_active``)."""
    require_float64("a calibration run (the procedure's IK and target maps)")  # before any file
    folder = RunFolder(out)
    run_file, journal_path = folder.run_file, folder.journal
    if resume:
        if not run_file.exists():
            raise InvalidValueError(f"--resume: {out} holds no run (no run.json)")
        saved = json.loads(run_file.read_text())
        config = CalibrationConfig.from_dict(saved["procedure"])
        return BackendSpec.from_dict(saved["backend"]), config, saved.get("task") or {}
    spec = BackendSpec.of(backend)
    check_spec(spec)  # before the run folder is made
    if journal_path.exists() and journal_path.stat().st_size:
        raise InvalidValueError(
            f"{out} already holds a run; continue it with --resume or give another --out"
        )
    config = config or CalibrationConfig()
    if spec.backend == "dynamixel" and config.reference == "auto":
        config = CalibrationConfig.from_dict({**config.to_dict(), "reference": "teach"})
    out.mkdir(parents=True, exist_ok=True)
    saved = {"backend": spec.to_dict(), "procedure": config.to_dict(), "task": task}
    saved["recording_id"] = recording_id((task or {}).get("kind", "run"))
    run_file.write_text(json.dumps(saved, indent=2))
    return spec, config, task or {}


def run_session(
    out: Path,
    spec: BackendSpec,
    config: CalibrationConfig,
    record,
    progress,
    confirm,
    work: Callable[[Calibration], object],
    aim_robot=None,
    open_with=None,
    phase: str = "collection",
):
    """Open the backend, the journal and the recording (``record``: True, False, or a run's
    :class:`~jaxcal.recording.run_recording.Recording`, logged into as ``phase``); work; close
    all."""
    folder = RunFolder(out)
    journal_path = folder.journal
    backend = (open_with or open_backend)(spec)
    journal = Journal(journal_path)
    try:
        header = journal.of_kind("start")
        meta = _meta(spec, backend.screen, backend.meta)
        if header:
            check_same_meta(journal_path, header[0]["meta"], json.loads(json.dumps(meta)))
        else:
            header = {"kind": "start", "meta": meta, "config": config.to_dict()}
            journal.append(header, durable=True)
        io = JournaledIO(backend.arm, backend.screen, journal, reenact=backend.reenact)
        robot = spec_robot(spec).model()
        recorder, own = None, None
        if isinstance(record, Recording):  # one phase of the caller's recording
            recorder = record.phase(phase, robot)
        elif record:
            rid = json.loads(folder.run_file.read_text()).get("recording_id")
            own = Recording(folder.recording, rid or recording_id(out.name), (phase,))
            recorder = own.phase(phase, robot)
        try:
            cal = Calibration(
                io,
                robot,
                config,
                meta,
                screen_guess=backend.screen_guess,
                confirm=confirm or (lambda msg: input(msg + " [Enter] ")),
                recorder=recorder,
                progress=progress,
                aim_robot=aim_robot,
            )
            return work(cal)
        finally:
            if recorder:
                recorder.close()
            if own:
                own.close()
    finally:
        journal.close()
        backend.close()
