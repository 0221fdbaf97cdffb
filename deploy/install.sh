#!/usr/bin/env bash
# Installs the sono services on a robot PC (run as root from the repository after
# `cargo build --release --workspace --features sono-imaging/v4l2`; the V4L2 grabber's bindings
# need libclang at build time, Debian: `apt install libclang-dev`). Creates the sono user and
# group that own the IPC resources.
set -euo pipefail
cd "$(dirname "$0")/.."
id sono >/dev/null 2>&1 || useradd --system --user-group --home-dir /var/lib/sono --shell /usr/sbin/nologin sono
install -d -o sono -g sono -m 0770 /var/lib/sono /var/lib/sono/faults /var/lib/sono/scans
install -d -m 0755 /etc/sono /usr/share/sono/models
for bin in sono-control sono-scorer sono-planner sono-imaging sono-ros2-bridge sonoctl sono-ipc sono-can; do
    if [ -x "target/release/$bin" ]; then install -m 0755 "target/release/$bin" /usr/bin/; fi
done
[ -f /etc/sono/sono.toml ] || install -m 0640 -g sono config/sono-real-arm.toml /etc/sono/sono.toml
# A grabber config with a build that has none would fail at every start of sono-imaging.
if grep -Eq '^[[:space:]]*source[[:space:]]*=[[:space:]]*"v4l2"' /etc/sono/sono.toml \
    && ! /usr/bin/sono-imaging --version 2>/dev/null | grep -q 'sources: v4l2'; then
    echo "warning: /etc/sono/sono.toml asks for [imaging] source = \"v4l2\" but sono-imaging was" >&2
    echo "  built without it: cargo build --release --workspace --features sono-imaging/v4l2" >&2
fi
# An existing file kept from an older version may lack a section this one needs (e.g.
# [control.hand_guide]): the services would refuse to start on it.
if ! /usr/bin/sonoctl config check /etc/sono/sono.toml >/dev/null 2>&1; then
    echo "warning: /etc/sono/sono.toml does not pass this version's check (compare it with" >&2
    echo "  config/sono-real-arm.toml for sections added since it was written):" >&2
    /usr/bin/sonoctl config check /etc/sono/sono.toml >&2 || true
fi
install -m 0644 models/*.onnx models/*.json /usr/share/sono/models/ 2>/dev/null || true
install -m 0644 deploy/systemd/*.service deploy/systemd/*.target /etc/systemd/system/
systemctl daemon-reload
echo "installed; edit /etc/sono/sono.toml (sonoctl config check /etc/sono/sono.toml), then: systemctl enable --now sono.target"
