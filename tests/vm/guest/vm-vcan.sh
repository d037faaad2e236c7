#!/bin/sh
# Creates a virtual CAN interface NAME (default vcan0) and brings it up; used by the VM init and
# available to guest scripts as `vm-vcan NAME`.
set -eu
name="${1:-vcan0}"
ip link add dev "$name" type vcan
ip link set "$name" up
