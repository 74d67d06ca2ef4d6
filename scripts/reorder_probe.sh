#!/bin/bash
# Run it where vcan0 exists: scripts/with_vcan.sh bash scripts/reorder_probe.sh (beside four `yes > /dev/null` on a
# loaded host). Measured 2026-12-18 in the VM: 0 of 56,764 frames out of order, free or pinned (taskset -c 0).
# inside the VM: cangen's incrementing payload on vcan0, candump beside it; count the frames that came
# after a later one (a step back in the payload counter), unpinned and with the sender kept on one CPU
cd /tmp
for mode in free pinned free pinned; do
  candump -L vcan0 > dump_$mode.log &
  dp=$!
  sleep 0.5
  if [ $mode = pinned ]; then pre="taskset -c 0"; else pre=""; fi
  timeout 20 $pre cangen vcan0 -g 0.2 -I 100 -L 8 -D i -n 80000 || true
  sleep 0.5; kill $dp; wait $dp 2>/dev/null
  python3 - "$mode" dump_$mode.log <<'PY'
import sys
mode, path = sys.argv[1], sys.argv[2]
vals = []
for line in open(path):
    p = line.split()
    if len(p) < 3: continue
    data = p[2].split('#')[1]
    vals.append(int.from_bytes(bytes.fromhex(data[:16]), 'little'))
back = sum(1 for a, b in zip(vals, vals[1:]) if b < a and a - b < 1 << 40)
fwd = sum(1 for a, b in zip(vals, vals[1:]) if b > a + 1)
print(f"{mode}: {len(vals)} frames, {back} came after a later one, {fwd} forward jumps (drops)")
PY
done
