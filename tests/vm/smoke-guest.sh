# Guest half of tests/vm/smoke.sh (busybox sh -eu, cwd /out): candump -l on vcan0 beside
# cansend/cangen and the static probe (SocketCAN + tokio, iceoryx2, timers); the host checks the
# candump log. Expects PROBE_FRAMES and CANGEN_FRAMES in the environment (set by smoke.sh).

step() { echo "== $* (uptime $(cut -d' ' -f1 /proc/uptime))"; }

# Count of receivers bound on vcan0: how we know candump listens before anything is sent.
vcan0_receivers() { grep -cE '^ +vcan0 +[0-9A-F]' /proc/net/can/rcvlist_all || true; }

step "candump -l vcan0"
mkdir -p /tmp/candump
before="$(vcan0_receivers)"
(cd /tmp/candump && exec candump -l -d -r 16777216 vcan0) &
candump_pid=$!
i=0
while [ "$(vcan0_receivers)" -le "$before" ]; do
    i=$((i + 1))
    [ "$i" -lt 100 ] || { echo "candump did not bind to vcan0 within 10 s"; exit 1; }
    kill -0 "$candump_pid" || { echo "candump exited early"; exit 1; }
    sleep 0.1
done

step "cansend"
cansend vcan0 7FF#DEADBEEF00112233
cansend vcan0 12345678#CAFE

step "cangen ${CANGEN_FRAMES} frames"
cangen vcan0 -n "$CANGEN_FRAMES" -g 0 -p 10 -I 200 -L 8 -D i

step "probe can ${PROBE_FRAMES} frames"
spoolbench-vm-probe can --iface vcan0 --frames "$PROBE_FRAMES" --id 0x123 | tee probe-can.txt

step "probe iceoryx2 same-thread"
spoolbench-vm-probe ipc-local --samples 10000 | tee probe-ipc-local.txt

step "probe iceoryx2 across processes"
spoolbench-vm-probe ipc-sub --samples 500 >probe-ipc-sub.txt 2>&1 &
sub_pid=$!
spoolbench-vm-probe ipc-pub --samples 500 | tee probe-ipc-pub.txt
wait "$sub_pid" || { cat probe-ipc-sub.txt; echo "ipc-sub failed"; exit 1; }
cat probe-ipc-sub.txt

step "probe timing"
spoolbench-vm-probe timing --period-us 1000 --ticks 2000 | tee probe-timing.txt
spoolbench-vm-probe timing --period-us 200 --ticks 2000 | tee -a probe-timing.txt

step "stop candump"
kill -INT "$candump_pid"
wait "$candump_pid" || true
# candump names its log after the start time; there is exactly one.
set -- /tmp/candump/candump-*.log
[ -f "$1" ] || { echo "candump wrote no log"; exit 1; }
cp "$1" /out/candump.log
echo "candump log: $(wc -l </out/candump.log) lines"
step "done"
