#!/bin/sh
# Install the system packages the test suite drives for real (idempotent).
#
#   chromium            the viewer page's browser tests (headless)
#   libspnav-dev        the real libspnav client of the spacenavd-compatible socket
#   mosquitto           the real MQTT broker of the MQTT output tests
#   blender             the Blender add-on tier (-m blender)
#   qemu-system-x86, linux-image-amd64, busybox-static, cpio, kmod, zstd, xz-utils
#                       the real-kernel HID tier (-m kernel): a QEMU guest
#   gcc, libc6-dev      the C client and the libspnav test program
#   openssl             certificates for the MQTT TLS test
#
# Runs apt-get only for what is missing, so a second run costs a dpkg query.
# Set ARCBALL_HID_SKIP_SYSTEM_DEPS=1 to skip it (the tests that need a missing
# package then fail and name it). Not root and something missing: it prints
# the apt-get line to run and exits 1.
set -eu
[ "${ARCBALL_HID_SKIP_SYSTEM_DEPS:-0}" = 1 ] && exit 0

PKGS="chromium libspnav-dev mosquitto blender qemu-system-x86 linux-image-amd64 busybox-static cpio kmod zstd xz-utils gcc libc6-dev openssl"
missing=""
for p in $PKGS; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing="$missing $p"
  fi
done
[ -z "$missing" ] && exit 0

echo "install-test-deps: installing system packages:$missing" >&2
if [ "$(id -u)" != 0 ]; then
  echo "install-test-deps: not root; as root run:" >&2
  echo "  apt-get update && apt-get install -y --no-install-recommends$missing" >&2
  exit 1
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "install-test-deps: no apt-get here; install these packages by hand:$missing" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
# shellcheck disable=SC2086
apt-get install -y -qq --no-install-recommends $missing >/dev/null
echo "install-test-deps: done" >&2
