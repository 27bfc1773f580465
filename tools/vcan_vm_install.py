"""`tools/vcan-vm --install`: fetch qemu, busybox, can-utils and a Debian kernel with CAN, and build
the VM's initramfs into the cache directory.

Hosts whose kernel has no CAN (`ip link add dev vcan0 type vcan` answers "Unknown device type")
get a VM that boots Debian's stock `linux-image-amd64` kernel under qemu.  Only the handful of
modules the VM needs (virtio, 9p, CAN, vcan, the tc queueing disciplines used to emulate a full
transmit queue) go into the initramfs, in the load order `modprobe --show-depends` derives from
the package's own dependency data, so nothing here hard-codes module symbols.
"""

from __future__ import annotations

import hashlib
import json
import lzma
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

APT_PACKAGES = ("qemu-system-x86", "busybox-static", "cpio", "can-utils", "kmod", "iproute2")
KERNEL_META_PACKAGE = "linux-image-amd64"
# Top-level modules; their dependencies are resolved from the kernel package's modules.dep.
GUEST_MODULES = ("virtio_pci", "9pnet_virtio", "9p", "can_raw", "can_bcm", "vcan",
                 "sch_tbf", "sch_netem")
MANIFEST = "manifest.json"
INIT_SCRIPT = Path(__file__).with_name("vcan_vm_init.sh")


class InstallError(RuntimeError):
    """An install step failed; the message says which and what to do."""


@dataclass(frozen=True)
class VmImage:
    """The cached files one VM boot needs."""

    cache_dir: Path
    kernel_version: str
    kernel: Path  # ELF vmlinux (PVH boot), or the bzImage when it cannot be unpacked
    initrd: Path

    @classmethod
    def load(cls, cache_dir: Path) -> "VmImage | None":
        """The installed image in `cache_dir`, or None when it is absent or incomplete."""
        try:
            manifest = json.loads((cache_dir / MANIFEST).read_text())
            if manifest.get("init_sha256") != init_fingerprint():
                return None  # built by another version of this installer: rebuild
            image = cls(cache_dir, manifest["kernel_version"], cache_dir / manifest["kernel"],
                        cache_dir / manifest["initrd"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None
        return image if image.kernel.is_file() and image.initrd.is_file() else None


def init_fingerprint() -> str:
    """SHA-256 of the init script and module list an image must have been built from."""
    material = INIT_SCRIPT.read_bytes() + "\n".join((*GUEST_MODULES, "elf-kernel")).encode()
    return hashlib.sha256(material).hexdigest()


def default_cache_dir() -> Path:
    """`$OMNISTREAM_VM_CACHE`, else `~/.cache/omnistream/vm`."""
    explicit = os.environ.get("OMNISTREAM_VM_CACHE")
    if explicit:
        return Path(explicit).expanduser().resolve()
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "omnistream" / "vm"


def _log(message: str) -> None:
    print(f"vcan-vm: {message}", file=sys.stderr, flush=True)


def _run(argv: list[str], **kwargs) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(argv, check=True, text=True, **kwargs)
    except FileNotFoundError as err:
        raise InstallError(f"{argv[0]} not found: install it, or run tools/vcan-vm --install "
                           f"on a Debian/Ubuntu host with apt") from err
    except subprocess.CalledProcessError as err:
        detail = (err.stderr or "").strip().splitlines()[-1:] or [f"exit {err.returncode}"]
        raise InstallError(f"`{' '.join(argv)}` failed: {detail[0]}") from err


def _privileged(argv: list[str]) -> list[str]:
    if os.geteuid() == 0:
        return argv
    if shutil.which("sudo"):
        return ["sudo", *argv]
    raise InstallError(f"`{' '.join(argv)}` needs root: run tools/vcan-vm --install as root")


def _missing_packages() -> list[str]:
    missing = []
    for package in APT_PACKAGES:
        probe = subprocess.run(["dpkg-query", "-W", "-f=${Status}", package],
                               capture_output=True, text=True)
        if "install ok installed" not in probe.stdout:
            missing.append(package)
    return missing


def ensure_packages() -> None:
    """apt-get install the host tools the VM needs (skips apt entirely when they are present).

    Raises InstallError when apt is missing or fails.
    """
    if not shutil.which("dpkg-query"):
        raise InstallError("no dpkg/apt on this host: install qemu-system-x86_64, a static "
                           "busybox, cpio, can-utils and kmod with the system's package manager")
    missing = _missing_packages()
    if not missing:
        return
    _log(f"apt-get install {' '.join(missing)}")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    _run(_privileged(["apt-get", "update", "-qq"]), env=env, capture_output=True)
    _run(_privileged(["apt-get", "install", "-y", "-qq", "--no-install-recommends",
                      "-o", "DPkg::Lock::Timeout=600", *missing]), env=env, capture_output=True)


def resolve_kernel_package() -> str:
    """The versioned kernel package `linux-image-amd64` depends on, e.g. linux-image-6.1.0-58-amd64.

    Runs `apt-get update` once if the package lists are missing.  Raises InstallError.
    """
    for attempt in range(2):
        probe = subprocess.run(["apt-cache", "depends", KERNEL_META_PACKAGE],
                               capture_output=True, text=True)
        match = re.search(r"Depends:\s*(linux-image-\S+)", probe.stdout)
        if match:
            return match.group(1)
        if attempt == 0:
            _run(_privileged(["apt-get", "update", "-qq"]), capture_output=True)
    raise InstallError(f"apt cannot resolve {KERNEL_META_PACKAGE}: check the apt sources "
                       f"(Debian main) and run apt-get update")


def _download_kernel(package: str, work: Path) -> Path:
    _log(f"apt-get download {package}")
    # The download runs as the invoking user into a private directory; no sandbox user needed.
    _run(["apt-get", "download", "-o", "APT::Sandbox::User=root", package], cwd=work,
         capture_output=True)
    debs = sorted(work.glob(f"{package}_*.deb"))
    if not debs:
        raise InstallError(f"apt-get download {package} produced no .deb in {work}")
    root = work / "root"
    _run(["dpkg-deb", "-x", str(debs[0]), str(root)], capture_output=True)
    return root


def _module_load_order(root: Path, version: str) -> list[Path]:
    """Module files (relative to lib/modules/VERSION) in dependency order for GUEST_MODULES."""
    _run(["depmod", "-b", str(root), version], capture_output=True)
    order: list[Path] = []
    moddir = root / "lib" / "modules" / version
    for name in GUEST_MODULES:
        shown = _run(["modprobe", "-d", str(root), "-S", version, "--show-depends", name],
                     capture_output=True).stdout
        for line in shown.splitlines():
            if line.startswith("insmod "):
                rel = Path(line.split()[1]).relative_to(moddir.resolve())
                if rel not in order:
                    order.append(rel)
    return order


def _find_busybox() -> Path:
    for candidate in ("/bin/busybox", "/usr/bin/busybox"):
        path = Path(candidate)
        # A dynamically linked ELF names its loader (PT_INTERP) in its first page.
        if path.is_file() and b"/ld-linux" not in path.read_bytes()[:4096]:
            return path
    raise InstallError("no static busybox: apt-get install busybox-static")


def _build_initrd(root: Path, version: str, order: list[Path], out: Path) -> None:
    stage = out.parent / "initrd-stage"
    shutil.rmtree(stage, ignore_errors=True)
    moddir = stage / "lib" / "modules" / version
    for rel in order:
        (moddir / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / "lib" / "modules" / version / rel, moddir / rel)
    (stage / "etc").mkdir()
    (stage / "etc" / "modules.order").write_text("".join(f"{version}/{rel}\n" for rel in order))
    (stage / "bin").mkdir()
    shutil.copy2(_find_busybox(), stage / "bin" / "busybox")
    shutil.copy2(INIT_SCRIPT, stage / "init")
    (stage / "init").chmod(0o755)
    files = subprocess.run(["find", "."], cwd=stage, capture_output=True, text=True, check=True)
    with open(out, "wb") as sink:
        cpio = subprocess.Popen(["cpio", "--quiet", "-o", "-H", "newc"], cwd=stage,
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        gzip = subprocess.Popen(["gzip", "-9"], stdin=cpio.stdout, stdout=sink)
        cpio.stdout.close()
        cpio.communicate(files.stdout.encode())
        if gzip.wait() != 0 or cpio.returncode != 0:
            raise InstallError("building the initramfs with cpio | gzip failed")
    shutil.rmtree(stage)


def _extract_vmlinux(bzimage: Path, out: Path) -> bool:
    """Unpack the ELF kernel from an xz-compressed bzImage (Debian's format); False if not one.

    qemu boots the ELF directly (PVH entry), which skips decompressing the kernel under TCG, the
    slowest part of a boot: 6 s of the 10 s measured with the bzImage, 0.8 s with the ELF.
    """
    data = bzimage.read_bytes()
    start = data.find(b"\xfd7zXZ\x00")
    if start < 0:
        return False
    try:
        elf = lzma.LZMADecompressor().decompress(data[start:])
    except lzma.LZMAError:
        return False
    if not elf.startswith(b"\x7fELF"):
        return False
    out.write_bytes(elf)
    return True


def build_image(cache_dir: Path, package: str) -> VmImage:
    """Download `package`, unpack it and write the kernel, initrd and manifest into `cache_dir`.

    Raises InstallError.
    """
    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="download-", dir=cache_dir) as tmp:
        work = Path(tmp)
        root = _download_kernel(package, work)
        versions = sorted(p.name for p in (root / "lib" / "modules").iterdir())
        if len(versions) != 1:
            raise InstallError(f"{package}: expected one module tree, found {versions}")
        version = versions[0]
        order = _module_load_order(root, version)
        kernel, initrd = f"vmlinux-{version}", f"initrd-{version}.gz"
        if not _extract_vmlinux(root / "boot" / f"vmlinuz-{version}", work / kernel):
            kernel = f"vmlinuz-{version}"
            shutil.copy2(root / "boot" / kernel, work / kernel)
        _build_initrd(root, version, order, work / initrd)
        for name in (kernel, initrd):
            os.replace(work / name, cache_dir / name)
        manifest = {"kernel_package": package, "kernel_version": version, "kernel": kernel,
                    "initrd": initrd, "init_sha256": init_fingerprint(),
                    "modules": [str(rel) for rel in order]}
        (work / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        os.replace(work / MANIFEST, cache_dir / MANIFEST)
    image = VmImage.load(cache_dir)
    assert image is not None
    return image


def install(cache_dir: Path, *, refresh: bool = False) -> VmImage:
    """Idempotent install: host packages, then the kernel image unless it is already cached.

    Raises InstallError.
    """
    ensure_packages()
    image = None if refresh else VmImage.load(cache_dir)
    if image is not None:
        _log(f"kernel {image.kernel_version} already cached in {cache_dir}")
        return image
    image = build_image(cache_dir, resolve_kernel_package())
    _log(f"installed kernel {image.kernel_version} and initramfs in {cache_dir}")
    return image
