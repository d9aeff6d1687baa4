#!/usr/bin/env bash
# Install auv-edge on a companion computer (Debian/Raspberry Pi OS/Ubuntu), as root:
#   sudo deploy/install.sh            # from a checkout of the repository
# Creates the auv-edge user, /opt/auv-edge/.venv, /etc/auv-edge/auv-edge.toml (the vehicle
# reference deploy/vehicle.toml, if there is no config yet: an existing one is never
# overwritten), /var/lib/auv-edge (recordings), the systemd unit and the udev rules.
#
#   deploy/install.sh --prefix DIR    # only the files, under DIR (DIR/etc/auv-edge/...,
#                                     # DIR/var/lib/auv-edge/...): no user, venv or systemctl;
#                                     # for packaging and for checking what gets installed
set -euo pipefail
SRC="$(cd "$(dirname "$0")/.." && pwd)"
PREFIX=""
case "${1:-}" in
  --prefix) [ -n "${2:-}" ] || { echo "install.sh: --prefix needs a folder" >&2; exit 2; }
            PREFIX="$(mkdir -p "$2" && cd "$2" && pwd)" ;;
  "") ;;
  *) echo "usage: install.sh [--prefix DIR]" >&2; exit 2 ;;
esac
ETC="$PREFIX/etc/auv-edge"
LIB="$PREFIX/var/lib/auv-edge"
CONFIG="$ETC/auv-edge.toml"

if [ -z "$PREFIX" ]; then
  id auv-edge >/dev/null 2>&1 || useradd --system --home /var/lib/auv-edge --groups video,dialout auv-edge
  install -d -o auv-edge -g auv-edge "$LIB" "$LIB/recordings" /var/cache/auv-edge
  install -d /opt/auv-edge
  python3 -m venv /opt/auv-edge/.venv
  /opt/auv-edge/.venv/bin/pip install -q --upgrade pip
  /opt/auv-edge/.venv/bin/pip install -q "$SRC"
else
  install -d "$LIB" "$LIB/recordings"
fi
install -d "$ETC" "$PREFIX/etc/systemd/system" "$PREFIX/etc/udev/rules.d"
# the vehicle's reference (opencv cameras, a serial projector, a MAVLink endpoint), not the
# simulated defaults of deploy/auv-edge.toml; an existing config is the operator's: kept
if [ -f "$CONFIG" ]; then
  echo "keeping the existing $CONFIG"
else
  install -m 644 "$SRC/deploy/vehicle.toml" "$CONFIG"
  echo "installed $CONFIG from deploy/vehicle.toml"
fi
install -m 644 "$SRC/deploy/auv-edge.service" "$PREFIX/etc/systemd/system/auv-edge.service"
install -m 644 "$SRC/deploy/99-auv-edge.rules" "$PREFIX/etc/udev/rules.d/99-auv-edge.rules"
[ -n "$PREFIX" ] && exit 0

# warnings (an uncalibrated camera, a device not set yet) are printed, they do not stop here
/opt/auv-edge/.venv/bin/auv-edge config check --vehicle "$CONFIG"
udevadm control --reload || true
systemctl daemon-reload
echo "edit $CONFIG (the camera and projector device names, [mavlink] url, calibration.file),"
echo "then: systemctl enable --now auv-edge"
