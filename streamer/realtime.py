"""Optional real-time setup for the streaming process (``--realtime``).

Asks for SCHED_FIFO priority, ``mlockall``, a CPU affinity and a CPU wake-up
latency of 0 (PM QoS, ``/dev/cpu_dma_latency``: the CPUs stay out of deep idle
states, which on these VMs halves the oversleep of ``time.sleep``), and says
plainly what it got: each request returns one line, "yes" or "no (why; how to allow it)".
Nothing here is required: without it the loop still keeps absolute deadlines,
only with more jitter.  :func:`realtime_scope` undoes all of it when the stream
ends (scheduling policy and affinity of the streaming thread, the memory lock,
the latency request).  The policy and affinity are per thread and inherited by
threads started later: start helper threads (the simulated base, the log writer,
the progress line) before asking.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
from dataclasses import dataclass
from typing import Iterator

DEFAULT_PRIORITY = 50
MCL_CURRENT, MCL_FUTURE = 1, 2
CPU_LATENCY_PATH = "/dev/cpu_dma_latency"
_latency_fd: int | None = None  # the PM QoS request lasts while this stays open


@dataclass(frozen=True)
class RealtimeGrant:
    """The outcome of one request: ``ok`` and a one-line explanation."""

    what: str
    ok: bool
    detail: str

    def line(self) -> str:
        return f"{self.what}: {'yes' if self.ok else 'no'}" + (f" ({self.detail})" if self.detail else "")


def _fifo(priority: int) -> RealtimeGrant:
    what = f"SCHED_FIFO priority {priority}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as err:
        return RealtimeGrant(what, False, f"{getattr(err, 'strerror', None) or err}; run as root, "
                             "or grant CAP_SYS_NICE / an rtprio limit in /etc/security/limits.conf")
    return RealtimeGrant(what, True, "")


def _mlockall() -> RealtimeGrant:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        rc = libc.mlockall(MCL_CURRENT | MCL_FUTURE)
    except (OSError, AttributeError) as err:
        return RealtimeGrant("mlockall", False, str(err))
    if rc != 0:
        code = ctypes.get_errno()
        return RealtimeGrant("mlockall", False, f"{os.strerror(code)}; raise the memlock limit "
                             "(ulimit -l unlimited, or memlock in limits.conf)"
                             if code in (errno.ENOMEM, errno.EPERM) else os.strerror(code))
    return RealtimeGrant("mlockall", True, "")


def _affinity(cpu: int | None) -> RealtimeGrant:
    try:
        allowed = sorted(os.sched_getaffinity(0))
        chosen = allowed[-1] if cpu is None else cpu
        os.sched_setaffinity(0, {chosen})
    except (OSError, AttributeError, IndexError) as err:
        return RealtimeGrant("CPU affinity", False, str(err))
    return RealtimeGrant(f"CPU affinity {chosen}", True, "")


def _cpu_latency() -> RealtimeGrant:
    """Hold a PM QoS request for 0 us CPU wake-up latency until the process ends."""
    global _latency_fd
    what = "CPU wake-up latency 0 us"
    if _latency_fd is not None:
        return RealtimeGrant(what, True, "")
    try:
        fd = os.open(CPU_LATENCY_PATH, os.O_WRONLY)
    except OSError as err:
        return RealtimeGrant(what, False, f"{CPU_LATENCY_PATH}: {err.strerror}; needs root")
    try:
        os.write(fd, (0).to_bytes(4, "little", signed=True))
    except OSError as err:
        os.close(fd)
        return RealtimeGrant(what, False, f"{CPU_LATENCY_PATH}: {err.strerror}")
    _latency_fd = fd
    return RealtimeGrant(what, True, "")


def release_cpu_latency() -> None:
    """Drop the wake-up latency request (it also ends with the process)."""
    global _latency_fd
    if _latency_fd is not None:
        os.close(_latency_fd)
        _latency_fd = None


def request_realtime(priority: int = DEFAULT_PRIORITY, cpu: int | None = None) -> list[RealtimeGrant]:
    """Ask for SCHED_FIFO ``priority``, mlockall, pinning to ``cpu`` (default: the last allowed)
    and a 0 us CPU wake-up latency; each answer says yes or why not.  Never raises."""
    return [_fifo(priority), _mlockall(), _affinity(cpu), _cpu_latency()]


@contextlib.contextmanager
def realtime_scope(enabled: bool = True, priority: int = DEFAULT_PRIORITY,
                   cpu: int | None = None) -> Iterator[list[RealtimeGrant]]:
    """While active, the calling thread runs with what :func:`request_realtime` got; on exit
    its scheduling policy, priority and CPU affinity are restored, the memory is unlocked
    and the wake-up latency request dropped.  Yields the grants (empty when not ``enabled``)."""
    if not enabled:
        yield []
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    affinity = os.sched_getaffinity(0)
    had_latency = _latency_fd is not None
    grants = request_realtime(priority, cpu)
    try:
        yield grants
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, affinity)
        if any(g.what == "mlockall" and g.ok for g in grants):
            with contextlib.suppress(OSError, AttributeError):
                ctypes.CDLL(None, use_errno=True).munlockall()
        if not had_latency:
            release_cpu_latency()
