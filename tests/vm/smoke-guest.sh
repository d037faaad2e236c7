# Guest half of tests/vm/smoke.sh (busybox sh -eu -o pipefail, cwd /out): candump -l on vcan0 beside
# shellcheck shell=sh
# cansend/cangen and the static probe (SocketCAN + tokio, iceoryx2, timers); the host checks the
# candump log. Expects PROBE_FRAMES, CANGEN_FRAMES and WITH_PROBE (0/1) in the environment (set by
# smoke.sh).

step() { echo "== $* (uptime $(cut -d' ' -f1 /proc/uptime))"; }

step "candump -l vcan0 (vm-candump)"
vm-candump start vcan0 /out/candump.log

step "cansend"
cansend vcan0 7FF#DEADBEEF00112233
cansend vcan0 12345678#CAFE

step "cangen ${CANGEN_FRAMES} frames"
cangen vcan0 -n "$CANGEN_FRAMES" -g 0 -p 10 -I 200 -L 8 -D i

if [ "$WITH_PROBE" -eq 1 ]; then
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
    chrt -f 50 spoolbench-vm-probe timing --period-us 1000 --ticks 2000 | tee -a probe-timing.txt
    spoolbench-vm-probe timing --period-us 5000 --ticks 400 | tee -a probe-timing.txt
fi

step "stop candump"
vm-candump stop vcan0
echo "candump log: $(wc -l </out/candump.log) lines"
step "done"
