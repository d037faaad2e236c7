# Guest half of run-socketcan.sh (busybox sh -eu -o pipefail, cwd /out): runs the SocketCAN
# integration tests of spoolbench-can on the VM's vcan0, with the CAN FD MTU so FD frames pass.
# shellcheck shell=sh
ip link set vcan0 down
ip link set vcan0 mtu 72
ip link set vcan0 up
echo "== spoolbench-can SocketCAN tests on vcan0 (mtu 72)"
SPOOLBENCH_CAN_IFACE=vcan0 SPOOLBENCH_CAN_FD=1 socketcan_vcan --test-threads=1 2>&1 | tee socketcan-tests.txt
