"""A run's backend as one value: :class:`BackendSpec`, its run-file form and its checks."""

import pytest

from jaxcal.backends.open import BackendSpec, check_spec
from jaxcal.errors import InvalidValueError


def test_the_run_file_form_is_the_one_run_folders_always_had():
    """A resume reads the backend of run folders written before the spec was a class: the dict
    is unchanged (``config``: the motor config; ``session`` and ``protocol`` only when set)."""
    assert BackendSpec().to_dict() == {
        "backend": "twin",
        "profile": None,
        "seed": None,
        "port": None,
        "touch": None,
        "config": None,
    }
    assert BackendSpec("twin", seed=3, session=2).to_dict()["session"] == 2
    full = BackendSpec("dynamixel", port="/dev/ttyUSB0", motor_config="m.json", touch="/dev/x")
    full = BackendSpec(**{**full.__dict__, "protocol": 2.0})
    assert full.to_dict()["config"] == "m.json" and full.to_dict()["protocol"] == 2.0
    for spec in (BackendSpec(), BackendSpec("twin", profile="p.toml", seed=1, session=2), full):
        assert BackendSpec.from_dict(spec.to_dict()) == spec


def test_a_path_profile_is_kept_as_its_string(tmp_path):
    assert BackendSpec("twin", profile=tmp_path / "p.toml").profile == str(tmp_path / "p.toml")


def test_bad_specs_name_the_problem_and_the_choices():
    assert BackendSpec.of("dynamixel") == BackendSpec("dynamixel")
    with pytest.raises(InvalidValueError, match="BackendSpec or one of twin, dynamixel"):
        BackendSpec.of(3)
    with pytest.raises(InvalidValueError, match=r"unknown keys \['baud'\]; valid: backend"):
        BackendSpec.from_dict({"backend": "dynamixel", "baud": 1_000_000})
    with pytest.raises(InvalidValueError, match="valid choices.*twin"):
        check_spec(BackendSpec("gazebo"))
    with pytest.raises(InvalidValueError, match="--port .*; --touch"):
        check_spec(BackendSpec("dynamixel"))
    with pytest.raises(InvalidValueError, match="only the twin backend has sessions"):
        check_spec(BackendSpec("dynamixel", session=2))
