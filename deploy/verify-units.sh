#!/usr/bin/env bash
# `systemd-analyze verify` on the shipped units, with ExecStart pointed at this build's binaries
# (verify insists that the executables exist).
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for unit in deploy/systemd/*.service deploy/systemd/*.target; do
    sed "s|/usr/bin/|$PWD/target/release/|g" "$unit" > "$tmp/$(basename "$unit")"
done
systemd-analyze verify "$tmp"/*.service "$tmp"/*.target
echo "systemd units verified"
