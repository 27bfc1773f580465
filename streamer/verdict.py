"""How a stream went, and its exit code, from one place: what the firmware confirmed, what the host saw.

* :func:`exit_code_of`: 1 when the stream failed (``result.error``: a transport or deadline
  error, the firmware's restart, silence, trip, underrun, or a LAST row it never confirmed)
  or the ``--log`` failed; 128 + N after a stop signal; else 0.
* :class:`Account`: what confirms the rows applied: the firmware's STATUS counts (its ROWS,
  FAULTS and BUFFER pages after the stop), a dry run's simulated firmware, or nothing (a
  protocol or a ``--no-handshake`` stream whose firmware reports nothing: "unconfirmed").
* :func:`judge`: the verdict.  ``ok`` only when the exit code is 0 and the account confirms
  every row of the table applied, none held, rejected or lost, no trip, and nothing else went
  wrong on the host's side; ``failed`` whenever the exit code is not 0; ``degraded``
  otherwise, each cause named with what would help.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .loopstats import StreamStats

BUS_LOAD_LIMIT = 0.5  # above this a bus has little room for retransmissions and other nodes
POSE_LIMIT_MM = 1.0   # a dry run's pose further than this from the plan is degraded


@dataclass(frozen=True)
class Account:
    """What confirms the rows applied: ``source`` (``firmware``, ``simulated firmware``, or '' for
    nothing), the rows of the table, those the source says it applied (None: unknown), what it
    says went wrong, and why nothing confirms (``unconfirmed``)."""

    source: str
    rows: int
    applied: int | None = None
    problems: tuple[str, ...] = ()
    unconfirmed: str | None = None

    @property
    def confirmed(self) -> bool:
        return (bool(self.source) and self.unconfirmed is None and not self.problems
                and self.applied == self.rows)


@dataclass(frozen=True)
class Verdict:
    """``ok``, ``degraded`` or ``failed``, with the reasons and what would help."""

    word: str
    reasons: tuple[str, ...]
    suggestions: tuple[str, ...]
    code: int = 0
    confirmed: str = ""  # what the ok rests on

    @property
    def ok(self) -> bool:
        return self.word == "ok"

    def line(self) -> str:
        if self.ok:
            return f"verdict        ok: {self.confirmed}"
        head = f"verdict        {self.word}" + (f" (exit {self.code})" if self.code else "")
        helps = f" (would help: {', '.join(self.suggestions)})" if self.suggestions else ""
        return f"{head}: {'; '.join(self.reasons)}{helps}"


def exit_code_of(error: BaseException | None, log_error: str | None, signals: tuple[int, ...],
                 signal_code: Any) -> int:
    """The exit code of a stream: 1 failed (its error, a failed log), 128 + N stopped by a signal,
    else 0.  ``signal_code(signum)`` maps a signal to its code."""
    if error is not None or log_error:
        return 1
    if signals:
        return int(signal_code(signals[0]))
    return 0


def judge(stats: StreamStats, account: Account, *, code: int, failure: str | None,
          sim: Any = None, realtime: bool = False, link_fix: str | None = None) -> Verdict:
    """The verdict of a stream that ended with exit code ``code`` (``failure``: why, in a few
    words, when it is not 0)."""
    reasons: list[str] = []
    suggestions: list[str] = []

    def suggest(*items: str) -> None:
        suggestions.extend(i for i in items if i not in suggestions)

    host_fixes = ([] if realtime else ["--realtime"]) + ["a lower rate (--rate)",
                                                         "buffered playback (--mode buffered)"]
    if stats.skipped_rows:
        longest_ms = stats.max_skip_run * 1000.0 / stats.rate_hz
        reasons.append(f"{stats.skipped_rows} rows skipped (longest run {stats.max_skip_run} "
                       f"rows, {longest_ms:.0f} ms)")
        suggest(*host_fixes)
    _firmware_reasons(account, sim, reasons, suggest, host_fixes)
    if stats.bus_load is not None and stats.bus_load > BUS_LOAD_LIMIT:
        reasons.append(f"bus load {stats.bus_load * 100:.0f} % (above {BUS_LOAD_LIMIT * 100:.0f} %)")
        suggest(*([link_fix] if link_fix else []), "a lower rate (--rate)")
    if code != 0:
        return Verdict("failed", (failure or f"exit {code}",) + tuple(reasons), tuple(suggestions), code)
    if reasons or not account.confirmed:
        return Verdict("degraded", tuple(reasons) or ("not confirmed",), tuple(suggestions), code)
    return Verdict("ok", (), (), code, confirmed=f"the {account.source} confirmed every row applied "
                   f"({account.applied} of {account.rows}), none held, rejected or lost")


def _firmware_reasons(account: Account, sim: Any, reasons: list[str], suggest: Any,
                      host_fixes: list[str]) -> None:
    """What the account (and a dry run's pose) adds to the reasons."""
    if account.unconfirmed is not None:
        reasons.append(f"unconfirmed: {account.unconfirmed}")
        suggest("a firmware of protocol 3 with the handshake (it reports what it applied)")
        return
    reasons.extend(account.problems)
    if any("watchdog" in p or "held" in p for p in account.problems):
        suggest(*host_fixes)
    if account.applied is not None and account.applied != account.rows:
        reasons.append(f"the {account.source} applied {account.applied} of the {account.rows} rows")
    pose = getattr(sim, "pose_error_mm", None)
    if pose is not None and pose > POSE_LIMIT_MM:
        reasons.append(f"pose error {pose:.2f} mm at the stop (above {POSE_LIMIT_MM:g} mm)")


# ------------------------------------------------------------------ accounts


def firmware_account(summary: Any, rows: int, *, buffered: Any = None,
                     baseline: bool | None = None) -> Account:
    """The account of the firmware's STATUS pages (a :class:`~streamer.statusreader.FirmwareSummary`);
    ``buffered`` the report of a ring the firmware played, buffered rows or segments (its end
    confirmed played: ``last_confirmed``, named by ``end_what``), ``baseline`` whether the counts had their
    baseline before the first row.  The firmware's ``applied`` counts table rows only: a live safe
    stop's ramp rows carry STOP, which ramps the output out, and are never applied."""
    if summary is None or summary.pages == 0:
        return Account("", rows, unconfirmed="no STATUS page came from the firmware")
    problems = []
    if not summary.final:
        problems.append("the firmware's counts after the stop did not come")
    if baseline is False:
        problems.append("the firmware's counts began after the first row")
    if buffered is not None and not buffered.last_confirmed:
        problems.append(f"{getattr(buffered, 'end_what', 'the LAST row')} was not confirmed played")
    named = (("holes", "rows held (holes)"), ("underruns", "underruns"),
             ("watchdog_trips", "firmware watchdog trips"), ("rx_errors", "frames or rows rejected"),
             ("crc_errors", "CRC errors"),
             ("overwritten", "rows overwritten in their firmware tick (two in one: one never applied)"))
    problems += [_count(getattr(summary, k), what) for k, what in named if getattr(summary, k)]
    if buffered is not None and buffered.last_confirmed and summary.watchdog_trips:
        problems.append("the firmware's watchdog ramped it out after the LAST row: the STOP came late")
    return Account("firmware", rows, applied=summary.applied, problems=tuple(problems))


def sim_account(sim: Any, rows: int) -> Account:
    """The account of a dry run's simulated firmware (a :class:`~streamer.sim.SimReport`)."""
    seq = np.asarray(sim.applied_seq)
    table_rows = int((seq < rows).sum())
    problems = []
    if not sim.rows_in_order:
        problems.append("the simulated firmware took rows out of order")
    named = (("holes", "rows held (holes)"), ("underruns", "underruns"),
             ("watchdog_trips", "simulated firmware watchdog trips"),
             ("rejected_frames", "frames rejected"))
    problems += [_count(getattr(sim, k), what) for k, what in named if getattr(sim, k)]
    return Account("simulated firmware", rows, applied=table_rows, problems=tuple(problems))


def unconfirmed_account(rows: int, why: str) -> Account:
    return Account("", rows, unconfirmed=why)


def account_of(play: Any, reader: Any, handshake: Any, sim: Any, protocol: str) -> Account:
    """What confirms the rows of a :class:`~streamer.players.PlayResult` applied: a dry run's
    simulated firmware, the firmware's pages (``reader``, after a ``handshake``), or nothing."""
    rows = play.result.rows
    if sim is not None:
        return sim_account(sim, rows)
    if reader is None:
        return unconfirmed_account(rows, f"{protocol} controllers report no rows applied")
    if handshake is None:
        return unconfirmed_account(rows, "no handshake (--no-handshake): the firmware was not "
                                   "asked to report what it applied")
    watch = reader.watch
    ahead = play.buffered if play.buffered is not None else play.segments  # a ring the firmware plays
    return firmware_account(reader.summary(stopped_ns(play.result)), rows, buffered=ahead,
                            baseline=watch.baseline if watch is not None else None)


def stopped_ns(result: Any) -> int:
    """When a stream's safe stop began: its first ramp or STOP frame (now, if none went out)."""
    for rec in (result.ramp, result.stop):
        if rec.count:
            return int(rec.sent_ns[0])
    return time.perf_counter_ns()


def _count(n: int, what: str) -> str:
    return f"{n} {what}"


# ------------------------------------------------------------------ the session's outcome


def session_outcome(session: Any) -> tuple[int, Verdict]:
    """(exit code, verdict) of a :class:`~streamer.session.SessionResult`: the one place both are
    computed, so ``verdict ok`` never comes with another exit code than 0."""
    from .safestop import signal_exit_code
    res = session.result
    code = exit_code_of(res.error, session.log_error, session.signals, signal_exit_code)
    account = session.account or unconfirmed_account(res.rows, "nothing reports what was applied")
    return code, judge(session.stats, account, code=code, failure=failure_text(session),
                       sim=session.sim, realtime=any(g.ok for g in session.realtime),
                       link_fix=session.link_fix)


def failure_text(session: Any) -> str | None:
    """Why a stream failed, in a few words (its error's first clause), or None."""
    import signal
    from .errors import DeadlineError, FirmwareError, TransportError
    err = session.result.error
    if err is not None:
        head = first_clause(str(err))
        if isinstance(err, TransportError):
            return f"the link failed ({head})"
        if isinstance(err, DeadlineError):
            return "the deadline policy stopped it"
        return head if isinstance(err, FirmwareError) else f"internal error ({type(err).__name__})"
    if session.log_error:
        return "the --log file could not be written"
    if session.signals:
        return f"interrupted by {signal.Signals(session.signals[0]).name}"
    return None


def first_clause(text: str) -> str:
    """``text`` up to its first ``": "`` outside parentheses."""
    depth = 0
    for i, ch in enumerate(text):
        depth += (ch == "(") - (ch == ")")
        if depth == 0 and text.startswith(": ", i):
            return text[:i]
    return text
