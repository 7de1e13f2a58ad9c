#!/usr/bin/env bash
# Runs one test program inside a throw-away QEMU guest that has real SocketCAN: Debian's kernel
# with the can, can-raw, can-dev and vcan modules, vcan0 and vcan1 up, a busybox initramfs
# holding the program and the shared libraries it needs. The machines this runs on have no CAN
# in their own kernel and no KVM, so QEMU emulates (TCG); a run takes a few seconds.
#
#   tests/vm/run-in-vm.sh [--copy SRC[:DEST]]... [--timeout SEC] [--strip] [--verbose] PROGRAM [ARGS...]
#
# --strip drops the debug information of the program and its copies in the guest (not of the
# files here): a daemon and its plugins with it are hundreds of megabytes the guest must unpack.
# The program runs as root in /test with the guest's console on one serial port and its own
# output on another, printed here when the guest powers off.
# Exit status: the program's; 77 when the VM cannot be had here (no qemu-system-x86_64, no
# static busybox, no kernel and no way to fetch it), which ctest reports as skipped;
# 124 on timeout; 125 when the guest did not report a result.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
cache=${CELLVISOR_VM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/cellvisor-vm}
timeout=${CELLVISOR_VM_TIMEOUT:-120}
modules="can can-raw can-dev vcan"  # load order: can-dev before vcan
verbose=0
strip=0
copies=()

skip() { echo "run-in-vm: SKIP: $*" >&2; exit 77; }
die() { echo "run-in-vm: $*" >&2; exit 125; }

while [ $# -gt 0 ]; do
  case "$1" in
    --copy) copies+=("$2"); shift 2 ;;
    --timeout) timeout=$2; shift 2 ;;
    --verbose) verbose=1; shift ;;
    --strip) strip=1; shift ;;
    --) shift; break ;;
    -*) die "unknown option $1" ;;
    *) break ;;
  esac
done
[ $# -ge 1 ] || die "usage: run-in-vm.sh [--copy SRC[:DEST]] [--timeout SEC] PROGRAM [ARGS...]"
program=$1; shift
[ -x "$program" ] || die "$program is not an executable file"

command -v qemu-system-x86_64 >/dev/null || skip "qemu-system-x86_64 is not installed (apt-get install qemu-system-x86)"
busybox=""
for b in "$(command -v busybox || true)" /bin/busybox /usr/bin/busybox; do
  if [ -n "$b" ] && [ -x "$b" ] && LC_ALL=C file -L "$b" 2>/dev/null | grep -q 'statically linked'; then busybox=$b; break; fi
done
[ -n "$busybox" ] || skip "no static busybox (apt-get install busybox-static)"
command -v cpio >/dev/null || skip "cpio is not installed"
if [ ! -f "$cache/version" ]; then
  "$here/setup-kernel.sh" >&2 || skip "no kernel in $cache and tests/vm/setup-kernel.sh could not fetch one"
fi

work=$(mktemp -d /tmp/cellvisor-vm.XXXXXX)
trap 'rm -rf "$work"' EXIT
root=$work/root
mkdir -p "$root"/{bin,dev,proc,sys,tmp,test,lib/modules,etc,root}
cp "$busybox" "$root/bin/busybox"
for m in $modules; do cp "$cache/$m.ko" "$root/lib/modules/"; done

# Copies a file into the guest, with every shared library ldd names for it.
stage() {
  local src=$1 dst=$2 lib
  mkdir -p "$root$(dirname "$dst")"
  cp -a "$src" "$root$dst"
  if [ "$strip" = 1 ] && [ -f "$src" ] && LC_ALL=C file -L "$src" | grep -q ' ELF '; then
    strip --strip-debug "$root$dst" || die "cannot strip $root$dst"
  fi
  if [ -f "$src" ] && [ -x "$src" ] && LC_ALL=C file -L "$src" | grep -q 'dynamically linked'; then
    for lib in $(ldd "$src" | awk '/=> \// {print $3} /^[[:space:]]*\// {print $1}'); do
      [ -e "$root$lib" ] && continue
      mkdir -p "$root$(dirname "$lib")"
      cp -L "$lib" "$root$lib"
    done
  fi
}
stage "$program" /test/run
for c in "${copies[@]}"; do
  src=${c%%:*}; dst=${c#*:}; [ "$dst" = "$c" ] && dst=/test/$(basename "$src")
  stage "$src" "$dst"
done
echo "root:x:0:0:root:/root:/bin/sh" > "$root/etc/passwd"

quoted=""
for a in "$@"; do quoted="$quoted '${a//\'/\'\\\'\'}'"; done
cat > "$root/init" <<INIT
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin HOME=/root CELLVISOR_IN_VM=1
mount -t proc proc /proc; mount -t sysfs sysfs /sys; mount -t devtmpfs devtmpfs /dev
for m in $modules; do insmod /lib/modules/\$m.ko || echo "@@setup-failed insmod \$m@@"; done
ip link set lo up
for i in vcan0 vcan1; do { ip link add dev \$i type vcan && ip link set up \$i; } || echo "@@setup-failed \$i@@"; done
cd /test
./run$quoted > /dev/ttyS1 2>&1 < /dev/null
echo "@@rc=\$?@@"
poweroff -f
INIT
chmod +x "$root/init"
(cd "$root" && find . -print0 | cpio --null -o -H newc --quiet) > "$work/initrd"

kernel=$cache/vmlinuz
[ -f "$cache/vmlinux" ] && kernel=$cache/vmlinux
# The guest holds the initrd image and its unpacked root in RAM at once, and its programs run
# there too (sanitizer builds are several times the plain size): give it room for all three.
initrd_mib=$(( $(stat -c %s "$work/initrd") / 1048576 ))
memory_mib=$(( 3 * initrd_mib + 384 ))
[ "$memory_mib" -lt 512 ] && memory_mib=512
set +e
timeout --foreground -k 5 "$timeout" qemu-system-x86_64 -machine pc -accel tcg -m "$memory_mib" -smp 1 \
  -nodefaults -no-user-config -display none -no-reboot \
  -kernel "$kernel" -initrd "$work/initrd" \
  -append "console=ttyS0 loglevel=3 panic=-1 mitigations=off nokaslr tsc=reliable no_timer_check" \
  -serial "file:$work/console" -serial "file:$work/output" < /dev/null
qemu_rc=$?
set -e
tr -d '\r' < "$work/output"
console=$(tr -d '\r' < "$work/console")
if [ "$verbose" = 1 ] || ! grep -q '@@rc=' <<<"$console"; then
  echo "----- guest console -----" >&2
  echo "$console" >&2
fi
grep -q '@@setup-failed' <<<"$console" && echo "run-in-vm: the guest could not set up CAN (see its console)" >&2
rc=$(sed -n 's/.*@@rc=\([0-9]*\)@@.*/\1/p' <<<"$console" | tail -1)
if [ -z "$rc" ]; then
  [ "$qemu_rc" = 124 ] && { echo "run-in-vm: timeout after ${timeout}s" >&2; exit 124; }
  die "the guest reported no result (qemu exit status $qemu_rc)"
fi
exit "$rc"
