#!/usr/bin/env bash
# Fills the kernel cache of the SocketCAN VM test: Debian's kernel image and its can, can-raw,
# can-dev and vcan modules, taken from the linux-image package with `apt-get download` and
# unpacked with dpkg-deb (nothing is installed). Safe to run again: a filled cache is kept.
#   tests/vm/setup-kernel.sh [--force]
# Cache: $CELLVISOR_VM_CACHE, default ~/.cache/cellvisor-vm.
set -euo pipefail
cache=${CELLVISOR_VM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/cellvisor-vm}
modules="can can-raw can-dev vcan"

if [ "${1:-}" != "--force" ] && [ -f "$cache/version" ] && [ -f "$cache/vmlinuz" ]; then
  exit 0
fi
for tool in apt-get apt-cache dpkg-deb; do
  command -v "$tool" >/dev/null || { echo "setup-kernel: $tool is missing" >&2; exit 1; }
done
pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
if [ -z "$pkg" ]; then
  echo "setup-kernel: cannot tell which package linux-image-amd64 stands for (run apt-get update)" >&2
  exit 1
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
chmod 0777 "$work"  # apt-get download drops to the _apt user when it can
echo "setup-kernel: fetching $pkg"
(cd "$work" && apt-get download -q "$pkg" >/dev/null) || { echo "setup-kernel: apt-get download $pkg failed" >&2; exit 1; }
dpkg-deb -x "$work"/*.deb "$work/root"
kver=$(ls "$work/root/lib/modules" | sort -V | tail -1)
kdir=$work/root/lib/modules/$kver/kernel
mkdir -p "$cache"
cp "$work/root/boot/vmlinuz-$kver" "$cache/vmlinuz"
for m in $modules; do
  f=$(find "$kdir/net/can" "$kdir/drivers/net/can" -maxdepth 2 -name "$m.ko*" | head -1)
  [ -n "$f" ] || { echo "setup-kernel: module $m not in $pkg" >&2; exit 1; }
  case "$f" in
    *.ko.xz) xz -dc "$f" > "$cache/$m.ko" ;;
    *.ko.zst) zstd -qdc "$f" > "$cache/$m.ko" ;;
    *.ko.gz) gzip -dc "$f" > "$cache/$m.ko" ;;
    *) cp "$f" "$cache/$m.ko" ;;
  esac
done
# An uncompressed kernel with a PVH entry point boots seconds faster under TCG, where the
# guest would otherwise spend them decompressing itself; the compressed image stays the fallback.
rm -f "$cache/vmlinux"
offset=$(LC_ALL=C grep -obUaP '\xfd\x37\x7a\x58\x5a\x00' "$cache/vmlinuz" | head -1 | cut -d: -f1 || true)
if [ -n "$offset" ]; then
  tail -c +$((offset + 1)) "$cache/vmlinuz" | xz -dc > "$work/vmlinux" 2>/dev/null || true
  if readelf -n "$work/vmlinux" 2>/dev/null | grep -q 'note type: (0x00000012)'; then
    mv "$work/vmlinux" "$cache/vmlinux"
  fi
fi
echo "$kver" > "$cache/version"
echo "setup-kernel: kernel $kver and its CAN modules are in $cache"
