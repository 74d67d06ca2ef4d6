#!/usr/bin/env bash
# Run a command where a vcan0 bus exists.
#
#   scripts/with_vcan.sh CMD [ARG...]
#
# On a kernel with CAN support, vcan0 is brought up on the host (root, or sudo)
# and CMD runs there. On a kernel without it (our build machines), CMD runs as
# root inside a small VM that boots Debian's stock kernel over this machine's
# own root file system (virtme-ng, software-emulated QEMU; see README "vcan").
# The project folder and runs/ are writable from inside. CMD's exit status is
# this script's. If neither way gives a vcan0, it fails and says why.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
[ $# -gt 0 ] || { echo "usage: $0 CMD [ARG...]" >&2; exit 2; }
timeout_s=${VCAN_TIMEOUT_S:-1200}

host_vcan() {
  [ -e /sys/class/net/vcan0 ] && { ip link set up vcan0 2>/dev/null || true; return 0; }
  local sudo=""
  [ "$(id -u)" = 0 ] || sudo="sudo -n"
  $sudo modprobe vcan 2>/dev/null || true
  $sudo ip link add dev vcan0 type vcan 2>/dev/null && $sudo ip link set up vcan0 2>/dev/null
}

if [ "${VCAN_FORCE_VM:-0}" != 1 ] && host_vcan; then
  exec "$@"
fi

kernel=$(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n 1 || true)
vng="$here/.venv/bin/vng"
if [ -z "$kernel" ] || [ ! -x "$vng" ] || ! command -v qemu-system-x86_64 >/dev/null; then
  echo "error: no vcan0: this kernel has no CAN support and the VM to run the bus tests in is not installed" >&2
  echo "       (need /boot/vmlinuz-*, qemu-system-x86_64 and .venv/bin/vng: run 'make vm-deps' as root)" >&2
  exit 1
fi
mkdir -p "$here/runs"
# matplotlib's font cache (the studies' and the search's plots), built here once: the guest's HOME is its own /tmp, and a
# cache built there, in software emulation, costs a minute every boot
MPLCONFIGDIR="$here/runs/.matplotlib" "$here/.venv/bin/python" -c 'import matplotlib.font_manager' 2>/dev/null || true
# The guest runs this script's inner part; the environment does not cross.
inner=$(mktemp "$here/runs/.vcan-inner.XXXXXX.sh")
trap 'rm -f "$inner"' EXIT
{
  echo "set -e"
  echo "export PATH=$here/.venv/bin:$PATH HOME=/tmp PYTHONDONTWRITEBYTECODE=1 MPLCONFIGDIR=$here/runs/.matplotlib"
  [ -n "${CI:-}" ] && echo "export CI=$CI"
  # 9p with cache=loose on the read-only trees that hold Python: imports ~4x faster.
  for d in /root/.pyenv "$here/.venv"; do
    echo "if mountpoint -q $d; then tag=\$(awk '\$2==\"$d\" {print \$1}' /proc/mounts); umount $d 2>/dev/null && mount -t 9p -o trans=virtio,version=9p2000.L,cache=loose,msize=512000,ro \$tag $d || true; fi"
  done
  echo "modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0"
  echo "cd $here"
  printf 'exec timeout %s' "$timeout_s"
  printf ' %q' "$@"
  echo
} > "$inner"
echo "with_vcan: no CAN in this kernel; running in a VM ($(basename "$kernel"), software emulation)" >&2
# Pipes, not files, for qemu's output: it truncates files it reopens.
PATH="$here/.venv/bin:$PATH" timeout --kill-after=10 $((timeout_s + 120)) "$vng" -r "$kernel" --disable-kvm --force-9p --memory 2G --cpus 2 \
  --rodir=/root/.pyenv=/root/.pyenv --rodir="$here/.venv=$here/.venv" \
  --rwdir="$here" --cwd "$here" -- bash "$inner" 2>&1 | cat
exit "${PIPESTATUS[0]}"
