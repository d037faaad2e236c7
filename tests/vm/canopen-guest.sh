# Guest half of tests/vm/canopen.sh (busybox sh -eu -o pipefail, cwd /out): python-canopen, the
# host's python chrooted (`vm-host run`), as the CANopen master of the plant emulator as a
# CiA 408 valve on vcan0, with candump -l beside them.
# shellcheck shell=sh
# Environment (set by canopen.sh): REPO (the repository's path on the host = in the chroot),
# HOST_PYTHON (the python with canopen installed), NODE, RATE_HZ, PLANT_STEP_S, TIMEOUT_S.
# Leaves in /out: candump.log, master.json, master.log, emulator.log, emulator-stats.json,
# plant.toml, exit-status.txt.

fail() {
    echo "CANOPEN-GUEST ERROR: $*"
    exit 1
}

[ ! -d "$VM_BIN/lib" ] || export LD_LIBRARY_PATH="$VM_BIN/lib"
# python-can's periodic sends on SocketCAN (the master's heartbeat here) use the broadcast manager
grep -q '^can_bcm ' /proc/modules || fail "the can_bcm module is not loaded"
[ -x "/host$HOST_PYTHON" ] || fail "no host python at $HOST_PYTHON under /host (run.sh --host-root)"

# The valve's physics as the bench's (Table 2), without the paper's flow disturbance d2 (the
# master checks the spool's speed against the pilot alone), with the VM bench's RK4 step.
printf '[plant]\nmax_step_s = %s\n[plant.disturbance]\nflow_amplitude_mm3_s = 0.0\n' "$PLANT_STEP_S" >plant.toml

vm-candump start vcan0 /out/candump.log
t0="$(cut -d' ' -f1 /proc/uptime)"
spoolbench-plant-emulator --profile cia408 --node-id "$NODE" --config plant.toml \
    --transport socketcan:vcan0 --stats /out/emulator-stats.json 2>emulator.log &
emu=$!
rc=0
vm-host run "$HOST_PYTHON" "$REPO/tests/vm/checks/canopen_master.py" --channel vcan0 --node "$NODE" \
    --eds "$REPO/canopen/eds/cia408_valve.eds" --plant "$REPO/plant-emulator/plant.example.toml" \
    --rate "$RATE_HZ" --timeout "$TIMEOUT_S" --out /tmp/out/master.json >master.log 2>&1 || rc=$?
cat master.log
echo "python master: status $rc, $(awk -v a="$t0" -v b="$(cut -d' ' -f1 /proc/uptime)" 'BEGIN { printf "%.1f", b - a }') s"
kill -TERM "$emu" 2>/dev/null || true
st=0
wait "$emu" || st=$?
echo "emulator=$st" >exit-status.txt
vm-candump stop vcan0
[ "$st" -eq 0 ] || fail "the emulator exited with status $st (see emulator.log)"
[ "$rc" -eq 0 ] || fail "the python master failed (status $rc, see master.log)"
