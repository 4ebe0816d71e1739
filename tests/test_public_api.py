"""The public surface imports and is what the README shows."""

import jaxcal


def test_public_names():
    for name in (
        "ForwardKinematics",
        "IKSolver",
        "IKOptions",
        "IKResult",
        "KinematicParams",
        "RobotModel",
        "load_nico",
        "JaxcalError",
        "NameNotFoundError",
        "ShapeError",
        "InvalidValueError",
        "ModelError",
    ):
        assert hasattr(jaxcal, name), name
    assert jaxcal.__version__


def test_error_hierarchy():
    for cls in (
        jaxcal.NameNotFoundError,
        jaxcal.ShapeError,
        jaxcal.InvalidValueError,
        jaxcal.ModelError,
    ):
        assert issubclass(cls, jaxcal.JaxcalError)
    err = jaxcal.NameNotFoundError("joint", "elbow", ["b", "a"])
    assert str(err) == "unknown joint 'elbow'. Available joint names: ['a', 'b']"
    assert isinstance(err, KeyError)


def test_pure_layers_do_not_import_hardware_or_rerun():
    import subprocess
    import sys

    code = (
        "import sys, jaxcal, jaxcal.kinematics, jaxcal.modelio, jaxcal.geometry, jaxcal.data;"
        "bad=[m for m in ('rerun','evdev','dynamixel_sdk') if m in sys.modules];"
        "print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stderr


def test_old_import_paths_are_the_new_objects():
    """Names users may have typed in notebooks keep working: the screen frame and height grid
    moved to jaxcal.geometry, the dataset to jaxcal.data, the scene's screen guess to
    jaxcal.robot.scene."""
    from jaxcal.calib import dataset as old_dataset
    from jaxcal.calib import heights as old_heights
    from jaxcal.calib import screen as old_screen
    from jaxcal.data import dataset
    from jaxcal.geometry import heights, screen
    from jaxcal.robot import scene

    for name in ("ScreenFrame", "locate_screen", "estimate_frame"):
        assert getattr(old_screen, name) is getattr(screen, name)
    assert old_screen.nominal_screen_frame is scene.nominal_screen_frame
    for name in ("HeightGrid", "bilinear"):
        assert getattr(old_heights, name) is getattr(heights, name)
    for name in ("CalibrationDataset", "from_nico", "file_sha256", "COLUMNS"):
        assert getattr(old_dataset, name) is getattr(dataset, name)
