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
        "import sys, jaxcal, jaxcal.kinematics, jaxcal.modelio;"
        "bad=[m for m in ('rerun','evdev','dynamixel_sdk') if m in sys.modules];"
        "print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stderr
