#!/bin/busybox sh
# shellcheck shell=dash
# PID 1 of the spoolbench test VM: mounts, loads the CAN modules, creates vcan0, runs the guest
# script given by the host, reports its exit status on the console and powers the VM off.
# The host (tests/vm/run.sh) parses the @@SPOOLBENCH-VM ...@@ markers printed here.

export PATH=/opt/spoolbench/bin:/usr/local/bin:/usr/bin:/bin:/usr/sbin:/sbin
export HOME=/root
export TMPDIR=/tmp

# A failure here must never leave PID 1 waiting: report, then power off (the host also has a timeout).
fail() {
    echo "@@SPOOLBENCH-VM setup-failed: $*@@"
    sync
    poweroff -f
    exit 1
}

mount -t proc proc /proc || fail "mount /proc"
mount -t sysfs sysfs /sys || fail "mount /sys"
mount -t devtmpfs devtmpfs /dev || fail "mount /dev"
mkdir -p /dev/pts /dev/shm /tmp /run /out
mount -t devpts devpts /dev/pts || fail "mount /dev/pts"
# iceoryx2 keeps its shared memory in /dev/shm and its service/node files under /tmp.
mount -t tmpfs -o mode=1777 tmpfs /dev/shm || fail "mount /dev/shm"
mount -t tmpfs -o mode=1777 tmpfs /tmp || fail "mount /tmp"
mount -t tmpfs tmpfs /run || fail "mount /run"

echo "@@SPOOLBENCH-VM booted kernel=$(uname -r) uptime=$(cut -d' ' -f1 /proc/uptime)@@"

# Modules in dependency order, resolved on the host by `modprobe --show-depends`.
while read -r mod; do
    [ -n "$mod" ] || continue
    insmod "/lib/modules/spoolbench/$mod" || fail "insmod $mod"
done < /lib/modules/spoolbench/load-order

ip link set lo up || fail "lo up"

# Bigger socket buffers: under emulation a slow reader (candump writing its log) must not drop
# frames that a fast writer puts on vcan0 in bursts.
echo 8388608 > /proc/sys/net/core/rmem_max
echo 8388608 > /proc/sys/net/core/rmem_default
echo 8388608 > /proc/sys/net/core/wmem_max

# vcan0 is what every guest script needs; scripts may add more with `vm-vcan NAME`.
vm-vcan vcan0 || fail "create vcan0"

# The host shares its output directory as 9p tag "out".
mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144 out /out || fail "mount 9p out"
# run.sh --host-root: the host's userland, read-only, for `vm-host run` (python and its packages).
[ ! -e /guest/host-root ] || vm-host mount || fail "mount the host root (9p hostroot)"

# shellcheck source=/dev/null
[ -r /guest/env ] && . /guest/env
export VM_OUT=/out VM_BIN=/opt/spoolbench/bin VM_GUEST=/guest

echo "@@SPOOLBENCH-VM guest-start uptime=$(cut -d' ' -f1 /proc/uptime)@@"
cd /out || fail "cd /out"
# The script's output goes to a tmpfs file that `tail -f` mirrors to the console. No pipe: a
# background process the script leaves behind would hold a pipe open and hang PID 1 forever.
log=/tmp/.guest.log
: > "$log"
tail -n +1 -f "$log" &
tail_pid=$!
# The guest-side limit (VM_SCRIPT_TIMEOUT_S from the host, a little below the host's) lets a hung
# script still report its status and leave its files in /out.
timeout "${VM_SCRIPT_TIMEOUT_S:-3600}" sh -eu -o pipefail /guest/script.sh > "$log" 2>&1 < /dev/null
rc=$?
[ "$rc" -ne 143 ] || echo "@@SPOOLBENCH-VM guest-timeout after ${VM_SCRIPT_TIMEOUT_S:-3600}s@@"
sleep 1 # tail -f polls once a second: let it print the last lines
kill "$tail_pid" 2>/dev/null
# Whatever the script left running (candump, daemons) must not outlive it.
kill -TERM -1 2>/dev/null
sleep 0.5
kill -KILL -1 2>/dev/null
cp "$log" /out/guest.log
cd /
echo "$rc" > /out/guest.rc
sync
[ ! -e /guest/host-root ] || umount /host/tmp/out 2>/dev/null
umount /out 2>/dev/null
echo "@@SPOOLBENCH-VM exit=$rc uptime=$(cut -d' ' -f1 /proc/uptime)@@"
poweroff -f
