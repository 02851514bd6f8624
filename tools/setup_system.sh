#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# System packages the tests need beyond the venv: Debian's chromium, for the headless
# browser check of the HTML report (src/fcev_analysis/test/test_report_browser.py).
#
# Idempotent and cheap when nothing is missing:
# - /usr/bin/chromium present: nothing to do;
# - missing and not root: say so and exit 0 (the browser test then skips, naming this);
# - missing and root: `apt-get update` once (stamp .cache/apt-updated, refreshed when
#   older than a day or when the install fails on a stale list), then
#   `apt-get install -y chromium` (and a font).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
browser=/usr/bin/chromium
stamp=.cache/apt-updated

if [ -x "$browser" ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "setup: $browser missing and not root: the browser test of the report will skip" \
       "(install Debian's chromium: sudo apt-get install chromium)" >&2
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "setup: $browser missing and no apt-get: the browser test of the report will skip" >&2
  exit 0
fi

export DEBIAN_FRONTEND=noninteractive
update() {
  mkdir -p "$(dirname "$stamp")"
  apt-get update -q
  touch "$stamp"
}
if [ -z "$(find "$stamp" -mmin -1440 2>/dev/null)" ]; then
  update
fi
# fonts-dejavu-core: the text of the report and of its figures renders on a bare system too.
install() { apt-get install -y -q --no-install-recommends chromium fonts-dejavu-core; }
if ! install; then
  echo "setup: apt-get install chromium failed; refreshing the package lists once" >&2
  update
  install
fi
test -x "$browser" || { echo "setup: chromium installed but $browser is missing" >&2; exit 2; }
echo "setup: $("$browser" --version 2>/dev/null || echo chromium) ready"
