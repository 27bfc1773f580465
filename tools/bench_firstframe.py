"""Time to first frame and frames memory (for tools/bench_planner.py), and whole processes.

    python3 tools/bench_firstframe.py [--repeats 7] [--json FILE] [--importtime]

Run as a script, it times whole processes, interleaved round by round so that a
noisy spell of the shared machine hits each alike: the import baseline
``python -c "import numpy, can, serial"``, ``omnistream plan table3.toml -o T.npz``
(to its exit) and ``omnistream stream table3.toml --dry-run`` to its first frame (a
frame handed to any transport: the handshake's, in a dry run; the child stamps it on
the same CLOCK_MONOTONIC and writes the stamp to a pipe, then gets SIGINT).  The
commands run as ``python -m streamer`` on this tree (``omnistream`` without its
launcher script), with a bytecode cache as an installed package has (in a temporary
``PYTHONPYCACHEPREFIX``, written by an untimed first round; ``--no-bytecode-cache``:
every module of this tree compiled from source each time, as under
``PYTHONDONTWRITEBYTECODE=1``).  It prints medians, the ratios to the import baseline, and with
``--importtime`` the largest import costs (``python -X importtime``) of this
project's modules and of the third-party packages, on both command paths.

* :func:`first_frame`: a mission file to its first frame handed to a bus, in this
  process (interpreter start and imports excluded): parse the TOML, plan, IK, limit
  check (``session.load_source``, as ``omnistream stream`` does), the native adapter
  on a CAN transport, open python-can's ``virtual`` bus, the ``Streamer`` (it encodes
  every frame of the table, the end-of-table ramp and the STOP ticks), then
  ``run()`` up to the moment the first tick reaches the transport's send hook (which
  includes the loop's garbage collection and its first deadline, one period after the
  start).  The stream is stopped right after that first frame.
* :func:`frames_memory`: what the table's frames hold once built, by tracemalloc
  (numpy's buffers included), as one array of raw ``struct can_frame`` records (the
  adapter's ticks) and, as the baseline in the same run, as one ``can.Message`` per
  frame (how the frames were held before).
"""

from __future__ import annotations

import gc
import sys
import time
import tracemalloc
import uuid
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_common as bc  # noqa: E402  (puts this tree on sys.path)

import numpy as np  # noqa: E402

import firmware_protocol as fp  # noqa: E402
from streamer.loop import Streamer  # noqa: E402
from streamer.protocols.native import NativeAdapter  # noqa: E402
from streamer.session import load_source  # noqa: E402
from streamer.transport import CanTransport  # noqa: E402


class _FirstFrame(CanTransport):
    """python-can's virtual bus that notes when the first tick arrives, then asks for a stop."""

    first_ns: int | None = None
    streamer: Streamer | None = None

    def _send_tick(self, frames: Any) -> None:
        if self.first_ns is None:
            super()._send_tick(frames)
            self.first_ns = time.perf_counter_ns()
            if self.streamer is not None:
                self.streamer.request_stop()
            return
        super()._send_tick(frames)


STAGES = ("load_s", "open_s", "encode_s", "loop_s")


def first_frame(path: str | Path, rate_hz: float | None = None) -> dict[str, Any]:
    """From reading ``path`` to the first frame sent on a virtual bus: ``first_frame_s``, the
    table's ``rows`` and the stages (parse + plan + IK + limits, open the bus, the Streamer's
    encoding, the loop up to its first send)."""
    gc.collect()  # the previous run's garbage is not this run's work
    stamps = [time.perf_counter_ns()]
    table, stream = load_source(str(path), rate_hz=rate_hz, protocol="native", base_id=None)
    stamps.append(time.perf_counter_ns())
    adapter = NativeAdapter(table, "can", stream)
    transport = _FirstFrame(interface="virtual", channel=f"bench-first-frame-{uuid.uuid4().hex[:8]}")
    with transport:
        stamps.append(time.perf_counter_ns())
        streamer = Streamer(transport, adapter, rate_hz=table.rate_hz,
                            max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2)
        stamps.append(time.perf_counter_ns())
        transport.streamer = streamer
        result = streamer.run()
    if transport.first_ns is None or result.error is not None:
        raise SystemExit(f"bench_planner: the first-frame stream failed: {result.error}")
    stamps.append(transport.first_ns)
    out: dict[str, Any] = {"rows": int(table.rows), "first_frame_s": (stamps[-1] - stamps[0]) * 1e-9}
    out.update({name: (b - a) * 1e-9 for name, a, b in zip(STAGES, stamps, stamps[1:])})
    return out


def message_ticks(table: Any) -> list[tuple[Any, ...]]:
    """The baseline: every frame of the table as a ``can.Message`` (one object per frame)."""
    import can
    flags = np.full(table.rows, int(fp.Flag.ENABLE), dtype=np.uint8)
    flags[-1] |= int(fp.Flag.LAST)
    frames = fp.encode_can_ticks(table.payload_lsb(), 0, flags, base_id=table.stream.base_id)
    data = frames.data
    ids, dlcs = frames.arbitration_ids, frames.dlcs
    return [tuple(can.Message(arbitration_id=ids[j], data=data[r, j, :dlcs[j]].tobytes(),
                              is_extended_id=False, check=False) for j in range(len(ids)))
            for r in range(table.rows)]


def record_ticks(table: Any) -> Any:
    """The adapter's ticks: one array of raw ``struct can_frame`` records."""
    return NativeAdapter(table, "can", table.stream).table_ticks()


def held_bytes(build: Callable[[], Any]) -> tuple[int, int, float]:
    """(bytes still allocated while the result is held, peak while building, build seconds)."""
    gc.collect()
    tracemalloc.start()
    try:
        t0_ns = time.perf_counter_ns()
        result = build()
        seconds = (time.perf_counter_ns() - t0_ns) * 1e-9
        held, peak = tracemalloc.get_traced_memory()
        del result
    finally:
        tracemalloc.stop()
    return held, peak, seconds


def frames_memory(table: Any, with_messages: bool) -> dict[str, Any]:
    """Frames memory of ``table``: raw records, and ``can.Message`` objects if ``with_messages``."""
    held, peak, _ = held_bytes(lambda: record_ticks(table))
    out: dict[str, Any] = {"frames_bytes": held, "frames_peak_bytes": peak,
                           "messages_bytes": None}
    if with_messages:
        out["messages_bytes"], _, _ = held_bytes(lambda: message_ticks(table))
    return out


# --------------------------------------------------------------------------- whole processes

MISSION = "streamer/examples/table3.toml"
BASELINE = "import numpy, can, serial"
FIRST_FRAME_FD_ENV = "OMNI_BENCH_FIRST_FRAME_FD"
# run in the child before the command: the first frame handed to any transport writes its
# CLOCK_MONOTONIC stamp to the pipe (the handshake's send or a tick's); nothing else changes
HOOK = f"""
import os, sys, time
import streamer.transport.base as _b
_fd = int(os.environ.pop({FIRST_FRAME_FD_ENV!r}))
def _mark():
    global _fd
    if _fd >= 0:
        os.write(_fd, str(time.perf_counter_ns()).encode())
        os.close(_fd)
        _fd = -1
def _wrap(name):
    inner = getattr(_b.Transport, name)
    def first(self, *args):
        _mark()
        return inner(self, *args)
    setattr(_b.Transport, name, first)
_wrap("send_tick")
_wrap("send")
from streamer.cli import main
sys.argv[0] = "omnistream"
sys.exit(main())
"""
FIRST_FRAME_TIMEOUT_S = 60.0
CHILD_ENV: dict[str, str] = {}  # set by main(): the children's bytecode cache


def child_env(**extra: str) -> dict[str, str]:
    import os
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX")}
    return {**env, **CHILD_ENV, **extra}


def _command(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "streamer", *args]


def time_to_exit_s(cmd: list[str], tree: Path = bc.REPO) -> float:
    """Wall time from the spawn of ``cmd`` (in ``tree``) to its exit (it must exit 0)."""
    import subprocess
    t0_ns = time.perf_counter_ns()
    proc = subprocess.run(cmd, cwd=tree, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          timeout=300, env=child_env())
    elapsed_s = (time.perf_counter_ns() - t0_ns) * 1e-9
    if proc.returncode != 0:
        raise SystemExit(f"bench_firstframe: {' '.join(cmd)} exited {proc.returncode}: "
                         f"{proc.stderr.decode(errors='replace').strip()[-300:]}")
    return elapsed_s


def time_to_first_frame_s(args: list[str], *, python_flags: tuple[str, ...] = (),
                          stderr: Any = None, tree: Path = bc.REPO) -> float:
    """Wall time from the spawn of ``omnistream ARGS`` to its first frame (the child's stamp);
    then SIGINT (it stops safely and exits), SIGKILL if it lingers.  With ``stderr`` (a file),
    SIGKILL at once: nothing after the first frame is counted (``-X importtime``)."""
    import os
    import signal
    import subprocess
    read_fd, write_fd = os.pipe()
    env = child_env(**{FIRST_FRAME_FD_ENV: str(write_fd)})
    t0_ns = time.perf_counter_ns()
    proc = subprocess.Popen([sys.executable, *python_flags, "-c", HOOK, *args], cwd=tree, env=env,
                            pass_fds=(write_fd,), stdout=subprocess.DEVNULL,
                            stderr=stderr if stderr is not None else subprocess.DEVNULL)
    os.close(write_fd)
    try:
        stamp = b""
        with os.fdopen(read_fd, "rb") as pipe:
            stamp = pipe.read()  # the child closes its end after the stamp (or dies)
        if not stamp:
            raise SystemExit(f"bench_firstframe: omnistream {' '.join(args)} sent no frame "
                             f"(exit {proc.wait(FIRST_FRAME_TIMEOUT_S)})")
        proc.send_signal(signal.SIGKILL if stderr is not None else signal.SIGINT)
        proc.wait(FIRST_FRAME_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return (int(stamp) - t0_ns) * 1e-9


PROCESS_CASES = ("python", "import_baseline", "plan", "stream_first_frame")


def process_cases(out_npz: str, other: Path | None = None) -> dict[str, Callable[[], float]]:
    """The timed cases of one round, in the order they run; with ``other`` (another checkout of
    the project) its plan and stream too, as ``plan@other`` and ``stream_first_frame@other``."""
    cases: dict[str, Callable[[], float]] = {
        "python": lambda: time_to_exit_s([sys.executable, "-c", "pass"]),
        "import_baseline": lambda: time_to_exit_s([sys.executable, "-c", BASELINE])}
    for suffix, tree in [("", bc.REPO)] + ([("@other", other)] if other is not None else []):
        cases["plan" + suffix] = lambda tree=tree: time_to_exit_s(
            _command(["plan", MISSION, "-o", out_npz]), tree)
        cases["stream_first_frame" + suffix] = lambda tree=tree: time_to_first_frame_s(
            ["stream", MISSION, "--dry-run"], tree=tree)
    return cases


def run_processes(repeats: int, other: Path | None = None) -> dict[str, Any]:
    """Every case once per round, ``repeats`` rounds: medians, min and max in s, and the ratios
    of the medians to the import baseline."""
    import tempfile
    with tempfile.TemporaryDirectory(prefix="bench_firstframe.") as tmp:
        cases = process_cases(str(Path(tmp) / "t.npz"), other)
        for fn in cases.values():  # once untimed: page cache and bytecode caches warm
            fn()
        times: dict[str, list[float]] = {name: [] for name in cases}
        for _ in range(max(1, repeats)):
            for name, fn in cases.items():
                times[name].append(fn())
    out: dict[str, Any] = {name: {"median_s": bc.median(v), "min_s": min(v), "max_s": max(v),
                                  "runs_s": v} for name, v in times.items()}
    base = out["import_baseline"]["median_s"]
    out["ratios"] = {f"{name}_over_import": out[name]["median_s"] / base
                     for name in cases if name != "import_baseline"}
    return out


def parse_importtime(text: str) -> list[tuple[str, int, int]]:
    """(module, self us, cumulative us) of each ``-X importtime`` line."""
    rows = []
    for line in text.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        self_us, cumulative_us, name = (part.strip() for part in line[len("import time:"):].split("|"))
        rows.append((name, int(self_us), int(cumulative_us)))
    return rows


def import_costs(repeats: int) -> dict[str, Any]:
    """The import costs of the plan command and of the stream command up to its first frame:
    the total, this project's share, and the largest modules (median self time of ``repeats``)."""
    import subprocess
    import tempfile
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="bench_importtime.") as tmp:
        log = Path(tmp) / "importtime.txt"
        for case in ("plan", "stream_first_frame"):
            per_module: dict[str, list[int]] = {}
            for _ in range(max(1, repeats)):
                with open(log, "wb") as fh:
                    if case == "plan":
                        subprocess.run([sys.executable, "-X", "importtime", "-m", "streamer", "plan",
                                        MISSION, "-o", str(Path(tmp) / "t.npz")], cwd=bc.REPO,
                                       stdout=subprocess.DEVNULL, stderr=fh, timeout=300, check=True,
                                       env=child_env())
                    else:
                        time_to_first_frame_s(["stream", MISSION, "--dry-run"],
                                              python_flags=("-X", "importtime"), stderr=fh)
                for name, self_us, _ in parse_importtime(log.read_text()):
                    per_module.setdefault(name, []).append(self_us)
            out[case] = summarize_imports({m: bc.median(v) for m, v in per_module.items()})
    return out


OURS = ("streamer", "firmware_protocol")


def summarize_imports(self_us: dict[str, float], top: int = 15) -> dict[str, Any]:
    """Totals, this project's share, the largest of our modules, the largest packages."""
    total = sum(self_us.values())
    ours = {m: v for m, v in self_us.items() if m.split(".")[0] in OURS}
    packages: dict[str, float] = {}
    for m, v in self_us.items():
        packages[m.split(".")[0]] = packages.get(m.split(".")[0], 0.0) + v
    return {"total_ms": total / 1e3, "ours_ms": sum(ours.values()) / 1e3,
            "ours_share": sum(ours.values()) / total if total else 0.0,
            "modules": len(self_us), "our_modules": sorted(ours),
            "top_ours_ms": sorted(((m, v / 1e3) for m, v in ours.items()), key=lambda x: -x[1])[:top],
            "top_packages_ms": sorted(((m, v / 1e3) for m, v in packages.items()),
                                      key=lambda x: -x[1])[:top]}


def print_processes(res: dict[str, Any]) -> None:
    names = [n for n in res if n != "ratios"]
    rows = [[name, res[name]["median_s"] * 1e3, res[name]["min_s"] * 1e3, res[name]["max_s"] * 1e3,
             res["ratios"].get(f"{name}_over_import", 1.0 if name == "import_baseline" else None)]
            for name in names]
    print(bc.format_table(["process", "median_ms", "min_ms", "max_ms", "over_import"], rows))
    print(f"import_baseline = python -c {BASELINE!r}; plan = omnistream plan {MISSION} -o T.npz (to "
          f"exit); stream_first_frame = omnistream stream {MISSION} --dry-run to its first frame; "
          "@other: the same in the --other checkout")


def print_imports(costs: dict[str, Any]) -> None:
    for case, c in costs.items():
        print(f"\n{case}: {c['modules']} modules imported, {c['total_ms']:.1f} ms of import bodies, "
              f"this project's {c['ours_ms']:.1f} ms ({c['ours_share'] * 100:.0f} %), "
              f"{len(c['our_modules'])} of its modules")
        print(bc.format_table(["our module", "self_ms"], c["top_ours_ms"]))
        print(bc.format_table(["package", "self_ms"], c["top_packages_ms"]))


def main(argv: list[str] | None = None) -> int:
    import argparse
    import os
    p = argparse.ArgumentParser(description="Whole processes: plan and stream to the first frame "
                                            "against the import baseline, interleaved")
    p.add_argument("--repeats", type=int, default=7, help="rounds (default %(default)d)")
    p.add_argument("--importtime", action="store_true", help="also list the import costs")
    p.add_argument("--other", type=Path, metavar="DIR",
                   help="also time another checkout of the project (e.g. the commit before), "
                        "interleaved in the same rounds")
    p.add_argument("--no-bytecode-cache", action="store_true",
                   help="compile every module from source each time (PYTHONDONTWRITEBYTECODE=1)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = p.parse_args(argv)
    head = bc.header("bench_firstframe")
    import tempfile
    with tempfile.TemporaryDirectory(prefix="bench_pycache.") as cache:
        CHILD_ENV.update({"PYTHONDONTWRITEBYTECODE": "1"} if args.no_bytecode_cache
                         else {"PYTHONPYCACHEPREFIX": cache})
        res = run_processes(args.repeats, args.other.resolve() if args.other else None)
        print_processes(res)
        costs = import_costs(3) if args.importtime else None
    if costs:
        print_imports(costs)
    print("bytecode cache: " + ("none (every module compiled from source)" if args.no_bytecode_cache
                                else "yes (a temporary PYTHONPYCACHEPREFIX)"))
    print(f"load average {head['machine']['loadavg_start'][0]:.2f} at the start, "
          f"{os.getloadavg()[0]:.2f} at the end")
    if args.json:
        bc.write_json(args.json, {**head, "argv": sys.argv[1:] if argv is None else argv,
                                  "repeats": args.repeats, "processes": res, "imports": costs,
                                  "bytecode_cache": not args.no_bytecode_cache,
                                  "loadavg_end": list(os.getloadavg())})
    return 0


if __name__ == "__main__":
    sys.exit(main())
