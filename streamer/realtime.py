"""Real-time setup for the streaming thread: the timer slack and absolute sleeps, and ``--realtime``.

Always (the loop does it for itself): :func:`timer_slack` sets the calling thread's
timer slack to 1 ns while the stream runs (``prctl(PR_SET_TIMERSLACK)``; the kernel's
default of 50 us would let every wake-up come up to 50 us late) and puts the previous
value back after; :func:`absolute_sleeper` sleeps until an absolute CLOCK_MONOTONIC
deadline (``clock_nanosleep(TIMER_ABSTIME)`` through ctypes, the clock of
``time.perf_counter_ns`` on Linux), so the time between reading the clock and going
to sleep never moves the wake-up.

Optional (``--realtime``):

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
import functools
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator

DEFAULT_PRIORITY = 50
MCL_CURRENT, MCL_FUTURE = 1, 2
CPU_LATENCY_PATH = "/dev/cpu_dma_latency"
_latency_fd: int | None = None  # the PM QoS request lasts while this stays open
PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30
CLOCK_MONOTONIC, TIMER_ABSTIME = 1, 1
LOOP_TIMER_SLACK_NS = 1
# the clocks that read CLOCK_MONOTONIC on Linux (perf_counter is the monotonic clock there)
MONOTONIC_CLOCKS: tuple[Callable[[], int], ...] = (time.perf_counter_ns, time.monotonic_ns)


@functools.lru_cache(maxsize=1)
def _libc() -> Any:
    """The C library of this process (ctypes), or None where there is none to load."""
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


def get_timer_slack_ns() -> int | None:
    """The calling thread's timer slack in ns, or None where prctl is not available."""
    if not sys.platform.startswith("linux"):
        return None
    libc = _libc()
    if libc is None or not hasattr(libc, "prctl"):
        return None
    value = int(libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))
    return value if value >= 0 else None


def set_timer_slack_ns(slack_ns: int) -> bool:
    """Set the calling thread's timer slack (> 0); False when the system refuses or has none."""
    if slack_ns <= 0 or get_timer_slack_ns() is None:
        return False
    return int(_libc().prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0)) == 0


@contextlib.contextmanager
def timer_slack(slack_ns: int = LOOP_TIMER_SLACK_NS) -> Iterator[int | None]:
    """While active the calling thread's timer slack is ``slack_ns``; the previous value is put
    back on exit, whatever happens.  Yields the previous value (None: nothing was changed)."""
    before = get_timer_slack_ns()
    changed = before is not None and before != slack_ns and set_timer_slack_ns(slack_ns)
    try:
        yield before
    finally:
        if changed and before is not None:
            set_timer_slack_ns(before)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def absolute_sleeper() -> Callable[[int], None] | None:
    """A function that sleeps until an absolute CLOCK_MONOTONIC time in ns (the clock of
    ``time.perf_counter_ns``), or None where ``clock_nanosleep`` is not available.

    A deadline already past returns at once; a signal ends the sleep early (the caller reads
    the clock and decides).  Each call of the returned function reuses one timespec: give
    each thread its own sleeper.  The GIL is released while it sleeps (ctypes)."""
    if not sys.platform.startswith("linux"):
        return None
    libc = _libc()
    nanosleep = getattr(libc, "clock_nanosleep", None) if libc is not None else None
    if nanosleep is None:
        return None
    spec = _Timespec()
    ref = ctypes.byref(spec)

    def sleep_until_ns(deadline_ns: int) -> None:
        spec.tv_sec, spec.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ref, None)

    return sleep_until_ns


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
