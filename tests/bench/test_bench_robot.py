"""``--robot`` on every benchmark: the ones that run an arm's twin take any description; the
ones that measure the real NICO recordings take ``nico-right`` only and refuse another arm with
a message that names both and the benchmarks that would take it."""

import importlib

import pytest

from jaxcal.bench.__main__ import BENCHMARKS
from jaxcal.bench._common import TWIN_BENCHMARKS

REAL_DATA = sorted(set(BENCHMARKS) - set(TWIN_BENCHMARKS))
pytestmark = pytest.mark.filterwarnings("ignore::jaxcal.robot.assembly.MissingMeshWarning")


@pytest.mark.parametrize("name", sorted(BENCHMARKS))
def test_every_benchmark_takes_robot(name, capsys):
    main = importlib.import_module(BENCHMARKS[name]).main
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "--robot NAME|PATH" in capsys.readouterr().out, name


@pytest.mark.parametrize("name", REAL_DATA)
def test_the_real_data_benchmarks_refuse_another_arm(name, capsys):
    assert REAL_DATA == [
        "predictor",
        "refine",
        "relocate",
        "training",
        "twin_fidelity",
        "twin_move",
    ]
    main = importlib.import_module(BENCHMARKS[name]).main
    with pytest.raises(SystemExit) as exc:
        main(["--robot", "wx250s"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "real recordings of NICO's right arm (nico-right), not 'wx250s'" in err, err
    assert all(b in err for b in TWIN_BENCHMARKS), err


def test_a_robot_that_does_not_exist_is_named(capsys):
    main = importlib.import_module(BENCHMARKS["training"]).main
    with pytest.raises(SystemExit) as exc:
        main(["--robot", "wx251"])
    assert exc.value.code == 2
    assert "no robot 'wx251'" in capsys.readouterr().err
