#!/usr/bin/env bash
# Install jaxcal for development on a fresh Debian/Ubuntu machine (Python >= 3.11): the system
# packages evdev compiles against, then the package (editable) with its dev extra into the
# Python that runs this script's `python3` (or $PYTHON): activate a virtual environment first if
# you want one. Pass --bench to add the benchmark baseline (PyBullet; it may compile for minutes).
set -euo pipefail
cd "$(dirname "$0")/.."

extras="dev"
[[ "${1:-}" == "--bench" ]] && extras="dev,bench"

need=()
command -v gcc >/dev/null 2>&1 || need+=(gcc)
dpkg -s linux-libc-dev >/dev/null 2>&1 || need+=(linux-libc-dev)
python3 -c "import sysconfig, os, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()['include'], 'Python.h')))" \
  || need+=(python3-dev)
if ((${#need[@]})); then
  echo "installing system packages: ${need[*]}"
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq "${need[@]}"
fi

PY=${PYTHON:-python3}
"$PY" -c 'import sys; assert sys.version_info >= (3, 11), "jaxcal needs Python >= 3.11"'
"$PY" -m pip install -q --upgrade pip
"$PY" -m pip install -q -e ".[${extras}]"
"$PY" -c "import jaxcal, mujoco, evdev, dynamixel_sdk, rerun, sys; print('jaxcal', jaxcal.__version__, 'installed for', sys.executable)"
