#!/usr/bin/env bash
# Install auv-edge on a companion computer (Debian/Raspberry Pi OS/Ubuntu), as root:
#   sudo deploy/install.sh            # from a checkout of the repository
# Creates the auv-edge user, /opt/auv-edge/.venv, /etc/auv-edge/auv-edge.toml (the reference,
# if none yet), /var/lib/auv-edge (recordings), the systemd unit and the udev rules.
set -euo pipefail
SRC="$(cd "$(dirname "$0")/.." && pwd)"
id auv-edge >/dev/null 2>&1 || useradd --system --home /var/lib/auv-edge --groups video,dialout auv-edge
install -d -o auv-edge -g auv-edge /var/lib/auv-edge /var/lib/auv-edge/recordings /var/cache/auv-edge
install -d /opt/auv-edge /etc/auv-edge
python3 -m venv /opt/auv-edge/.venv
/opt/auv-edge/.venv/bin/pip install -q --upgrade pip
/opt/auv-edge/.venv/bin/pip install -q "$SRC"
[ -f /etc/auv-edge/auv-edge.toml ] || install -m 644 "$SRC/deploy/auv-edge.toml" /etc/auv-edge/auv-edge.toml
/opt/auv-edge/.venv/bin/auv-edge config check /etc/auv-edge/auv-edge.toml
install -m 644 "$SRC/deploy/auv-edge.service" /etc/systemd/system/auv-edge.service
install -m 644 "$SRC/deploy/99-auv-edge.rules" /etc/udev/rules.d/99-auv-edge.rules
udevadm control --reload || true
systemctl daemon-reload
echo "edit /etc/auv-edge/auv-edge.toml (camera.source = \"opencv\", [mavlink] url, [projector] port),"
echo "then: systemctl enable --now auv-edge"
