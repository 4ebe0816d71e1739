"""A run folder's session: its settings written (a new run) or read back (a resume), and the
backend, journal and recording opened around the work of a collection and closed after it. The
collection functions (:func:`jaxcal.calib.run.calibrate`, ``evaluate``, ``collect_spread``,
:func:`jaxcal.refine.active.collect_active`) are built on it."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import jax

from jaxcal._version import __version__
from jaxcal.backends.open import check_spec, open_backend
from jaxcal.calib.journal import Journal, JournaledIO, check_same_meta
from jaxcal.calib.procedure import Calibration, CalibrationConfig
from jaxcal.calib.recording import Recording, recording_id
from jaxcal.data.dataset import file_sha256
from jaxcal.data.runfolder import RunFolder
from jaxcal.errors import InvalidValueError, require_float64
from jaxcal.robot import load_nico
from jaxcal.robot.constants import NICO_ARM_XML


def _meta(opts: dict, screen, extra: dict) -> dict:
    size = getattr(screen, "size_mm", None)
    res = list(screen.resolution_px)
    return {
        "robot": "NICO right arm (jaxcal mjcf/nico/nico_right_arm.xml)",
        "mjcf_sha256": file_sha256(NICO_ARM_XML),
        "resolution_px": res,
        "pixel_pitch_mm": None if not size else [size[0] / res[0], size[1] / res[1]],
        "backend": opts["backend"],
        "software_version": __version__,
        "twin_profile_id": None,
        "float64": bool(jax.config.jax_enable_x64),  # IK and models; a resume must match
        **extra,
    }


def prepare_run(
    out: Path,
    resume: bool,
    backend: str,
    config: CalibrationConfig | None,
    opts: dict,
    task: dict | None = None,
) -> tuple[dict, CalibrationConfig, dict]:
    """The run folder's settings ``(backend options, procedure config, task)``: read back
    (``resume``) or written (a new run). For the collection functions (:func:`calibrate`,
    :func:`evaluate`, :func:`collect_spread`, ``jaxcal.refine.active.collect_active``)."""
    require_float64("a calibration run (the procedure's IK and target maps)")  # before any file
    folder = RunFolder(out)
    run_file, journal_path = folder.run_file, folder.journal
    if resume:
        if not run_file.exists():
            raise InvalidValueError(f"--resume: {out} holds no run (no run.json)")
        saved = json.loads(run_file.read_text())
        config = CalibrationConfig.from_dict(saved["procedure"])
        return saved["backend"], config, saved.get("task") or {}
    check_spec({"backend": backend, **opts})  # before the run folder is made
    if journal_path.exists() and journal_path.stat().st_size:
        raise InvalidValueError(
            f"{out} already holds a run; continue it with --resume or give another --out"
        )
    config = config or CalibrationConfig()
    if backend == "dynamixel" and config.reference == "auto":
        config = CalibrationConfig.from_dict({**config.to_dict(), "reference": "teach"})
    opts = {"backend": backend, **opts}
    out.mkdir(parents=True, exist_ok=True)
    saved = {"backend": opts, "procedure": config.to_dict(), "task": task}
    saved["recording_id"] = recording_id((task or {}).get("kind", "run"))
    run_file.write_text(json.dumps(saved, indent=2))
    return opts, config, task or {}


def run_session(
    out: Path,
    opts: dict,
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
    :class:`~jaxcal.calib.recording.Recording`, logged into as ``phase``); work; close all."""
    folder = RunFolder(out)
    journal_path = folder.journal
    backend = (open_with or open_backend)(opts)
    journal = Journal(journal_path)
    try:
        header = journal.of_kind("start")
        meta = _meta(opts, backend.screen, backend.meta)
        if header:
            check_same_meta(journal_path, header[0]["meta"], json.loads(json.dumps(meta)))
        else:
            header = {"kind": "start", "meta": meta, "config": config.to_dict()}
            journal.append(header, durable=True)
        io = JournaledIO(backend.arm, backend.screen, journal, reenact=backend.reenact)
        recorder, own = None, None
        if isinstance(record, Recording):  # one phase of the caller's recording
            recorder = record.phase(phase, load_nico())
        elif record:
            rid = json.loads(folder.run_file.read_text()).get("recording_id")
            own = Recording(folder.recording, rid or recording_id(out.name), (phase,))
            recorder = own.phase(phase, load_nico())
        try:
            cal = Calibration(
                io,
                load_nico(),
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


def backend_options(profile, seed, port, motor_config, touch, session=None) -> dict:
    """The backend options of a run (the spec :func:`jaxcal.backends.open.open_backend` takes,
    less its ``backend``), from the collection functions' keyword arguments."""
    opts = dict(profile=str(profile) if profile else None, seed=seed, port=port, touch=touch)
    opts["config"] = motor_config
    if session is not None:  # the twin's session (its screen moves); none: 1, as before
        opts["session"] = session
    return opts
