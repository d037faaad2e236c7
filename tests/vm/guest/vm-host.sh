#!/bin/sh
# Guest helper: the host's userland, shared read-only by run.sh --host-root (9p tag "hostroot").
# `vm-host mount` (init does it) mounts it on /host with the guest's /proc, /sys, /dev, a tmpfs
# /tmp and the output directory as /tmp/out; `vm-host run CMD ARGS...` runs CMD chrooted into
# it (e.g. the host's python with its pip packages, against the guest's vcan0).
set -eu
cmd="${1:?usage: vm-host mount | run CMD ARGS...}"
root=/host
case "$cmd" in
mount)
    mkdir -p "$root"
    mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144,ro hostroot "$root"
    # mount points of the host's own tree: a read-only filesystem can still be mounted over
    mount -t proc proc "$root/proc"
    mount -o bind /sys "$root/sys"
    mount -o bind /dev "$root/dev"
    mount -t tmpfs -o mode=1777 tmpfs "$root/tmp"
    mkdir -p "$root/tmp/out"
    mount -o bind /out "$root/tmp/out"
    ;;
run)
    shift
    [ -d "$root/proc/self" ] || { echo "vm-host: no host root (run.sh --host-root)" >&2; exit 4; }
    exec chroot "$root" /usr/bin/env -i PATH=/usr/local/bin:/usr/bin:/bin HOME=/root \
        TMPDIR=/tmp PYTHONDONTWRITEBYTECODE=1 "$@"
    ;;
*)
    echo "vm-host: unknown command $cmd" >&2
    exit 4
    ;;
esac
