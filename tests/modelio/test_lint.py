"""The model linter: one crafted model per finding code, and our own models come out clean."""

import mujoco
import pytest
from support import urdf_fixtures as fx

from jaxcal.errors import InvalidValueError, ModelError
from jaxcal.modelio import Finding, convert_urdf, lint_model
from jaxcal.robot import load_robot
from jaxcal.robot.model import names_of

NICO_ARM_XML = load_robot("nico-right").model_path

#: A two-hinge MJCF arm; {tip} goes into the last body.
ARM = """<body name="upper"><joint name="shoulder" range="{lo} 1.2"/><geom size="0.02"/>
  <body name="lower" pos="0 0 0.2"><joint name="elbow" range="0 2.5"/><geom size="0.02"/>{tip}
  </body></body>"""


def mjcf(
    body: str = ARM,
    compiler: str = '<compiler angle="radian"/>',
    asset: str = "",
    lo: str = "-1.2",
    tip: str = '<site name="fingertip"/>',
) -> str:
    return (
        f"<mujoco>{compiler}<asset>{asset}</asset><worldbody>"
        f"{body.format(lo=lo, tip=tip)}</worldbody></mujoco>"
    )


def codes(findings: list[Finding]) -> set[tuple[str, str, str]]:
    return {(f.severity, f.code, f.element) for f in findings}


NO_LIMIT_URDF = fx.robot(
    "nolimit",
    fx.link("base"),
    fx.link("arm"),
    fx.link("wheel"),
    fx.joint("free_arm", "revolute", "base", "arm", limit=None),
    fx.joint("spin", "continuous", "arm", "wheel", limit=None),
)

# (file name, text, a finding that must be there)
CASES = {
    "fused-frame": ("r.urdf", fx.two_link_tool(), ("warning", "fused-frame", "tool0")),
    "tiny-mass-urdf": ("r.urdf", fx.tiny_mass_arm(), ("error", "tiny-mass", "finger")),
    "tiny-mass-urdf-no-inertial": ("r.urdf", fx.tiny_mass_arm(), ("error", "tiny-mass", "ghost")),
    "tiny-inertia-urdf": ("r.urdf", fx.tiny_mass_arm(), ("error", "tiny-inertia", "finger")),
    "unresolved-mesh-urdf": (
        "r.urdf",
        fx.missing_mesh_arm(),
        ("warning", "unresolved-mesh", "arm"),
    ),
    "no-limits-urdf": ("r.urdf", NO_LIMIT_URDF, ("warning", "no-limits", "free_arm")),
    "continuous-urdf": ("r.urdf", NO_LIMIT_URDF, ("info", "no-limits", "spin")),
    "duplicate-link": ("r.urdf", fx.duplicate_names(), ("error", "duplicate-name", "arm")),
    "duplicate-joint": ("r.urdf", fx.duplicate_names(), ("error", "duplicate-name", "j")),
    "missing-ee-frame": ("m.xml", mjcf(tip=""), ("warning", "missing-ee-frame", "lower")),
    "angle-units-default-degrees": (
        "m.xml",
        mjcf(compiler=""),
        ("error", "angle-units", "compiler"),
    ),
    "angle-units-explicit-degrees": (
        "m.xml",
        mjcf(compiler='<compiler angle="degree"/>'),
        ("warning", "angle-units", "compiler"),
    ),
    "angle-units-degrees-as-radians": (
        "m.xml",
        mjcf(lo="-90"),
        ("warning", "angle-units", "compiler"),
    ),
    "no-limits-mjcf": (
        "m.xml",
        mjcf(body=ARM.replace(' range="0 2.5"', "")),
        ("warning", "no-limits", "elbow"),
    ),
    "duplicate-mjcf": (
        "m.xml",
        mjcf(tip='<site name="s"/><site name="s"/>'),
        ("error", "duplicate-name", "s"),
    ),
    "compile-error": (
        "m.xml",
        mjcf(tip='<site name="s"/><site name="s"/>'),
        ("error", "compile-error", ""),
    ),
    "unresolved-mesh-mjcf": (
        "m.xml",
        mjcf(asset='<mesh name="hand" file="hand.stl"/>'),
        ("error", "unresolved-mesh", "hand"),
    ),
    "tiny-mass-mjcf-refused": (
        "m.xml",
        mjcf(tip='<body name="f"><joint name="fj"/></body>'),
        ("error", "tiny-mass", "f"),
    ),
    "tiny-mass-mjcf": (
        "m.xml",
        mjcf(
            tip='<body name="f"><joint name="fj" range="0 1"/>'
            '<inertial pos="0 0 0" mass="1e-8" '
            'diaginertia="1e-12 1e-12 1e-12"/></body>'
        ),
        ("warning", "tiny-mass", "f"),
    ),
    "tiny-inertia-mjcf": (
        "m.xml",
        mjcf(
            tip='<body name="f"><joint name="fj" range="0 1"/>'
            '<inertial pos="0 0 0" mass="1e-8" '
            'diaginertia="1e-12 1e-12 1e-12"/></body>'
        ),
        ("warning", "tiny-inertia", "f"),
    ),
}


@pytest.mark.parametrize("case", CASES)
def test_each_code_on_a_crafted_model(case, tmp_path):
    name, text, expected = CASES[case]
    findings = lint_model(fx.write(tmp_path, name, text))
    assert expected in codes(findings), findings
    finding = next(f for f in findings if (f.severity, f.code, f.element) == expected)
    assert finding.element in finding.message or not finding.element


@pytest.mark.parametrize(
    "name, text",
    [
        ("clean.xml", mjcf()),
        ("clean.urdf", fx.prismatic_arm()),
        (
            "kept.urdf",
            fx.two_link_tool().replace(
                "<link", '<mujoco><compiler fusestatic="false"/></mujoco><link', 1
            ),
        ),
    ],
)
def test_clean_models_have_no_findings(name, text, tmp_path):
    assert lint_model(fx.write(tmp_path, name, text)) == []


def test_raw_mujoco_import_fuses_the_nico_endeffector_and_lint_says_so():
    path = fx.shared_urdf("nico_upper_rh6d_r.urdf")
    raw = mujoco.MjModel.from_xml_path(str(path))  # MuJoCo's own URDF import (fusestatic)
    assert "endeffector" not in names_of(raw, "body")
    findings = lint_model(path)
    assert ("warning", "fused-frame", "endeffector") in codes(findings)
    assert not [f for f in findings if f.severity == "error"]


def test_nico_rh6d_finger_inertia_is_an_error():
    findings = lint_model(fx.shared_urdf("nico_upper_rh6d.urdf"))
    assert ("error", "tiny-inertia", "gripper") in codes(findings)


def test_our_nico_mjcf_has_no_errors():
    findings = lint_model(NICO_ARM_XML)
    assert not [f for f in findings if f.severity == "error"], findings


@pytest.mark.parametrize("name", fx.NICO_URDFS)
def test_converted_nico_lints_without_errors_or_frame_warnings(name, tmp_path):
    out = tmp_path / "nico.xml"
    convert_urdf(fx.shared_urdf(name), out)
    findings = lint_model(out)
    assert not [f for f in findings if f.severity == "error"], findings
    assert not [
        f
        for f in findings
        if f.code in ("missing-ee-frame", "tiny-mass", "tiny-inertia", "angle-units")
    ], findings


def test_unknown_extension_names_the_valid_ones(tmp_path):
    with pytest.raises(InvalidValueError, match=r"\.urdf.*\.xml"):
        lint_model(fx.write(tmp_path, "robot.sdf", "<sdf/>"))


def test_missing_file_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        lint_model(tmp_path / "robot.urdf")


def test_malformed_xml_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="well-formed"):
        lint_model(fx.write(tmp_path, "robot.xml", "<mujoco><worldbody></mujoco>"))
