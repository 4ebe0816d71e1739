"""What ``jaxcal COMMAND --help`` tells a user besides the options: what the command does, and
examples to start from (tests/cli check that every example parses)."""

from __future__ import annotations

#: the text under the usage line of ``jaxcal --help``
OVERVIEW = """\
Calibrate a robot arm against a touchscreen: the arm touches points, the screen says where the
finger really landed, and jaxcal learns what target to give the arm's IK so that it lands where
you want. Start on the digital twin (no hardware needed), then run the same commands on your arm.

A first calibration, on NICO's digital twin:
  jaxcal calibrate --backend twin --out runs/first
  jaxcal train --model m3 --data runs/first --out m3.eqx
  jaxcal refine --data runs/first --out runs/first/refined"""

#: per command: (what it does, examples)
COMMANDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "convert": (
        "Convert a URDF to MJCF. Fixed frames (an end effector, a fingertip) become sites, so "
        "the touching point survives MuJoCo's merging of fixed bodies.",
        ("jaxcal convert my_arm.urdf -o my_arm.xml",),
    ),
    "lint": (
        "Check a URDF or MJCF for what breaks MuJoCo or a calibration: missing meshes, massless "
        "moving links, joints without limits, a tip frame that would be merged away.",
        ("jaxcal lint my_arm.urdf", "jaxcal lint my_arm.xml --strict"),
    ),
    "robots": (
        "List the robot descriptions that come with jaxcal; give one to --robot by name.",
        ("jaxcal robots",),
    ),
    "robot init": (
        "Write a robot description for your own arm from its MJCF or URDF: the joints along the "
        "chain to the tip's body, their limits, the tip, a screen placed where the arm reaches "
        "it, priors from the link lengths and a servo table to fill in. It runs on the twin as "
        "written; the Dynamixel backend refuses it until the servo table is filled in.",
        ("jaxcal robot init my_arm.xml --tip wrist_link:0,0,0.08 --out my_arm",),
    ),
    "twin profile": (
        "Write a random, plausible twin profile: an arm with joint offsets, link errors, servo "
        "play and a screen placement drawn at the given severity. Give it to --profile.",
        ("jaxcal twin profile --seed 3 --severity 2 -o arm3.toml",),
    ),
    "twin serve": (
        "Serve the twin as hardware: a virtual Dynamixel bus on a pseudo-terminal and touch "
        "events on a FIFO, so that code written for the real arm runs against the twin.",
        ("jaxcal twin serve --robot wx250s --time move",),
    ),
    "calibrate": (
        "Run the calibration procedure into a run folder: locate the screen (three reference "
        "touches), measure its heights, then touch the targets. Every touch is journalled: an "
        "interrupted run continues with --resume and loses nothing.",
        (
            "jaxcal calibrate --backend twin --out runs/twin",
            "jaxcal calibrate --backend twin --robot wx250s --strategy spread --budget 40 "
            "--out runs/wx",
            "jaxcal calibrate --backend dynamixel --port /dev/ttyUSB0 "
            "--touch /dev/input/event5 --out runs/nico",
        ),
    ),
    "train": (
        "Train a model on recorded touches: M1 (located screen and height grid), M2 (a small "
        "MLP), M3 (a larger MLP) or M4 (the refined arm plus a learned residual). The model file "
        "maps a pixel to the target to give the simulator's IK (jaxcal.load_predictor).",
        ("jaxcal train --model m3 --data runs/twin --out m3.eqx",),
    ),
    "relocate": (
        "Move a trained model to a screen that was moved, from a few touches of the new session "
        "(by default the three that span the largest triangle; --count K for K spread ones), as "
        "a rigid move, a similarity or an affine map with a prior on its stretch.",
        (
            "jaxcal relocate --model m3.eqx --data runs/moved --out m3_moved.eqx",
            "jaxcal relocate --model m3.eqx --data runs/moved --out m3_moved.eqx "
            "--transform affine --count 18",
        ),
    ),
    "refine": (
        "Identify the arm and the screen from the touches through the differentiable kinematics: "
        "joint offsets, links, the fingertip, the screen's pose and pitch, with uncertainties. "
        "Writes the refined MJCF, a report and a Rerun recording.",
        ("jaxcal refine --data runs/twin --out runs/twin/refined",),
    ),
}


def epilog(command: str) -> str:
    """The examples of ``command`` as the end of its --help."""
    _, examples = COMMANDS[command]
    return "examples:\n" + "\n".join(f"  {e}" for e in examples)
