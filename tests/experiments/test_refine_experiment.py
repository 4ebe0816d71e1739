"""``python -m jaxcal.experiments.refine`` end to end on a generated twin (small sizes): spread
touches, refinement, closed-loop evaluation through the refined model, results.json."""

import json

import pytest

from jaxcal.cli import main as cli
from jaxcal.errors import InvalidValueError
from jaxcal.experiments.refine import AIMS, check_aim, main


@pytest.mark.slow
def test_refine_experiment_on_a_generated_twin(tmp_path, capsys):
    profile = tmp_path / "p.toml"
    assert cli(["twin", "profile", "--seed", "3", "--severity", "1", "-o", str(profile)]) == 0
    out = tmp_path / "run"
    rc = main(
        [
            "--profile",
            str(profile),
            "--seed",
            "2",
            "--touches",
            "14",
            "--eval-random",
            "8",
            "--eval-edge",
            "0",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "refined" in printed and "results in" in printed
    r = json.loads((out / "results.json").read_text())
    assert r["model"] == "refine" and r["n_train"] == 14 and r["n_eval"] == 8
    assert r["reference_points"] == 3
    assert r["aim"] == "targets"  # the default: the nominal IK at the refined model's targets
    ref = r["refinement"]
    assert ref["converged"] and ref["forward_mm"] < 0.6 * ref["forward_mm_before"]
    # closed loop through the refined model: well under the centimetres of the nominal model
    assert r["mean_mm"] < 8.0, r["mean_mm"]
    hidden = r["hidden_profile"]
    assert len(hidden["joint_offset_error_deg"]) == 6 and hidden["screen_centre_error_mm"] >= 0
    for name in ("refined.json", "params.json", "report.json", "refined.xml"):
        assert (out / "refinement" / name).is_file(), name
    # one recording: the collection, the refinement (cost, parameters, residuals before and
    # after) and the evaluation, the refinement's series in the blueprint
    from jaxcal.recording.read import read_recording

    got = read_recording(out / "recording.rrd")
    assert got["id"].startswith("refine-")
    found = got["entities"]
    assert not list(out.rglob("*/*.rrd"))
    for e in (
        "/errors/collection",
        "/errors/evaluation",
        "/refinement/cost",
        "/px/refinement/after/residual",
    ):
        assert e in found, (e, sorted(found))
    for kind in ("nominal", "refined"):  # the arm's meshes (its shapes) posed by both models
        root = f"/world/refinement/arm/{kind}/"
        assert any(e.startswith(root) and e.endswith("/mesh") for e in found), kind
        assert any(e.startswith(root) and "Transform3D:translation" in c for e, c in found.items())
    assert len(found["/refinement/cost"]["Scalars:scalars"]) > 1
    assert ("TimeSeries", "/refinement/cost") in got["views"], got["views"]


def test_an_aim_the_refinement_cannot_serve_is_refused_with_the_choices(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--aim", "sideways", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert "--aim" in err and all(a in err for a in AIMS)
    assert not (tmp_path / "r").exists()
    with pytest.raises(InvalidValueError, match="valid choices are targets, mjcf"):
        check_aim("sideways")
    (tmp_path / "refinement").mkdir()  # a refinement whose fit no MJCF can hold
    with pytest.raises(InvalidValueError, match="no refined.xml.*aim 'targets'"):
        check_aim("mjcf", tmp_path / "refinement")
    check_aim("targets", tmp_path / "refinement")
