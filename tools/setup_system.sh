#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# System packages the tests need beyond the venv:
# - Debian's chromium, for the headless browser check of the HTML report
#   (src/fcev_analysis/test/test_report_browser.py), and a font;
# - wireguard-go, wireguard-tools and nftables, for the secured two-host link
#   (test/test_secure_link.py: a userspace WireGuard tunnel per network namespace, wg,
#   and the sites' firewall).
#
# Idempotent and cheap when nothing is missing:
# - every program present: nothing to do;
# - some missing and not root: say which and exit 0 (the tests that need them skip,
#   naming the reason);
# - missing and root: `apt-get update` once (stamp .cache/apt-updated, refreshed when
#   older than a day or when the install fails on a stale list), then
#   `apt-get install -y --no-install-recommends` of the missing packages.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
stamp=.cache/apt-updated

# program -> the packages that provide it (and what it needs besides)
declare -A wanted=(
  [/usr/bin/chromium]='chromium fonts-dejavu-core'
  [/usr/bin/wireguard-go]='wireguard-go'
  [/usr/bin/wg]='wireguard-tools'
  [/usr/sbin/nft]='nftables'
)
missing=()
packages=()
for program in "${!wanted[@]}"; do
  if [ ! -x "$program" ]; then
    missing+=("$program")
    # shellcheck disable=SC2206
    packages+=(${wanted[$program]})
  fi
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "setup: ${missing[*]} missing and not root: the tests needing them will skip" \
       "(sudo apt-get install --no-install-recommends ${packages[*]})" >&2
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "setup: ${missing[*]} missing and no apt-get: the tests needing them will skip" >&2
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
install() { apt-get install -y -q --no-install-recommends "${packages[@]}"; }
if ! install; then
  echo "setup: apt-get install ${packages[*]} failed; refreshing the package lists once" >&2
  update
  install
fi
for program in "${missing[@]}"; do
  test -x "$program" || { echo "setup: installed but $program is missing" >&2; exit 2; }
done
echo "setup: ${packages[*]} ready"
