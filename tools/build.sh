#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Build every package of the workspace into install/ with colcon.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
export AMENT_PREFIX_PATH="$here/.venv" CMAKE_PREFIX_PATH="$here/.venv"
export PATH="$here/.venv/bin:$PATH"
mkdir -p log
if ! colcon --log-base log build --symlink-install --event-handlers console_direct- \
    --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$here/.venv/bin/python" \
    > log/build.out 2>&1; then
  cat log/build.out
  echo "build: colcon build failed (full log in log/latest_build)" >&2
  exit 1
fi
grep -E '^(Summary|Finished)' log/build.out || true
touch install/.fcev-built
