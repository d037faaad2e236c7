#!/usr/bin/env bash
# Builds (or reuses from the cache) the test VM's kernel + base initramfs: Debian's current
# linux-image-amd64 kernel, its CAN/vcan/9p modules, busybox and can-utils.
#
# Usage: tests/vm/build-image.sh [--bin DIR] [--initrd-out FILE]
#   prints the image directory (holding vmlinuz, base.cpio.zst, info) on stdout;
#   with --bin DIR, also writes FILE (default <image dir>/with-bin.cpio): the base initramfs plus
#   DIR's files under /opt/spoolbench/bin (on the guest's PATH).
# Environment: SPOOLBENCH_VM_WORK (cache dir, default target/vm),
#   SPOOLBENCH_VM_KERNEL_DEB (use this linux-image-*.deb instead of asking apt: offline runs).
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

bin_dir=""
initrd_out=""
while [ $# -gt 0 ]; do
    case "$1" in
        --bin) bin_dir="${2:?--bin needs a directory}"; shift 2 ;;
        --initrd-out) initrd_out="${2:?--initrd-out needs a file}"; shift 2 ;;
        -h | --help) sed -n '2,12p' "$0"; exit 0 ;;
        *) die "unknown argument '$1' (see --help)" ;;
    esac
done
[ -z "$bin_dir" ] || [ -d "$bin_dir" ] || die "--bin '$bin_dir' is not a directory"

need_cmd apt-cache apt-get dpkg-deb dpkg-query depmod modprobe cpio zstd ldd flock sha256sum
BUSYBOX="$(command -v busybox || true)"
[ -n "$BUSYBOX" ] || die "busybox not found (apt-get install busybox-static)"
# A dynamically linked busybox would need its libraries inside the guest before anything runs.
ldd "$BUSYBOX" >/dev/null 2>&1 && die "$BUSYBOX is dynamically linked: install busybox-static"

# Guest modules: SocketCAN (can, can-raw, can-dev, can-bcm, vcan) and 9p over virtio for the
# output share; their dependencies (virtio_ring, netfs, ...) are resolved with modprobe below.
GUEST_MODULES=(can can-raw can-dev can-bcm vcan virtio_pci 9pnet_virtio 9p)
CAN_UTILS=(candump cangen cansend canplayer canbusload cansequence)
# util-linux tools busybox lacks: real-time priority and CPU pinning for the bench processes.
HOST_TOOLS=(chrt taskset)

mkdir -p "$VM_WORK/cache" "$VM_WORK/kernel" "$VM_WORK/image"
exec 9>"$VM_WORK/.build.lock"
timeout --foreground 600 flock 9 || die "could not lock $VM_WORK/.build.lock within 600 s (another build stuck?)"

# --- kernel package -----------------------------------------------------------------------------
if [ -n "${SPOOLBENCH_VM_KERNEL_DEB:-}" ]; then
    kdeb="$SPOOLBENCH_VM_KERNEL_DEB"
    [ -f "$kdeb" ] || die "SPOOLBENCH_VM_KERNEL_DEB='$kdeb' does not exist"
else
    # The meta package points at the current ABI package; its version is whatever apt has now.
    kpkg="$(timeout --foreground 60 apt-cache depends linux-image-amd64 2>/dev/null |
        awk '/Depends: linux-image-[0-9]/ { print $2; exit }')"
    [ -n "$kpkg" ] || die "apt-cache cannot resolve linux-image-amd64 (run 'apt-get update' first)"
    kver="$(timeout --foreground 60 apt-cache policy "$kpkg" | awk '/Candidate:/ { print $2; exit }')"
    if [ -z "$kver" ] || [ "$kver" = "(none)" ]; then die "apt has no candidate version for $kpkg"; fi
    kdeb="$(ls "$VM_WORK/cache/${kpkg}_${kver//:/%3a}_"*.deb 2>/dev/null | head -n1 || true)"
    if [ -z "$kdeb" ]; then
        log "downloading $kpkg=$kver"
        (cd "$VM_WORK/cache" && timeout --foreground 600 apt-get download -q "$kpkg=$kver" 2>&1 |
            grep -v 'Download is performed unsandboxed' >&2) ||
            die "apt-get download $kpkg=$kver failed"
        kdeb="$(ls "$VM_WORK/cache/${kpkg}_${kver//:/%3a}_"*.deb 2>/dev/null | head -n1 || true)"
        [ -n "$kdeb" ] || die "apt-get download did not produce ${kpkg}_${kver}_*.deb in $VM_WORK/cache"
    fi
fi
kname="$(basename "$kdeb" .deb)"
kroot="$VM_WORK/kernel/$kname"
if [ ! -e "$kroot/.extracted" ]; then
    log "extracting $(basename "$kdeb")"
    rm -rf "$kroot" "$kroot.tmp"
    mkdir -p "$kroot.tmp"
    timeout --foreground 300 dpkg-deb -x "$kdeb" "$kroot.tmp" || die "dpkg-deb -x $kdeb failed"
    # Newer Debian kernels ship modules under usr/lib; depmod/modprobe -d look under lib/.
    if [ ! -d "$kroot.tmp/lib/modules" ] && [ -d "$kroot.tmp/usr/lib/modules" ]; then
        ln -s usr/lib "$kroot.tmp/lib"
    fi
    mv "$kroot.tmp" "$kroot"
    touch "$kroot/.extracted"
fi
kuname="$(ls "$kroot/lib/modules" | head -n1)"
[ -n "$kuname" ] || die "no lib/modules/<version> in $kdeb"
vmlinuz="$kroot/boot/vmlinuz-$kuname"
[ -f "$vmlinuz" ] || die "no boot/vmlinuz-$kuname in $kdeb"
[ -f "$kroot/lib/modules/$kuname/modules.dep" ] ||
    timeout --foreground 120 depmod -b "$kroot" "$kuname" || die "depmod -b $kroot $kuname failed"

# --- cache key: everything that goes into the image ----------------------------------------------
host_pkgs="$(dpkg-query -W -f='${Package}=${Version} ' busybox-static can-utils util-linux 2>/dev/null || true)"
key="$( (
    echo "$kname $host_pkgs ${GUEST_MODULES[*]} ${CAN_UTILS[*]} ${HOST_TOOLS[*]}"
    cat "$VM_HARNESS_DIR/build-image.sh" "$VM_HARNESS_DIR/lib.sh" "$VM_HARNESS_DIR"/guest/*
) | sha256sum | cut -c1-16)"
image="$VM_WORK/image/$key"

if [ ! -e "$image/.done" ]; then
    log "building base initramfs ($kuname, key $key)"
    rm -rf "$image.tmp"
    root="$image.tmp/rootfs"
    mkdir -p "$root"/{bin,sbin,usr/bin,usr/sbin,etc,proc,sys,dev,tmp,run,out,root,guest,opt/spoolbench/bin,lib/modules/spoolbench}

    # busybox and its applets; our own scripts below take precedence over applet names.
    cp "$BUSYBOX" "$root/bin/busybox"
    for applet in $("$BUSYBOX" --list); do
        [ "$applet" = busybox ] || ln -sf busybox "$root/bin/$applet"
    done

    # Modules in load order. modprobe prints "insmod <path>" for each dependency first.
    : >"$root/lib/modules/spoolbench/load-order"
    declare -A seen=()
    for m in "${GUEST_MODULES[@]}"; do
        deps="$(timeout --foreground 60 modprobe -d "$kroot" -S "$kuname" --show-depends "$m" 2>&1)" ||
            die "module '$m' not found in $kname: $deps"
        while read -r verb path _; do
            [ "$verb" = insmod ] || continue
            base="$(basename "$path")"
            case "$base" in
                *.ko.xz) out="${base%.xz}"; xz -dc "$path" >"$root/lib/modules/spoolbench/$out" ;;
                *.ko.zst) out="${base%.zst}"; zstd -qdc "$path" >"$root/lib/modules/spoolbench/$out" ;;
                *.ko.gz) out="${base%.gz}"; gzip -dc "$path" >"$root/lib/modules/spoolbench/$out" ;;
                *.ko) out="$base"; cp "$path" "$root/lib/modules/spoolbench/$out" ;;
                *) die "unexpected module file $path" ;;
            esac
            if [ -z "${seen[$out]:-}" ]; then
                seen[$out]=1
                echo "$out" >>"$root/lib/modules/spoolbench/load-order"
            fi
        done <<<"$deps"
    done

    # can-utils and util-linux tools (dynamically linked) with the shared libraries ldd names, at
    # the same paths.
    for tool in "${CAN_UTILS[@]}" "${HOST_TOOLS[@]}"; do
        src="$(command -v "$tool" || true)"
        [ -n "$src" ] || die "'$tool' not found (apt-get install can-utils util-linux)"
        rm -f "$root/usr/bin/$tool" "$root/bin/$tool"
        cp "$src" "$root/usr/bin/$tool"
        for lib in $(ldd "$src" | grep -o '/[^ ]*'); do
            mkdir -p "$root$(dirname "$lib")"
            [ -e "$root$lib" ] || cp -L "$lib" "$root$lib"
        done
    done

    install -m 0755 "$VM_HARNESS_DIR/guest/init.sh" "$root/init"
    install -m 0755 "$VM_HARNESS_DIR/guest/vm-vcan.sh" "$root/usr/bin/vm-vcan"
    install -m 0755 "$VM_HARNESS_DIR/guest/vm-candump.sh" "$root/usr/bin/vm-candump"
    install -m 0755 "$VM_HARNESS_DIR/guest/vm-host.sh" "$root/usr/bin/vm-host"
    echo 'root:x:0:0:root:/root:/bin/sh' >"$root/etc/passwd"
    echo 'root:x:0:' >"$root/etc/group"
    echo '127.0.0.1 localhost' >"$root/etc/hosts"
    echo "$kname" >"$root/etc/spoolbench-vm-kernel"

    (cd "$root" && find . -print0 | LC_ALL=C sort -z |
        timeout --foreground 120 cpio --null -o -H newc --owner=0:0 --quiet) |
        timeout --foreground 120 zstd -q -10 >"$image.tmp/base.cpio.zst" || die "packing the initramfs failed"
    cp "$vmlinuz" "$image.tmp/vmlinuz"
    {
        echo "kernel_package=$kname"
        echo "kernel_release=$kuname"
        echo "host_packages=$host_pkgs"
        echo "modules=$(tr '\n' ' ' <"$root/lib/modules/spoolbench/load-order")"
    } >"$image.tmp/info"
    rm -rf "$root"
    rm -rf "$image"
    mv "$image.tmp" "$image"
    touch "$image/.done"
    # Images of older inputs are dead weight (25 MB each); the lock keeps builds from racing.
    find "$VM_WORK/image" -mindepth 1 -maxdepth 1 -type d ! -name "$key" -exec rm -rf {} +
    log "image ready: $image ($(du -h "$image/base.cpio.zst" | cut -f1) initramfs)"
fi
ln -sfn "$key" "$VM_WORK/image/current"

if [ -n "$bin_dir" ]; then
    out="${initrd_out:-$image/with-bin.cpio}"
    stage="$(mktemp -d "$VM_WORK/overlay.XXXXXX")"
    trap 'rm -rf "$stage"' EXIT
    mkdir -p "$stage/opt/spoolbench/bin"
    cp -rL --preserve=mode "$bin_dir"/. "$stage/opt/spoolbench/bin/"
    make_initrd "$image/base.cpio.zst" "$stage" "$out"
    log "initramfs with $bin_dir: $out"
fi
echo "$image"
