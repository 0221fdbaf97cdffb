#!/usr/bin/env bash
# Installs the sono services on a robot PC (run as root from the repository after
# `cargo build --release`). Creates the sono user and group that own the IPC resources.
set -euo pipefail
cd "$(dirname "$0")/.."
id sono >/dev/null 2>&1 || useradd --system --user-group --home-dir /var/lib/sono --shell /usr/sbin/nologin sono
install -d -o sono -g sono -m 0770 /var/lib/sono /var/lib/sono/faults /var/lib/sono/scans
install -d -m 0755 /etc/sono /usr/share/sono/models
for bin in sono-control sono-scorer sono-planner sono-imaging sonoctl sono-ipc; do
    if [ -x "target/release/$bin" ]; then install -m 0755 "target/release/$bin" /usr/bin/; fi
done
[ -f /etc/sono/sono.toml ] || install -m 0640 -g sono config/sono-real-arm.toml /etc/sono/sono.toml
install -m 0644 models/*.onnx models/*.json /usr/share/sono/models/ 2>/dev/null || true
install -m 0644 deploy/systemd/*.service deploy/systemd/*.target /etc/systemd/system/
systemctl daemon-reload
echo "installed; edit /etc/sono/sono.toml (sonoctl config check /etc/sono/sono.toml), then: systemctl enable --now sono.target"
