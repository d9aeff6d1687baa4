#!/usr/bin/env bash
# Install auv-edge on a companion computer (Debian/Raspberry Pi OS/Ubuntu, arm64 or x86-64),
# as root, from a checkout of the repository:
#
#   sudo deploy/install.sh             # install, or upgrade an installed one
#   sudo deploy/install.sh --uninstall # remove it all but the recordings and the config
#
# Creates the auv-edge user, /opt/auv-edge/.venv, /etc/auv-edge/auv-edge.toml (the vehicle
# reference deploy/vehicle.toml, if there is no config yet: an existing one is never
# overwritten, so an upgrade keeps the operator's), /var/lib/auv-edge (recordings),
# /var/cache/auv-edge (the Numba cache), the systemd unit and the udev rules. An install or
# upgrade then warms the Numba cache with the config's own stereo settings (a few frames of
# the simulated rig), so the first boot does not compile for 25 s while the vehicle waits.
#
#   deploy/install.sh --prefix DIR [--uninstall]
#                     # only the files, under DIR (DIR/etc/auv-edge/..., DIR/var/lib/auv-edge/...,
#                     # the unit's paths rewritten under DIR): no user, venv, cache warm-up or
#                     # systemctl; for packaging and for checking what gets installed
set -euo pipefail
SRC="$(cd "$(dirname "$0")/.." && pwd)"
PREFIX=""
UNINSTALL=0
usage() { echo "usage: install.sh [--prefix DIR] [--uninstall]" >&2; exit 2; }
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) [ -n "${2:-}" ] || { echo "install.sh: --prefix needs a folder" >&2; exit 2; }
              PREFIX="$(mkdir -p "$2" && cd "$2" && pwd)"; shift 2 ;;
    --uninstall) UNINSTALL=1; shift ;;
    *) usage ;;
  esac
done
ETC="$PREFIX/etc/auv-edge"
LIB="$PREFIX/var/lib/auv-edge"
CACHE="$PREFIX/var/cache/auv-edge"
OPT="$PREFIX/opt/auv-edge"
CONFIG="$ETC/auv-edge.toml"
UNIT="$PREFIX/etc/systemd/system/auv-edge.service"
RULES="$PREFIX/etc/udev/rules.d/99-auv-edge.rules"
BIN="$OPT/.venv/bin/auv-edge"

if [ "$UNINSTALL" = 1 ]; then
  # the recordings (LIB) and the config (ETC) are the operator's: kept
  if [ -z "$PREFIX" ]; then
    systemctl disable --now auv-edge 2>/dev/null || true
  fi
  rm -f "$UNIT" "$RULES"
  rm -rf "$OPT" "$CACHE"
  if [ -z "$PREFIX" ]; then
    systemctl daemon-reload || true
    udevadm control --reload || true
    # the user goes; its files under /var/lib/auv-edge keep their numeric owner
    id auv-edge >/dev/null 2>&1 && userdel auv-edge || true
  fi
  echo "removed auv-edge; kept $ETC (config) and $LIB (recordings)"
  exit 0
fi

if [ -z "$PREFIX" ]; then
  id auv-edge >/dev/null 2>&1 || useradd --system --home /var/lib/auv-edge --shell /usr/sbin/nologin --groups video,dialout auv-edge
  install -d -o auv-edge -g auv-edge "$LIB" "$LIB/recordings" "$CACHE" "$CACHE/numba"
  install -d "$OPT"
  [ -x "$OPT/.venv/bin/python" ] || python3 -m venv "$OPT/.venv"
  "$OPT/.venv/bin/pip" install -q --upgrade pip
  # an upgrade replaces the package in the same venv; extras: sd_notify for Type=notify
  "$OPT/.venv/bin/pip" install -q --upgrade "$SRC[systemd]"
  install -m 644 "$SRC/README.md" "$OPT/README.md"
else
  install -d "$LIB" "$LIB/recordings" "$CACHE/numba"
fi
install -d "$ETC" "$(dirname "$UNIT")" "$(dirname "$RULES")"
# the vehicle's reference (opencv cameras, a serial projector, a MAVLink endpoint), not the
# simulated defaults of deploy/auv-edge.toml; an existing config is the operator's: kept
if [ -f "$CONFIG" ]; then
  echo "keeping the existing $CONFIG"
else
  install -m 644 "$SRC/deploy/vehicle.toml" "$CONFIG"
  echo "installed $CONFIG from deploy/vehicle.toml"
fi
# the unit's absolute paths, under PREFIX when there is one (a no-op without)
sed -e "s#/opt/auv-edge#$OPT#g" -e "s#/etc/auv-edge#$ETC#g" \
    -e "s#/var/lib/auv-edge#$LIB#g" -e "s#/var/cache/auv-edge#$CACHE#g" \
    "$SRC/deploy/auv-edge.service" > "$UNIT.tmp"
chmod 644 "$UNIT.tmp" && mv "$UNIT.tmp" "$UNIT"
install -m 644 "$SRC/deploy/99-auv-edge.rules" "$RULES"
[ -n "$PREFIX" ] && exit 0

# warnings (an uncalibrated camera, a device not set yet) are printed, they do not stop here
"$BIN" config check --vehicle "$CONFIG"
# Numba compiles per kernel signature: a few frames of the simulated rig at the config's
# size and stereo settings (no devices, link, calibration or recording) compile exactly what
# the vehicle runs, as the service's user into the service's cache
echo "warming the Numba cache in $CACHE/numba (about 30 s the first time)"
runuser -u auv-edge -- env NUMBA_CACHE_DIR="$CACHE/numba" HOME="$LIB" "$BIN" run \
  --config "$CONFIG" --source sim --frames 2 --no-record --quiet \
  --set projector.port='""' --set mavlink.url='""' --set calibration.file='""' \
  --set camera.sim.realtime=false >/dev/null \
  || echo "warning: the warm-up run failed; the first start will compile instead" >&2
udevadm control --reload || true
systemctl daemon-reload
if systemctl is-active --quiet auv-edge; then
  echo "upgraded; restarting auv-edge" && systemctl restart auv-edge
else
  echo "edit $CONFIG (the camera and projector device names, [mavlink] url, calibration.file),"
  echo "check it with: $BIN doctor --config $CONFIG"
  echo "then: systemctl enable --now auv-edge"
fi
