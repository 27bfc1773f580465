#!/bin/busybox sh
# PID 1 of the omnistream vcan VM (copied into the initramfs by `tools/vcan-vm --install`).
# Loads the CAN and 9p modules, mounts the host's root over 9p, raises vcan0, then runs the job
# script of `tools/vcan-vm run` (run.sh in the directory named by omnistream.job= on the kernel
# command line) in a chroot of the host root, and powers off.  Never returns.
/bin/busybox --install -s /bin
export PATH=/bin

fail() {
    echo "vcan-vm-init: $*"
    poweroff -f
}

mkdir -p /proc /sys /dev /mnt
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev

for module in $(cat /etc/modules.order); do
    insmod "/lib/modules/$module" || fail "insmod $module failed"
done

job=""
for word in $(cat /proc/cmdline); do
    case "$word" in omnistream.job=*) job="${word#omnistream.job=}" ;; esac
done
[ -n "$job" ] || fail "no omnistream.job= on the kernel command line"

# msize 256 KiB and cache=loose: fewer 9p round trips; importing numpy, can and pytest took 11 s
# instead of 17 s.  Loose caching is safe here: the VM is short-lived and syncs before power-off.
mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144,cache=loose hostroot /mnt \
    || fail "cannot mount the host root over 9p"
# These mounts live in the guest only; they shadow, never touch, the host's directories.
mount -t proc proc /mnt/proc
mount -t sysfs sysfs /mnt/sys
mount -t devtmpfs devtmpfs /mnt/dev
mkdir -p /mnt/dev/pts /mnt/dev/shm
mount -t devpts devpts /mnt/dev/pts
mount -t tmpfs tmpfs /mnt/dev/shm

ip link set lo up
ip link add dev vcan0 type vcan || fail "cannot create vcan0"
ip link set up vcan0 || fail "cannot raise vcan0"

read -r uptime_s _ < /proc/uptime
echo "vcan-vm-init: userspace ready, vcan0 up, uptime ${uptime_s} s"
echo "$uptime_s" > "/mnt$job/boot_uptime_s"

chroot /mnt /bin/sh "$job/run.sh" || echo "vcan-vm-init: the job script failed"
sync
poweroff -f
