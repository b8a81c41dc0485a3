"""Build the test guest from the host's Debian packages: a kernel and a 2 MB initramfs.

The recipe is /work/shared/qemu-hid (build-guest.sh): the packaged bzImage's
ELF payload is extracted so QEMU boots it through PVH (under TCG the guest's
own decompression costs seconds), the modules the USB HID stack, virtio-9p and
virtio-serial need are copied uncompressed (busybox's insmod cannot unpack
them), and /init mounts the host's root read-only over 9p and chroots into it,
so the guest runs the host's python3 and this project's venv at the same paths.

Packages (scripts/install-test-deps.sh installs them): linux-image-amd64,
busybox-static, kmod (modprobe), zstd/xz-utils only if the kernel uses them.
"""

from __future__ import annotations

import gzip
import io
import lzma
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

# Dependency order is resolved by modprobe; these are the roots (the recipe's list).
MODULE_ROOTS = ("evdev", "xhci_pci", "usbhid", "hid_generic", "virtio_pci", "9pnet_virtio", "9p", "virtio_console")
BUSYBOX = Path("/bin/busybox")
# Each package the tier needs, with a file that proves it is installed.
REQUIRED = {
    "qemu-system-x86": "/usr/bin/qemu-system-x86_64",
    "busybox-static": str(BUSYBOX),
    "kmod": "/usr/bin/kmod",
    "cpio": "/usr/bin/cpio",
}
BUSYBOX_APPLETS = ("sh", "mount", "insmod", "mkdir", "cat", "echo", "poweroff", "sleep", "ln", "mknod")

# PID 1.  ttyS0 is the kernel console; everything here and in stage 2 goes there too.
# The writable share is mounted at its host path inside the chroot, so a file has one
# name on both sides.  /tmp stays the host's read-only /tmp on purpose (the daemon must
# cope with that); stage 2 sets TMPDIR=/run, a tmpfs.
INIT = r"""#!/bin/sh
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
for m in $(cat /lib/modules/order); do insmod /lib/modules/$m || echo "init: insmod $m failed"; done
SHARE=
for a in $(cat /proc/cmdline); do case "$a" in share=*) SHARE=${a#share=};; esac; done
mkdir -p /mnt
mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144,ro,cache=loose hostroot /mnt || { echo "init: 9p root failed"; poweroff -f; }
mount -t tmpfs -o mode=0755 tmpfs /mnt/run
mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144,rw share "/mnt$SHARE" || { echo "init: 9p share failed"; poweroff -f; }
mount -o bind /dev /mnt/dev
mount -o bind /proc /mnt/proc
mount -o bind /sys /mnt/sys
echo "init: chroot $(cat /proc/uptime)"
exec chroot /mnt /bin/sh "$SHARE/stage2.sh"
"""


@dataclass(frozen=True)
class Image:
    kernel: Path  # the ELF vmlinux (PVH boot), else the bzImage
    initrd: Path
    version: str
    modules: tuple[str, ...]


def missing_packages() -> list[str]:
    """The required Debian packages whose files are absent (the kernel is checked in build())."""
    out = [pkg for pkg, path in REQUIRED.items() if not os.path.exists(path)]
    if not _kernel_versions():
        out.append("linux-image-amd64")
    return out


def _kernel_versions() -> list[str]:
    mods = Path("/lib/modules")
    if not mods.is_dir():
        return []
    found = [v for v in os.listdir(mods) if (Path("/boot") / f"vmlinuz-{v}").is_file()
             and (mods / v / "modules.dep").is_file()]
    return sorted(found, key=lambda v: [int(p) if p.isdigit() else p for p in v.replace("-", ".").split(".")])


def _decompress(data: bytes, name: str) -> bytes:
    if name.endswith(".xz"):
        return lzma.decompress(data)
    if name.endswith(".gz"):
        return gzip.decompress(data)
    if name.endswith(".zst"):
        return subprocess.run(["zstd", "-qdc"], input=data, capture_output=True, check=True).stdout
    return data


def extract_vmlinux(bzimage: bytes) -> bytes | None:
    """The ELF kernel inside a bzImage: try each compressed-payload magic where it occurs."""
    for magic, unpack in ((b"\xfd7zXZ\x00", "xz"), (b"(\xb5/\xfd", "zst"), (b"\x1f\x8b\x08", "gz")):
        start = 0
        while (off := bzimage.find(magic, start)) >= 0:
            start = off + 1
            try:
                if unpack == "xz":
                    out = lzma.LZMADecompressor().decompress(bzimage[off:])
                elif unpack == "gz":
                    out = gzip.GzipFile(fileobj=io.BytesIO(bzimage[off:])).read()
                else:
                    proc = subprocess.run(["zstd", "-qdc"], input=bzimage[off:], capture_output=True)
                    out = proc.stdout
            except (lzma.LZMAError, OSError, EOFError, FileNotFoundError):
                continue
            if out[:4] == b"\x7fELF":
                return out
    return None


def module_files(version: str) -> list[str]:
    """The .ko files to insmod, dependencies first (built-ins are left out by modprobe)."""
    seen: dict[str, None] = {}
    for root in MODULE_ROOTS:
        out = subprocess.run(["modprobe", "-S", version, "--show-depends", root],
                             capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            parts = line.split()
            if parts and parts[0] == "insmod":
                seen.setdefault(parts[1])
    return list(seen)


def build(out: Path) -> Image:
    """Write the kernel and initramfs into ``out``.  Raises RuntimeError naming what is missing."""
    versions = _kernel_versions()
    if not versions:
        raise RuntimeError("no kernel in /boot + /lib/modules: install the Debian package linux-image-amd64")
    version = versions[-1]
    root = out / "rootfs"
    shutil.rmtree(root, ignore_errors=True)
    for d in ("bin", "proc", "sys", "dev", "mnt", "lib/modules"):
        (root / d).mkdir(parents=True)
    shutil.copy2(BUSYBOX, root / "bin" / "busybox")
    for applet in BUSYBOX_APPLETS:
        (root / "bin" / applet).symlink_to("busybox")
    order = []
    for ko in module_files(version):
        name = Path(ko).name.split(".ko")[0] + ".ko"
        (root / "lib" / "modules" / name).write_bytes(_decompress(Path(ko).read_bytes(), ko))
        order.append(name)
    (root / "lib" / "modules" / "order").write_text("\n".join(order) + "\n")
    (root / "init").write_text(INIT)
    (root / "init").chmod(0o755)
    initrd = out / "initramfs.cpio.gz"
    listing = subprocess.run(["find", "."], cwd=root, capture_output=True, check=True).stdout
    cpio = subprocess.run(["cpio", "-o", "-H", "newc", "--quiet"], cwd=root, input=listing,
                          capture_output=True, check=True).stdout
    initrd.write_bytes(gzip.compress(cpio, compresslevel=1))
    bzimage = (Path("/boot") / f"vmlinuz-{version}").read_bytes()
    elf = extract_vmlinux(bzimage)
    kernel = out / ("vmlinux" if elf else "vmlinuz")
    kernel.write_bytes(elf if elf else bzimage)
    return Image(kernel=kernel, initrd=initrd, version=version, modules=tuple(order))
