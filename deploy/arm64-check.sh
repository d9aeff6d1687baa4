#!/usr/bin/env bash
# auv-edge on the vehicle's own computer (aarch64: a Raspberry Pi 4/5, a Jetson), checked on
# an x86-64 machine under emulation (Debian's qemu-user-static). As root, from a checkout
# whose .venv exists (`make setup`):
#
#   sudo deploy/arm64-check.sh [--work DIR] [--cpu pi4|pi5] [--steps "replay tests image"]
#                              [--tests "PATH ..."] [--frames N] [--no-image]
#
#   1. tools: qemu-user-static, binfmt-support, mmdebstrap, proot, podman (apt-get); the
#      qemu-aarch64 binfmt handler registered (binfmt_misc mounted if it is not), or else
#      every step in the root file system runs under `proot -q qemu-aarch64-static`
#      The emulated CPU is a Raspberry Pi 4's (Cortex-A72: fp asimd crc32) or with --cpu pi5 a
#      Pi 5's (Cortex-A76: + atomics, dotprod, fp16, ...), and the rootfs's /proc/cpuinfo is
#      that CPU's: qemu-user 7.2 shows the host's x86 one, whose parsing crashes onnxruntime's
#      import (SIGSEGV in its cpuinfo) and would leave LLVM (Numba) guessing a generic CPU
#   2. DIR/rootfs: Debian bookworm arm64 (mmdebstrap --variant=minbase, python3, venv, pip)
#   3. the wheel built here (`pip wheel --no-deps .`: pure Python), installed in the
#      rootfs's /opt/auv-edge/.venv as the README says (every dependency a PyPI wheel for
#      aarch64), pinned to the versions of this checkout's .venv so that only the CPU differs
#   4. recordings of the simulated rig made here on x86-64 (the defaults, and
#      stereo.cost=census), replayed inside the emulated system (`auv-edge replay --json`);
#      each frame's disparity compared with the x86-64 one: bit for bit, max abs difference,
#      pixels that differ
#   5. the unit tests named (default: tests/unit/stereo tests/unit/log tests/unit/mavlink,
#      one pytest per folder side by side),
#      from a copy of tests/ (no edge/ beside them: the installed wheel is what is tested),
#      ../shared/data/stereo copied in for the tests that read it; JUnit XML in DIR
#   6. (unless --no-image) the BlueOS extension image (deploy/blueos/Dockerfile) built for
#      arm64 with podman from an mmdebstrap arm64 base (no registry needed), its
#      architecture and labels read back and compared with the Dockerfile's as
#      tests/unit/test_deploy.py parses them, and `auv-edge --version` / `config check` run in
#      the image's file system
#
# DIR (default /var/tmp/auv-edge-arm64) keeps the rootfs (its pip and Numba caches), the
# x86-64 recordings (remove DIR/rec to record again) and the base image tarball; a second
# run reuses them. The summary goes to stdout and DIR/summary-STEPS.txt. Exit status 1 if a
# test failed, a replay was not as stated (the contract: above compare()) or the labels
# differ. Emulated speed says nothing about the vehicle's: this checks correctness only. The
# first run takes tens of minutes (Numba compiling under emulation), so it is not part of CI.
set -euo pipefail

# the rootfs's mounts (proc, dev, the CPU's cpuinfo) in a mount namespace of this run's own:
# they go when it ends, however it ends, and two runs do not unmount each other's
if [ -z "${ARM64_CHECK_NS:-}" ] && [ "$(id -u)" = 0 ] && command -v unshare >/dev/null; then
  ARM64_CHECK_NS=1 exec unshare --mount --propagation private bash "$0" "$@"
fi
REPO="$(cd "$(dirname "$0")/.." && pwd)"
WORK=/var/tmp/auv-edge-arm64
TESTS="tests/unit/stereo tests/unit/log tests/unit/mavlink"
FRAMES=6
CPU=pi4
STEPS="replay tests image"
usage() { echo "usage: arm64-check.sh [--work DIR] [--cpu pi4|pi5] [--steps \"replay tests image\"] [--tests \"PATH ...\"] [--frames N] [--no-image]" >&2; exit 2; }
while [ $# -gt 0 ]; do
  case "$1" in
    --work) [ -n "${2:-}" ] || usage; WORK="$2"; shift 2 ;;
    --tests) [ -n "${2:-}" ] || usage; TESTS="$2"; shift 2 ;;
    --frames) [ -n "${2:-}" ] || usage; FRAMES="$2"; shift 2 ;;
    --no-image) STEPS="${STEPS/image/}"; shift ;;
    --steps) [ -n "${2:-}" ] || usage; STEPS="$2"; shift 2 ;;
    --cpu) case "${2:-}" in pi4|pi5) CPU="$2" ;; *) usage ;; esac; shift 2 ;;
    *) usage ;;
  esac
done
[ "$(id -u)" = 0 ] || { echo "arm64-check.sh: run as root (mmdebstrap, chroot, podman)" >&2; exit 2; }
HOSTPY="$REPO/.venv/bin/python"
[ -x "$HOSTPY" ] || { echo "arm64-check.sh: no $HOSTPY: run 'make setup' first" >&2; exit 2; }
mkdir -p "$WORK"
WORK="$(cd "$WORK" && pwd)"
ROOT="$WORK/rootfs"
SUMMARY="$WORK/summary-$(echo $STEPS | tr -s ' ' -).txt"  # one per set of steps run
: > "$SUMMARY"
FAILED=0
say() { echo "$*" | tee -a "$SUMMARY"; }
step() { echo "== $*" >&2; }

# --- 1. tools ----------------------------------------------------------------------------
step "tools"
need=()
for t in qemu-aarch64-static:qemu-user-static update-binfmts:binfmt-support \
         mmdebstrap:mmdebstrap proot:proot podman:podman; do
  command -v "${t%%:*}" >/dev/null || need+=("${t#*:}")
done
if [ ${#need[@]} -gt 0 ]; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
fi
# binfmt: the kernel runs aarch64 ELF files through qemu itself (flag F: the interpreter is
# opened at registration, so it works inside a chroot and a container build too)
if [ ! -e /proc/sys/fs/binfmt_misc/register ]; then
  mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc 2>/dev/null || true
fi
[ -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ] || update-binfmts --enable qemu-aarch64 2>/dev/null || true
if grep -qs '^enabled' /proc/sys/fs/binfmt_misc/qemu-aarch64; then
  RUNNER=chroot
else
  RUNNER=proot  # no binfmt_misc here: qemu as proot's loader (no container image then)
fi
say "host: $(uname -m), $(nproc) CPUs; $(qemu-aarch64-static --version | head -n1); runner: $RUNNER"

# the vehicle's CPU, for qemu (QEMU_CPU) and as the rootfs's /proc/cpuinfo (one entry per
# host CPU, so Numba's and onnxruntime's thread counts are the host's)
if [ "$CPU" = pi4 ]; then
  QCPU=cortex-a72 PART=0xd08 VARIANT=0x0 REV=3 FEATURES="fp asimd evtstrm crc32 cpuid"
  MODEL="Raspberry Pi 4 Model B (emulated)"
else
  QCPU=cortex-a76 PART=0xd0b VARIANT=0x4 REV=1
  FEATURES="fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc dcpop asimddp"
  MODEL="Raspberry Pi 5 Model B (emulated)"
fi
CPUINFO="$WORK/cpuinfo-$CPU"
: > "$CPUINFO"
for i in $(seq 0 $(($(nproc) - 1))); do
  printf 'processor\t: %s\nBogoMIPS\t: 108.00\nFeatures\t: %s\nCPU implementer\t: 0x41\nCPU architecture: 8\nCPU variant\t: %s\nCPU part\t: %s\nCPU revision\t: %s\n\n' \
    "$i" "$FEATURES" "$VARIANT" "$PART" "$REV" >> "$CPUINFO"
done
printf 'Model\t\t: %s\n' "$MODEL" >> "$CPUINFO"
say "emulated CPU: $MODEL, qemu -cpu $QCPU, features: $FEATURES"

# in the rootfs, as root, with the host's network (pip reaches PyPI) and the host's CPU count
MOUNTED=()
mount_rootfs() {
  [ "$RUNNER" = chroot ] || return 0
  local m
  for m in proc sys dev dev/pts; do
    if ! mountpoint -q "$ROOT/$m"; then
      case "$m" in
        proc) mount -t proc proc "$ROOT/proc" ;;
        sys) mount -t sysfs sysfs "$ROOT/sys" ;;
        dev) mount --bind /dev "$ROOT/dev" ;;
        dev/pts) mount -t devpts -o newinstance,ptmxmode=0666 devpts "$ROOT/dev/pts" ;;
      esac
      MOUNTED=("$ROOT/$m" "${MOUNTED[@]}")
    fi
  done
  mount --bind "$CPUINFO" "$ROOT/proc/cpuinfo"
  MOUNTED=("$ROOT/proc/cpuinfo" "${MOUNTED[@]}")
  mountpoint -q "$ROOT/tmp" || { mount -t tmpfs tmpfs "$ROOT/tmp"; MOUNTED=("$ROOT/tmp" "${MOUNTED[@]}"); }
}
umount_rootfs() {
  local m
  for m in "${MOUNTED[@]}"; do umount -l "$m" 2>/dev/null || true; done
  MOUNTED=()
}
trap umount_rootfs EXIT
in_root() {  # in_root CMD...: run CMD (a shell line) inside the arm64 system
  local env=(HOME=/root PATH=/opt/auv-edge/.venv/bin:/usr/local/bin:/usr/bin:/bin LANG=C.UTF-8
             NUMBA_CACHE_DIR=/var/cache/auv-edge/numba PIP_DISABLE_PIP_VERSION_CHECK=1
             PIP_CACHE_DIR=/var/cache/pip PIP_CERT=/opt/check/host-ca.crt QEMU_CPU=$QCPU)
  if [ "$RUNNER" = chroot ]; then
    chroot "$ROOT" /usr/bin/env -i "${env[@]}" /bin/sh -c "$*"
  else
    proot -q qemu-aarch64-static -r "$ROOT" -0 -b /proc -b "$CPUINFO:/proc/cpuinfo" -b /sys -b /dev -b /dev/pts \
      -w / /usr/bin/env -i "${env[@]}" /bin/sh -c "$*"
  fi
}

# --- 2. the root file system --------------------------------------------------------------
step "rootfs"
if [ ! -x "$ROOT/usr/bin/python3" ]; then
  rm -rf "$ROOT"
  mmdebstrap --arch=arm64 --variant=minbase --include=python3,python3-venv,python3-pip,ca-certificates \
    bookworm "$ROOT" http://deb.debian.org/debian
fi
cp /etc/resolv.conf "$ROOT/etc/resolv.conf"
# pip in the rootfs trusts what the host's trusts (a host behind a TLS-inspecting proxy)
HOSTCA="${PIP_CERT:-/etc/ssl/certs/ca-certificates.crt}"
mkdir -p "$ROOT/opt/check"
cp "$HOSTCA" "$ROOT/opt/check/host-ca.crt"
mount_rootfs
say "rootfs: $(in_root 'uname -m; . /etc/os-release; echo $PRETTY_NAME; python3 --version' | paste -sd' ')"

# --- 3. the wheel, installed as the README says --------------------------------------------
step "wheel"
rm -rf "$WORK/dist" && mkdir -p "$WORK/dist"
(cd "$REPO" && "$HOSTPY" -m pip wheel -q --no-deps --no-build-isolation -w "$WORK/dist" . 2>/dev/null \
  || "$HOSTPY" -m pip wheel -q --no-deps -w "$WORK/dist" .)
WHEEL="$(basename "$(ls "$WORK"/dist/auv_edge-*.whl)")"
case "$WHEEL" in *-py3-none-any.whl) ;; *) echo "arm64-check.sh: $WHEEL is not pure Python" >&2; exit 1 ;; esac
# the versions this checkout's x86-64 venv runs, so a difference is the CPU's, not a release's
"$HOSTPY" - "$WORK/pins.txt" <<'EOF'
import sys
from importlib.metadata import PackageNotFoundError, distribution, distributions, requires

from packaging.requirements import Requirement

names = {"pytest", "pytest-timeout"}  # pyproject.toml's pytest options need both
todo = [r for r in requires("auv-edge") or [] if "extra ==" not in r]
seen: set[str] = set()

while todo:
    req = Requirement(todo.pop())
    if req.marker is not None and not req.marker.evaluate({"extra": ""}):
        continue
    key = req.name.lower().replace("_", "-")
    if key in seen:
        continue
    seen.add(key)
    try:
        dist = distribution(req.name)
    except PackageNotFoundError:
        continue
    names.add(dist.metadata["Name"])
    todo += [r for r in dist.requires or [] if "extra ==" not in r]
pins = {d.metadata["Name"]: d.version for d in distributions() if d.metadata["Name"] in names}
with open(sys.argv[1], "w") as f:
    f.writelines(f"{n}=={v}\n" for n, v in sorted(pins.items(), key=lambda kv: kv[0].lower()))
EOF
mkdir -p "$ROOT/opt/check" "$ROOT/var/cache/pip"
cp "$WORK/dist/$WHEEL" "$WORK/pins.txt" "$ROOT/opt/check/"
# the wheel's content (names and CRCs: not its build time) and the pins, to reinstall only on a
# change (a replay of another run may be using the installed package)
stamp="$("$HOSTPY" -c 'import hashlib, sys, zipfile
z = zipfile.ZipFile(sys.argv[1])
h = hashlib.sha256(open(sys.argv[2], "rb").read())
h.update(repr(sorted((i.filename, i.CRC) for i in z.infolist() if not i.filename.endswith("/RECORD"))).encode())
print(h.hexdigest())' "$WORK/dist/$WHEEL" "$WORK/pins.txt")"
if [ "$(cat "$ROOT/opt/check/installed.stamp" 2>/dev/null)" != "$stamp" ]; then
  in_root "test -x /opt/auv-edge/.venv/bin/python || python3 -m venv /opt/auv-edge/.venv
    /opt/auv-edge/.venv/bin/pip install -q --upgrade pip
    /opt/auv-edge/.venv/bin/pip install -q --only-binary=:all: -c /opt/check/pins.txt \
      --force-reinstall --no-deps /opt/check/$WHEEL
    /opt/auv-edge/.venv/bin/pip install -q --only-binary=:all: -c /opt/check/pins.txt /opt/check/$WHEEL pytest pytest-timeout"
  echo "$stamp" > "$ROOT/opt/check/installed.stamp"
fi
say "installed in the rootfs: $WHEEL with $(in_root "pip list --format=freeze 2>/dev/null" \
  | grep -iE '^(numpy|numba|llvmlite|onnxruntime|opencv-python-headless|pymavlink|mcap)==' | paste -sd' ')"
say "$(in_root 'auv-edge --version') (aarch64); Numba/LLVM target here: $(in_root 'python -c "
import llvmlite.binding as ll, numba
on = sorted(k for k, v in ll.get_host_cpu_features().items() if v)
print(ll.get_host_cpu_name(), \"(\" + \" \".join(on) + \"),\", numba.config.NUMBA_NUM_THREADS, \"threads\")"')"

# --- 4. x86-64 recordings replayed on aarch64 ------------------------------------------------
if [[ " $STEPS " == *" replay "* ]]; then
step "replay"
# The stated contract across CPUs. census: bit for bit (integer costs, the same Numba float
# steps, the U-Net's mask equal unless a logit sits within ~3e-6 of its threshold). The
# defaults (fused): ONNX Runtime's features differ in the last bits between CPUs (its kernels
# are not the same code), the cost's quantisation to 1/127.5 steps leaves ~1e-5 of the cells
# one step apart, and where one of them is a pixel's winner or its neighbour the disparity
# moves: at most 0.1 % of a frame's pixels may differ, by at most 1 px where both are valid.
compare() {  # compare X86.mcap ARM.mcap exact|tolerance: per-frame disparity
  "$HOSTPY" - "$1" "$2" "$3" <<'EOF'
import sys

import numpy as np

from edge.log.reader import open_recording
from edge.log.schemas import DISPARITY

a, b = (list(open_recording(p).frames({DISPARITY})) for p in sys.argv[1:3])
exact = sys.argv[3] == "exact"
same = 0
worst = 0.0
npx = 0
within = True
for fa, fb in zip(a, b, strict=True):
    da, db = fa.disparity, fb.disparity
    bits = da.view(np.uint32) != db.view(np.uint32)
    if not bits.any():
        same += 1
        continue
    n = int(bits.sum())
    npx += n
    both = np.isfinite(da) & np.isfinite(db)
    d = float(np.abs(da[both] - db[both]).max()) if both.any() else 0.0
    worst = max(worst, d)
    one = int((np.isfinite(da) != np.isfinite(db)).sum())
    within = within and n <= 0.001 * da.size and d <= 1.0
    print(f"  frame {fa.seq}: {n} of {da.size} px differ (max {d:g} px), "
          f"{one} valid on one side only")
ok = same == len(a) if exact else within
print(f"{same} of {len(a)} frames bit for bit; max abs difference {worst:g} px; {npx} px differ "
      f"in all: {'as stated' if ok else 'NOT as stated'} ({'bit for bit' if exact else 'tolerance'})")
sys.exit(0 if ok else 3)
EOF
}
mkdir -p "$WORK/rec" "$ROOT/opt/check/rec"
for variant in census default; do
  set -- --frames "$FRAMES" --set camera.sim.clip="$FRAMES" --quiet --json
  [ "$variant" = census ] && set -- "$@" --set stereo.cost=census
  x86="$WORK/rec/x86-$variant.mcap"
  rm -f "$WORK/rec/x86-$variant-replay.mcap" "$ROOT/opt/check/rec/"*"-$variant"*
  # recorded once (remove DIR/rec to record again), then replayed here first: what a replay
  # on the machine that recorded it gives
  [ -s "$x86" ] || (cd "$WORK/rec" && "$REPO/.venv/bin/auv-edge" run "$@" -o "$x86" > "$WORK/rec/x86-$variant.json")
  "$REPO/.venv/bin/auv-edge" replay "$x86" -o "$WORK/rec/x86-$variant-replay.mcap" --quiet --json \
    > "$WORK/rec/x86-$variant-replay.json"
  cp "$x86" "$ROOT/opt/check/rec/"
  set +e
  in_root "auv-edge replay /opt/check/rec/x86-$variant.mcap -o /opt/check/rec/arm64-$variant.mcap \
    --quiet --json" > "$WORK/rec/arm64-$variant-replay.json" 2> "$WORK/rec/arm64-$variant-replay.err"
  rc=$?
  set -e
  cp "$ROOT/opt/check/rec/arm64-$variant.mcap" "$WORK/rec/" 2>/dev/null || true
  counts() { "$HOSTPY" -c 'import json,sys; print(json.load(open(sys.argv[1]))["replay_counts"])' "$1" 2>/dev/null || echo "(none)"; }
  plan="$("$HOSTPY" -c 'import sys; from edge.log.reader import open_recording
s = open_recording(sys.argv[1]).config["stereo"]
print(", ".join(f"{k} {s[k]}" for k in ("cost", "penalties", "threads", "strips")))' "$x86")"
  say "replay ($variant, $FRAMES frames; recorded $plan):" \
      "x86-64 $(counts "$WORK/rec/x86-$variant-replay.json"); aarch64 (exit $rc) $(counts "$WORK/rec/arm64-$variant-replay.json")"
  set +e
  compare "$x86" "$WORK/rec/arm64-$variant.mcap" "$([ "$variant" = census ] && echo exact || echo tolerance)" \
    2>&1 | sed 's/^/  /' | tee -a "$SUMMARY"
  [ "${PIPESTATUS[0]}" = 0 ] || FAILED=1
  set -e
done
# why the default path's disparity can be equal: ONNX Runtime's float outputs on the first
# recorded frame (the CNN's features, the U-Net's logits) on both machines, and what is left
# of their difference after the cost's uint8 quantisation and the mask's threshold
cat > "$ROOT/opt/check/ort_dump.py" <<'EOF'
import sys

import numpy as np

from edge.core.config import Config
from edge.infer import FeatureExtractor, SessionConfig, load_model
from edge.infer.segment import Segmenter
from edge.log.reader import open_recording
from edge.log.schemas import LEFT_IMAGE, RIGHT_IMAGE

st = Config().stereo
fr = next(iter(open_recording(sys.argv[1]).frames({LEFT_IMAGE, RIGHT_IMAGE})))
gl, gr = (np.ascontiguousarray(a if a.ndim == 2 else a[..., 0]) for a in (fr.left, fr.right))
sc = SessionConfig(threads=st.threads)
fx = FeatureExtractor(load_model(st.model), gl.shape, st.tile_rows, sc)
fl, frr = fx(gl, gr)
seg = Segmenter(load_model(st.seg_model), gl.shape, sc)
mask = seg(gl)
np.savez(sys.argv[2], fl=fl, fr=frr, logits=seg._out, mask=mask, max_disp=st.max_disp)
EOF
"$HOSTPY" "$ROOT/opt/check/ort_dump.py" "$WORK/rec/x86-default.mcap" "$WORK/rec/ort-x86.npz"
in_root "cd /opt/check && python ort_dump.py rec/x86-default.mcap rec/ort-arm64.npz" 2>/dev/null
"$HOSTPY" - "$WORK/rec/ort-x86.npz" "$ROOT/opt/check/rec/ort-arm64.npz" <<'EOF' | sed 's/^/  /' | tee -a "$SUMMARY"
import sys

import numpy as np

a, b = (np.load(p) for p in sys.argv[1:3])
for k, what in (("fl", "CNN features (left)"), ("logits", "U-Net logits"), ("mask", "target mask")):
    x, y = a[k], b[k]
    bits = int((x != y).sum()) if x.dtype == np.uint8 else int((x.view(np.uint32) != y.view(np.uint32)).sum())
    diff = float(np.abs(x.astype(np.float64) - y.astype(np.float64)).max())
    print(f"ONNX Runtime {what}: {bits} of {x.size} values differ, max abs {diff:.3g}")
D = int(a["max_disp"])


def q(fl, fr, y):  # the fused kernel's q = uint8((1 - cos) 127.5 + 0.5) of row y, (W, D)
    L, R = fl[:, y], fr[:, y]
    W = L.shape[1]
    Rp = np.concatenate([np.repeat(R[:, :1], D, 1), R], 1)
    out = np.empty((W, D), np.uint8)
    for k in range(D):
        acc = np.zeros(W, np.float32)
        for c in range(L.shape[0]):
            acc += L[c] * Rp[c, D - k : D - k + W]
        out[:, k] = np.clip((np.float32(1) - acc) * np.float32(127.5) + np.float32(0.5), 0, 255)
    return out


n = tot = 0
for y in range(0, a["fl"].shape[1], 8):
    qa, qb = q(a["fl"], a["fr"], y), q(b["fl"], b["fr"], y)
    n, tot = n + int((qa != qb).sum()), tot + qa.size
print(f"the CNN cost quantised (q, 1/127.5 steps, every 8th row): {n} of {tot} cells differ")
EOF
fi

# --- 5. the unit tests -----------------------------------------------------------------------
if [[ " $STEPS " == *" tests "* ]]; then
step "tests: $TESTS"
rm -rf "$ROOT/opt/check/tests" "$ROOT/opt/check/bench"
mkdir -p "$ROOT/opt/check"
cp -a "$REPO/tests" "$REPO/bench" "$REPO/pyproject.toml" "$ROOT/opt/check/"
find "$ROOT/opt/check" -name __pycache__ -prune -exec rm -rf {} +
rm -rf "$ROOT/opt/check/tests/integration"
if [ -d "$REPO/../shared/data/stereo" ] && [ ! -d "$ROOT/opt/shared/data/stereo" ]; then
  mkdir -p "$ROOT/opt/shared/data" && cp -a "$REPO/../shared/data/stereo" "$ROOT/opt/shared/data/"
fi
# one pytest per folder, side by side (emulated, each is mostly one busy thread); the cwd on
# sys.path (python -m) makes `tests.` importable, and there is no edge/ in it
# Left out: a throughput bound, not a result. 5,000 MAVLink messages/s for 2 s through
# pymavlink's Python framer is more than one emulated core reads (the kernel drops the rest,
# 27 % were framed in one run, the photo's ACK late in another); the same flood at 500/s runs
# below instead, with the test's own assertions. --timeout: pyproject.toml's 900 s per test is
# for a native machine; emulated, Numba's first compile alone can take longer.
SLOW="tests/unit/mavlink/test_vehicle_link_loop.py::test_step_keeps_up_with_a_flood_and_counts_drops"
pids=()
for t in $TESTS; do
  name="$(echo "$t" | tr / _)"
  in_root "cd /opt/check && python -m pytest $t -v -p no:cacheprovider -rs --deselect $SLOW \
    --timeout=3600 --junitxml=/opt/check/junit-$name.xml" > "$WORK/pytest-$name.log" 2>&1 &
  pids+=($!)
done
i=0
for t in $TESTS; do
  name="$(echo "$t" | tr / _)"
  set +e
  wait "${pids[$i]}"
  rc=$?
  set -e
  i=$((i + 1))
  cp "$ROOT/opt/check/junit-$name.xml" "$WORK/" 2>/dev/null || true
  [ $rc = 0 ] || FAILED=1
  say "tests $t: exit $rc: $(grep -E '^=+ .*(passed|failed|error).* =+$' "$WORK/pytest-$name.log" | tail -n1 | tr -d '=')"
  grep -E '^(SKIPPED|FAILED|ERROR) ' "$WORK/pytest-$name.log" | sed 's/^/  /' | tee -a "$SUMMARY" || true
done
if [[ " $TESTS " == *" tests/unit/mavlink "* ]]; then
  set +e
  flood="$(in_root "cd /opt/check && python -c '
import sys, tempfile
from pathlib import Path
sys.path.insert(0, \"bench\")
import mavlink_flood
with tempfile.TemporaryDirectory() as d:
    r = mavlink_flood.self_test(500, 2.0, Path(d) / \"rec\")
ok = (r[\"photo_command_acked\"] and r[\"photos\"] == 1 and r[\"loop_errors\"] == 0
      and r[\"framed_packets\"] >= 0.95 * r[\"sent\"][\"messages\"])
print(\"ok\" if ok else \"FAILED\", r[\"sent\"][\"messages\"], \"sent,\", r[\"framed_packets\"], \"framed, photo acked:\",
      r[\"photo_command_acked\"])
sys.exit(0 if ok else 1)
'" 2>&1)"
  rc=$?
  flood="$(echo "$flood" | tail -n1)"
  set -e
  [ $rc = 0 ] || FAILED=1
  say "  deselected under emulation: ${SLOW##*::} (5,000 messages/s); the flood at 500/s: $flood"
fi

fi

# --- 6. the BlueOS extension image for arm64 -------------------------------------------------
if [[ " $STEPS " == *" image "* ]] && [ "$RUNNER" = chroot ]; then
  step "image"
  base="$WORK/base-arm64.tar"
  if [ ! -s "$base" ]; then
    mmdebstrap --arch=arm64 --variant=minbase --format=tar --include=ca-certificates bookworm "$base.tmp" \
      http://deb.debian.org/debian && mv "$base.tmp" "$base"
  fi
  # the Dockerfile's FROM, from Debian's own packages (no registry): debian:bookworm-slim is
  # a minbase bookworm too
  podman import --arch arm64 "$base" docker.io/library/debian:bookworm-slim >/dev/null
  # pip inside the build trusts the host's CA bundle (Debian's pip reads the system one):
  # bound for the RUN steps only, over the base's own file, so no mount point is left in
  # the image (a new path would stay as an empty file)
  podman build --arch arm64 --pull=never --network host --isolation chroot \
    -v "$HOSTCA:/etc/ssl/certs/ca-certificates.crt:ro" \
    --ignorefile "$REPO/deploy/blueos/Dockerfile.dockerignore" \
    -f "$REPO/deploy/blueos/Dockerfile" -t localhost/auv-edge:arm64 "$REPO" > "$WORK/image-build.log" 2>&1
  arch="$(podman image inspect --format '{{.Os}}/{{.Architecture}}' localhost/auv-edge:arm64)"
  podman image inspect --format '{{json .Config.Labels}}' localhost/auv-edge:arm64 > "$WORK/image-labels.json"
  set +e
  labels="$("$HOSTPY" - "$REPO" "$WORK/image-labels.json" 2>&1 <<'EOF'
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(sys.argv[1]) / "tests" / "unit"))
from test_deploy import _dockerfile_labels  # the parser the unit test checks the labels with

want = _dockerfile_labels(Path(sys.argv[1]) / "deploy" / "blueos" / "Dockerfile")
got = json.loads(Path(sys.argv[2]).read_text())
bad = sorted(k for k in want if got.get(k) != want[k])
print(f"labels: {len(want) - len(bad)} of {len(want)} equal the Dockerfile's"
      + (f"; differ: {', '.join(bad)}" if bad else f" ({', '.join(sorted(want))})"))
sys.exit(1 if bad else 0)
EOF
)"
  rc=$?
  set -e
  mnt="$(podman image mount localhost/auv-edge:arm64)"
  # (podman run needs an OCI runtime that may set rlimits: not in every sandbox)
  ver="$(chroot "$mnt" /usr/bin/env -i QEMU_CPU=$QCPU /opt/auv-edge/.venv/bin/auv-edge --version 2>&1)"
  chk="$(chroot "$mnt" /usr/bin/env -i QEMU_CPU=$QCPU /opt/auv-edge/.venv/bin/auv-edge config check \
    /opt/auv-edge/blueos.toml 2>&1 | tail -n1)"
  podman image unmount localhost/auv-edge:arm64 >/dev/null
  say "image localhost/auv-edge:arm64: $arch, $(podman image inspect --format '{{.Size}}' localhost/auv-edge:arm64 \
    | awk '{printf "%.2f GB", $1/1e9}'); in it: $ver; config check blueos.toml: $chk"
  say "  $labels"
  [ $rc = 0 ] || FAILED=1
fi
say "result: $([ $FAILED = 0 ] && echo PASS || echo FAIL) (details: $WORK)"
exit $FAILED
