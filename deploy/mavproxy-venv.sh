#!/usr/bin/env bash
# Creates REPO/.venv-mavproxy with MAVProxy in it (idempotent).
#
# MAVProxy lives in a virtual environment of its own because its declared
# dependencies pull in a non-headless OpenCV and VTK (about 1.3 GB installed) that
# must not land in the runtime's venv. As a headless router/ground station
# (--daemon, --master/--out) it needs only pymavlink and pyserial, so by default
# it is installed without its declared dependencies plus those two (about 25 s
# instead of minutes); MAVPROXY_FULL=1 installs everything it declares.
# tests/integration/test_mavproxy.py looks for REPO/.venv-mavproxy/bin/mavproxy.py
# and skips with a reason when it is absent.
#
# Usage: deploy/mavproxy-venv.sh [PYTHON]     (PYTHON defaults to python3)
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$repo/.venv-mavproxy"
python="${1:-python3}"
# lower bounds: MAVProxy 1.8.70 runs on Python 3.11 with pymavlink 2.4.41+
mavproxy_spec="${MAVPROXY_SPEC:-MAVProxy>=1.8.70}"

if [ -x "$venv/bin/mavproxy.py" ] && "$venv/bin/python" -c "import MAVProxy" 2>/dev/null; then
    echo "mavproxy-venv: $venv already has $("$venv/bin/python" -m pip show MAVProxy 2>/dev/null | sed -n 's/^Version: /MAVProxy /p')"
    exit 0
fi

if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
if [ "${MAVPROXY_FULL:-0}" = "1" ]; then
    "$venv/bin/python" -m pip install --quiet "$mavproxy_spec"
else
    "$venv/bin/python" -m pip install --quiet --no-deps "$mavproxy_spec"
    "$venv/bin/python" -m pip install --quiet "pymavlink>=2.4.41" "pyserial>=3.5"
fi
test -x "$venv/bin/mavproxy.py"
echo "mavproxy-venv: installed $("$venv/bin/python" -m pip show MAVProxy | sed -n 's/^Version: /MAVProxy /p') in $venv"
