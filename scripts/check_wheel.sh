#!/usr/bin/env bash
# The package as a user installs it: build an sdist, and the wheel from that sdist (python -m
# build), install the wheel into a fresh virtual environment outside the checkout, and from an
# empty folder use what a user reaches first: import jaxcal, load_nico(), the twin, a shipped
# predictor, `jaxcal --version`, a short `jaxcal calibrate --backend twin`, the main job's
# --help. Nothing from the checkout is on the path there; ../shared is not either, unless
# JAXCAL_SHARED names it (NICO's meshes then; without them the arm loads with stand-in shapes).
# Usage: bash scripts/check_wheel.sh [WORKDIR]   (default: a new temporary folder)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="${1:-$(mktemp -d)}"
mkdir -p "$work"
start=$(date +%s)

python3 -m pip install -q build  # the dev extra has it; a bare python3 may not
python3 -m build -q --outdir "$work/dist" "$repo"
ls "$work/dist"
wheel=$(ls "$work"/dist/jaxcal-*.whl)
sdist=$(ls "$work"/dist/jaxcal-*.tar.gz)
# the sdist carries the folders the wheel ships
listing=$(tar -tzf "$sdist")
for f in mjcf/nico/nico-right.toml models/nico_twin_m3.eqx; do
  grep -q "/$f\$" <<<"$listing" || { echo "check_wheel: the sdist lacks $f" >&2; exit 1; }
done
built=$(date +%s)

rm -rf "$work/venv"
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install -q "$wheel"
installed=$(date +%s)

mkdir -p "$work/user"
cd "$work/user"
export PATH="$work/venv/bin:$PATH"
unset PYTHONPATH
python - "$repo" <<'PY'
import sys, warnings
from pathlib import Path

import numpy as np

import jaxcal

repo = Path(sys.argv[1]).resolve()
where = Path(jaxcal.__file__).resolve()
assert repo not in where.parents, f"jaxcal imported from the checkout: {where}"
print("jaxcal", jaxcal.__version__, "from", where.parent)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # NICO's meshes are in ../shared, not in the wheel
    nico = jaxcal.load_nico()
print("load_nico:", nico.joint_names)
from jaxcal.backends.twin import make_twin

arm, screen = make_twin()
arm.move_to(arm.read_joints(), duration=0.5)
print("twin: joints", np.round(arm.read_joints(), 3))
path = jaxcal.shipped_model("nico_twin_m3")
predict = jaxcal.load_predictor(path)
target = np.asarray(predict(np.array([[960.0, 540.0]])))
assert target.shape == (1, 3) and np.all(np.isfinite(target)), target
print("load_predictor:", path.name, "->", np.round(target, 4))
print("robots:", jaxcal.robot_names())
PY
jaxcal --version
jaxcal calibrate --backend twin --out run --strategy spread --budget 6
test -s run/run.json
python -m jaxcal.experiments.m3 --help > /dev/null
echo "check_wheel: ok (build $((built - start)) s, install $((installed - built)) s, use $(($(date +%s) - installed)) s) in $work"
