#!/usr/bin/env bash
# Runs a test binary inside a PREEMPT_RT Linux guest with SocketCAN (vcan) and hands its exit
# status back: the platform's SocketCAN path and realtime tools on a machine whose own kernel
# has neither CAN nor PREEMPT_RT.
#
#   scripts/rt-guest.sh [--binary PATH] [--timeout SECONDS] [--keep] [-- ARGS...]
#
# - Installs what it needs from Debian if missing: qemu-system-x86 busybox-static rt-tests
#   can-utils cpio xz-utils (apt-get install --no-install-recommends).
# - Downloads Debian bookworm's linux-image-*-rt-amd64 with `apt-get download` into a cache
#   (never installed on the host), unpacks it with dpkg-deb -x, extracts the uncompressed
#   vmlinux from the bzImage (booted PVH-style: faster than the bzImage).
# - Builds an initramfs: busybox as init and tools, the can, can_raw, can-dev and vcan modules
#   with the modules they depend on, the test binary, cyclictest and candump, and every library
#   `ldd` lists for them.
# - Boots it with TCG (/dev/kvm here is kvm_pvm, which cannot run a stock kernel; a real KVM is
#   tried first, with a boot timeout, and TCG is the fallback), 2 CPUs, 512 MiB, serial console
#   on stdio. The guest's /init loads the modules, runs the binary (default: the cris-sim crate's
#   socketcan-selftest, built here), prints `OPROS-RT-GUEST-EXIT=<status>` and powers off.
#
# Exit status: the test binary's; 124 when the guest does not finish within the timeout
# (default 600 s); 125 when it ends without the marker (kernel panic, init failure); 2 on a
# usage or setup error. SIGTERM and SIGINT stop qemu.
#
# Cache: $OPROS_RT_CACHE, else <repo>/target/rt-guest. Environment: CARGO_TARGET_DIR (where the
# default binary is built), OPROS_RT_KERNEL (a linux-image package name instead of the newest).
#
# Timing figures measured inside a TCG guest measure the emulator, not the platform.
set -euo pipefail

here="$(cd "$(dirname "$0")/.." && pwd)"
cache="${OPROS_RT_CACHE:-$here/target/rt-guest}"
binary=""
timeout_s=600
keep=0
args=()
while [ $# -gt 0 ]; do
    case "$1" in
        --binary) binary="$2"; shift 2 ;;
        --timeout) timeout_s="$2"; shift 2 ;;
        --keep) keep=1; shift ;;
        --) shift; args=("$@"); break ;;
        -h|--help) sed -n '2,30p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "rt-guest: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done

log() { echo "rt-guest: $*" >&2; }
die() { log "$*"; exit 2; }
t_start=$(date +%s)

# --- host packages -------------------------------------------------------------------------
packages=(qemu-system-x86 busybox-static rt-tests can-utils cpio xz-utils)
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    log "installing ${missing[*]}"
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    $sudo apt-get update -qq || die "apt-get update failed"
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends \
        "${missing[@]}" >/dev/null || die "apt-get install ${missing[*]} failed"
fi
for tool in qemu-system-x86_64 busybox cpio dpkg-deb; do
    command -v "$tool" >/dev/null || die "$tool not found"
done

# --- the RT kernel -------------------------------------------------------------------------
mkdir -p "$cache"
pkg="${OPROS_RT_KERNEL:-}"
if [ -z "$pkg" ]; then
    pkg=$(apt-cache depends linux-image-rt-amd64 2>/dev/null \
        | awk '/Depends: linux-image-[0-9].*-rt-amd64/ {print $2; exit}')
    [ -n "$pkg" ] || pkg=$(ls "$cache"/linux-image-*-rt-amd64_*.deb 2>/dev/null \
        | sed 's#.*/##; s/_.*//' | sort -V | tail -1)
fi
[ -n "$pkg" ] || die "cannot tell which linux-image-*-rt-amd64 to use (set OPROS_RT_KERNEL)"
deb=$(ls "$cache/${pkg}"_*.deb 2>/dev/null | head -1 || true)
if [ -z "$deb" ]; then
    log "downloading $pkg (apt-get download; not installed on this host)"
    sandbox=()
    [ "$(id -u)" -eq 0 ] && sandbox=(-o APT::Sandbox::User=root)
    (cd "$cache" && apt-get download -qq "${sandbox[@]}" "$pkg") || die "apt-get download $pkg failed"
    deb=$(ls "$cache/${pkg}"_*.deb | head -1)
fi
kdir="$cache/$pkg"
if [ ! -d "$kdir/lib/modules" ]; then
    rm -rf "$kdir.tmp"
    dpkg-deb -x "$deb" "$kdir.tmp"
    mv "$kdir.tmp" "$kdir"
fi
kver=$(ls "$kdir/lib/modules" | head -1)
vmlinuz="$kdir/boot/vmlinuz-$kver"
[ -f "$vmlinuz" ] || die "no $vmlinuz in $deb"

# Extract the uncompressed ELF kernel from the bzImage (the approach of the kernel's
# scripts/extract-vmlinux): find a compressed stream by its magic and unpack it.
vmlinux="$cache/vmlinux-$kver"
if [ ! -s "$vmlinux" ]; then
    is_elf() { [ "$(head -c 4 "$1" | od -An -tx1 | tr -d ' \n')" = "7f454c46" ]; }
    try() { # magic(hex, as grep -obUaP pattern) decompressor
        local pos
        for pos in $(LC_ALL=C grep -obUaP "$1" "$vmlinuz" | cut -d: -f1); do
            tail -c +$((pos + 1)) "$vmlinuz" | $2 > "$vmlinux.tmp" 2>/dev/null || true
            if [ -s "$vmlinux.tmp" ] && is_elf "$vmlinux.tmp"; then
                mv "$vmlinux.tmp" "$vmlinux"
                return 0
            fi
        done
        return 1
    }
    try '\xFD\x37\x7A\x58\x5A\x00' 'xz -dc' \
        || try '\x28\xB5\x2F\xFD' 'zstd -dc' \
        || try '\x1F\x8B\x08' 'gunzip -c' \
        || try '\x5D\x00\x00\x00' 'xz -dc --format=lzma' \
        || { rm -f "$vmlinux.tmp"; log "cannot extract vmlinux; booting the bzImage"; vmlinux="$vmlinuz"; }
fi

# --- the test binary -------------------------------------------------------------------------
if [ -z "$binary" ]; then
    log "building socketcan-selftest"
    (cd "$here" && cargo build -q -p opros-cris-sim --bin socketcan-selftest) || die "cargo build failed"
    binary="${CARGO_TARGET_DIR:-$here/target}/debug/socketcan-selftest"
fi
[ -x "$binary" ] || die "no executable $binary"

# --- the initramfs ---------------------------------------------------------------------------
work=$(mktemp -d "${TMPDIR:-/tmp}/rt-guest.XXXXXX")
qemu_pid=""
cleanup() {
    [ -n "$qemu_pid" ] && kill "$qemu_pid" 2>/dev/null || true
    [ "$keep" -eq 1 ] && log "kept $work" || rm -rf "$work"
}
trap cleanup EXIT
trap 'log "interrupted"; exit 130' INT TERM

root="$work/root"
mkdir -p "$root"/{bin,sbin,dev,proc,sys,tmp,run,etc,lib64,usr/bin} "$root/lib/modules/$kver"
cp "$(command -v busybox)" "$root/bin/busybox"
copy_with_libs() { # file dest
    install -D -m 0755 "$1" "$root/$2"
    ldd "$1" 2>/dev/null | grep -o '/[^ ]*' | while read -r lib; do
        [ -e "$root$lib" ] || install -D -m 0755 "$lib" "$root$lib"
    done
}
copy_with_libs "$binary" /selftest
copy_with_libs "$(command -v cyclictest)" /usr/bin/cyclictest
command -v candump >/dev/null && copy_with_libs "$(command -v candump)" /usr/bin/candump

# The CAN modules and what they depend on, in load order.
moddir="$kdir/lib/modules/$kver"
declare -A seen=()
order=()
add_module() {
    local name="$1" file dep
    name="${name//-/_}"
    [ -n "${seen[$name]:-}" ] && return 0
    seen[$name]=1
    file=$(find "$moddir" \( -name "${name}.ko" -o -name "${name//_/-}.ko" \
        -o -name "${name}.ko.xz" -o -name "${name//_/-}.ko.xz" \) | head -1)
    [ -n "$file" ] || die "module $name not in $pkg"
    for dep in $(busybox modinfo -F depends "$file" 2>/dev/null | tr ',' ' '); do
        add_module "$dep"
    done
    order+=("$file")
}
for m in can can_raw can_dev vcan; do add_module "$m"; done
: > "$root/modules.order"
for f in "${order[@]}"; do
    rel="${f#"$moddir"/}"
    install -D -m 0644 "$f" "$root/lib/modules/$kver/$rel"
    echo "/lib/modules/$kver/$rel" >> "$root/modules.order"
done

args_line=""
for a in "${args[@]+"${args[@]}"}"; do args_line+=" '${a//\'/\'\\\'\'}'"; done
cat > "$root/init" <<EOF
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin:/sbin:/usr/bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev 2>/dev/null
mount -t tmpfs tmpfs /tmp
depmod -a 2>/dev/null
for m in \$(cat /modules.order); do
    case "\$m" in
        *.xz) xz -dc "\$m" > /tmp/m.ko && insmod /tmp/m.ko ;;
        *) insmod "\$m" ;;
    esac || echo "rt-guest init: cannot load \$m"
done
ip link set lo up
echo "rt-guest: \$(uname -r) \$(uname -v), realtime=\$(cat /sys/kernel/realtime 2>/dev/null)"
/selftest$args_line
rc=\$?
echo "OPROS-RT-GUEST-EXIT=\$rc"
poweroff -f
EOF
chmod 0755 "$root/init"
(cd "$root" && find . | cpio -o -H newc --quiet) | gzip -1 > "$work/initramfs.gz"
log "kernel $kver, initramfs $(du -h "$work/initramfs.gz" | cut -f1) (setup $(( $(date +%s) - t_start )) s)"

# --- boot ----------------------------------------------------------------------------------
accels=(tcg)
if [ -w /dev/kvm ] && ! { [ -d /sys/module/kvm_pvm ] || grep -qs '^kvm_pvm ' /proc/modules; }; then
    accels=(kvm tcg)
fi
run_guest() { # accel timeout
    local accel="$1" limit="$2" cpu=max
    [ "$accel" = kvm ] && cpu=host
    : > "$work/console.log"
    qemu-system-x86_64 -accel "$accel" -cpu "$cpu" -smp 2 -m 512M -nographic -no-reboot -nic none \
        -kernel "$vmlinux" -initrd "$work/initramfs.gz" \
        -append "console=ttyS0 panic=-1 quiet loglevel=3" \
        < /dev/null > >(tee "$work/console.log") 2>&1 &
    qemu_pid=$!
    local waited=0
    while kill -0 "$qemu_pid" 2>/dev/null; do
        if [ "$waited" -ge "$limit" ]; then
            kill "$qemu_pid" 2>/dev/null || true
            wait "$qemu_pid" 2>/dev/null || true
            qemu_pid=""
            return 124
        fi
        sleep 1
        waited=$((waited + 1))
        # A KVM that cannot run this kernel shows nothing; give up on it early.
        if [ "$accel" = kvm ] && [ "$waited" -ge 20 ] && ! grep -q "rt-guest:" "$work/console.log"; then
            kill "$qemu_pid" 2>/dev/null || true
            wait "$qemu_pid" 2>/dev/null || true
            qemu_pid=""
            return 124
        fi
    done
    wait "$qemu_pid" 2>/dev/null || true
    qemu_pid=""
    return 0
}
status=125
for accel in "${accels[@]}"; do
    t_boot=$(date +%s)
    log "booting with $accel"
    if run_guest "$accel" "$timeout_s"; then
        rc=$(grep -ao 'OPROS-RT-GUEST-EXIT=[0-9]*' "$work/console.log" | tail -1 | cut -d= -f2 || true)
        log "guest ran $(( $(date +%s) - t_boot )) s with $accel (total $(( $(date +%s) - t_start )) s)"
        if [ -n "$rc" ]; then status="$rc"; break; fi
        log "the guest ended without the exit marker"
        status=125
        [ "$accel" = kvm ] && continue
    else
        log "timeout with $accel after ${timeout_s} s"
        status=124
        [ "$accel" = kvm ] && continue
    fi
    break
done
exit "$status"
