#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Create the project's virtual environment with the pinned ROS 2 Jazzy wheels and
# Python dependencies, and repair the wheels' build-farm CMake paths inside it.
# Writes nothing outside the repository (pip's cache aside).
set -euo pipefail
venv=${1:-.venv}
python=${PYTHON:-python3.11}
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"

if ! command -v "$python" >/dev/null 2>&1; then
  echo "setup: $python not found; install Python 3.11 (with venv) and a C compiler" >&2
  exit 2
fi
version=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
if [ "$version" != "3.11" ]; then
  echo "setup: $python is Python $version; the ROS 2 Jazzy wheels need Python 3.11" >&2
  exit 2
fi
for tool in cmake cc make; do
  command -v "$tool" >/dev/null 2>&1 || { echo "setup: '$tool' not found (needed to build fcev_msgs)" >&2; exit 2; }
done

rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade 'pip==26.3'
"$venv/bin/python" -m pip install --quiet -r requirements.lock
"$venv/bin/python" tools/repair_ros_wheels.py "$venv"
touch "$venv/.fcev-ready"
echo "setup: $venv ready"
