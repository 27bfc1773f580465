"""CANopen CiA 402 velocity drives (CONTROLLERS.md): RPDO1 target velocity per node, then SYNC.

The frames come from the ``canopen`` package's own machinery, captured instead
of sent: a ``canopen.Network`` subclass whose ``send_message`` records (the hook
canopen documents for custom backends) builds the NMT start, the SYNC, and the
RPDO of each node from a CiA 402 object dictionary (0x60FF target velocity,
INTEGER32, mapped alone on RPDO1, COB-ID ``rpdo_cob_id_base + node``).  The
per-row PDO payloads are then encoded with numpy at the offset and length that
canopen's PDO map reports, so the loop still only indexes ``can.Message``s.

Start: NMT start of each node; 0x6060 modes of operation (csv = 9, pv = 3) by
expedited SDO download; controlword 0x6040 = 0x06 (shutdown), 0x07 (switch on),
0x0F (enable operation), each followed by ``state_delay_s`` of zero-velocity
PDO + SYNC ticks.  Stop: zero velocity + SYNC and controlword 0x02 (quick stop)
or 0x00 (disable voltage), repeated.  With ``heartbeat_node_id`` set, a
heartbeat (0x700 + id, state operational) goes out every ``heartbeat_period_s``
so the drives' heartbeat consumers (0x1016) can watch the stream.  ``[stream.canopen]``:
:class:`CanopenConfig`.  With ``feedback_rate_hz`` > 0 the drives' TPDOs carrying 0x606C
velocity actual value (COB-ID ``feedback_cob_id_base + node``, 0x606C at byte
``feedback_offset``) are read back (the registry's ``feedback``: :func:`feedback_source`)
and counted in the bus load.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from ..errors import InputError
from ..protocolconf.common import MAX_FEEDBACK_RATE_HZ, can_bitrate, delay_s
from ..safestop import StopCause
from ..tableview import StreamTable
from ..tomltable import TomlTable
from .base import STOP_REPEATS, Tick
from .controller import ControllerAdapter, array_ticks, message, motor_revps

if TYPE_CHECKING:
    from ..feedback.readers import FeedbackSource

CONTROLWORD = 0x6040
MODES_OF_OPERATION = 0x6060
TARGET_VELOCITY = 0x60FF
RPDO1_COMMUNICATION, RPDO1_MAPPING = 0x1400, 0x1600
OPERATION_MODES = {"csv": 9, "pv": 3}  # cyclic synchronous velocity, profile velocity
CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION = 0x06, 0x07, 0x0F
CW_END = {"quick_stop": 0x02, "disable": 0x00}
SYNCHRONOUS_EVERY_SYNC = 1  # RPDO transmission type: applied at the next SYNC
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
TPDO_DLC = 8  # the load assumes a full TPDO (the drive's mapping may be shorter)
_NEW_KEY = {"table_omit_default": True}  # added after tables were written: absent = default


def import_canopen() -> Any:
    """The ``canopen`` package.  Raises :class:`InputError` (exit 2) if it is not installed."""
    try:
        import canopen
    except ImportError as err:
        raise InputError("needs the canopen package, which is not installed",
                         source="{protocol} canopen",
                         fix="pip install 'omnistream[canopen]' (or pip install canopen)") from err
    return canopen


def drive_object_dictionary(canopen: Any) -> Any:
    """The objects of a CiA 402 velocity drive this adapter writes, as a canopen dictionary."""
    od_mod = canopen.objectdictionary
    od = od_mod.ObjectDictionary()

    def variable(name: str, index: int, subindex: int, data_type: int) -> Any:
        var = od_mod.ODVariable(name, index, subindex)
        var.data_type, var.access_type, var.default = data_type, "rw", 0
        return var

    od.add_object(variable("Controlword", CONTROLWORD, 0, od_mod.UNSIGNED16))
    od.add_object(variable("Modes of operation", MODES_OF_OPERATION, 0, od_mod.INTEGER8))
    od.add_object(variable("Target velocity", TARGET_VELOCITY, 0, od_mod.INTEGER32))
    com = od_mod.ODRecord("RPDO 1 communication parameter", RPDO1_COMMUNICATION)
    for sub, name, dtype in ((0, "Highest sub-index supported", od_mod.UNSIGNED8),
                             (1, "COB-ID used by RPDO", od_mod.UNSIGNED32),
                             (2, "Transmission type", od_mod.UNSIGNED8)):
        com.add_member(variable(name, RPDO1_COMMUNICATION, sub, dtype))
    od.add_object(com)
    mapping = od_mod.ODRecord("RPDO 1 mapping parameter", RPDO1_MAPPING)
    mapping.add_member(variable("Number of mapped objects", RPDO1_MAPPING, 0, od_mod.UNSIGNED8))
    for sub in range(1, 9):
        mapping.add_member(variable(f"Mapped object {sub}", RPDO1_MAPPING, sub, od_mod.UNSIGNED32))
    od.add_object(mapping)
    return od


def capture_network(canopen: Any) -> Any:
    """A ``canopen.Network`` that records ``(can_id, data)`` instead of sending."""

    class CaptureNetwork(canopen.Network):
        def __init__(self) -> None:
            super().__init__()
            self.frames: list[tuple[int, bytes]] = []

        def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
            self.frames.append((int(can_id), bytes(data)))

        def take(self) -> list[tuple[int, bytes]]:
            frames, self.frames = self.frames, []
            return frames

    return CaptureNetwork()


@dataclass(frozen=True)
class CanopenConfig:
    """``[stream.canopen]``: CiA 402 velocity over CANopen (streamer/protocols/CONTROLLERS.md)."""

    node_ids: tuple[int, ...] = ()          # default: wheel i -> node i + 1
    velocity_unit: str = "rpm"              # rpm | counts_per_s
    counts_per_rev: int = 4096
    rpdo_cob_id_base: int = 0x200
    sync_id: int = 0x080
    operation_mode: str = "csv"             # csv (9) | pv (3) | none: 0x6060 written at the start
    end_state: str = "quick_stop"           # quick_stop | disable | none
    state_delay_s: float = 0.02             # ticks between controlword steps
    heartbeat_node_id: int = 0              # our heartbeat producer id (0: no heartbeat)
    heartbeat_period_s: float = 0.05
    bitrate: int = 500_000                  # assumed when the bus does not report its bit rate
    # TPDO with 0x606C per node and second (0: not sent; read back and counted in the load)
    feedback_rate_hz: float = field(default=0.0, metadata=_NEW_KEY)
    feedback_cob_id_base: int = field(default=0x180, metadata=_NEW_KEY)  # TPDO1: 0x180 + node
    feedback_offset: int = field(default=2, metadata=_NEW_KEY)  # 0x606C after the statusword


def parse(t: TomlTable) -> CanopenConfig:
    """Read ``[stream.canopen]``; raises MissionError naming the key and the fix."""
    d = CanopenConfig()  # the defaults
    # CiA 301 heartbeat times are u16 ms
    period_s = t.number("heartbeat_period_s", d.heartbeat_period_s, positive=True, unit="s",
                        max_abs=65.535)
    cfg = CanopenConfig(node_ids=t.int_list("node_ids", lo=1, hi=127),
                        velocity_unit=t.choice("velocity_unit", ("rpm", "counts_per_s"), d.velocity_unit),
                        counts_per_rev=t.integer("counts_per_rev", d.counts_per_rev, lo=1, hi=2**24),
                        rpdo_cob_id_base=t.integer("rpdo_cob_id_base", d.rpdo_cob_id_base, lo=0x180, hi=0x57F),
                        sync_id=t.integer("sync_id", d.sync_id, lo=0x001, hi=0x7FF),
                        operation_mode=t.choice("operation_mode", ("csv", "pv", "none"), d.operation_mode),
                        end_state=t.choice("end_state", ("quick_stop", "disable", "none"), d.end_state),
                        state_delay_s=delay_s(t, "state_delay_s", d.state_delay_s),
                        heartbeat_node_id=t.integer("heartbeat_node_id", d.heartbeat_node_id, lo=0,
                                                    hi=127),
                        heartbeat_period_s=period_s,
                        bitrate=can_bitrate(t, d.bitrate),
                        feedback_rate_hz=t.number("feedback_rate_hz", d.feedback_rate_hz,
                                                  nonneg=True, unit="Hz",
                                                  max_abs=MAX_FEEDBACK_RATE_HZ),
                        feedback_cob_id_base=t.integer("feedback_cob_id_base",
                                                       d.feedback_cob_id_base, lo=0x180, hi=0x57F),
                        feedback_offset=t.integer("feedback_offset", d.feedback_offset, lo=0,
                                                  hi=4))
    t.finish()
    return cfg


class CanopenAdapter(ControllerAdapter):
    """CiA 402 velocity: RPDO1 (0x60FF) per node, then SYNC, every tick."""

    name = "canopen"

    def __init__(self, table: StreamTable, transport_kind: str, stream: Any) -> None:
        super().__init__(table, transport_kind, stream)
        self.node_ids = self.wheel_ids()
        self._co = import_canopen()
        self._net = capture_network(self._co)
        self._od = drive_object_dictionary(self._co)
        self.nodes = [self._remote_node(node_id) for node_id in self.node_ids]
        self.rpdo_ids = [int(node.rpdo[1].cob_id) for node in self.nodes]
        self._check_ids()
        velocity = self.nodes[0].rpdo[1]["Target velocity"]
        self.pdo_len = self.nodes[0].rpdo[1].length // 8
        self.velocity_offset = velocity.offset // 8
        self._net.sync.cob_id = self.config.sync_id
        self._net.sync.transmit()
        (sync_id, sync_data), = self._net.take()
        self._sync = message(sync_id, sync_data)

    def _remote_node(self, node_id: int) -> Any:
        node = self._co.RemoteNode(node_id, self._od)
        self._net.add_node(node)
        pdo = node.rpdo[1]
        pdo.clear()
        pdo.add_variable(TARGET_VELOCITY)
        pdo.cob_id = self.config.rpdo_cob_id_base + node_id
        pdo.trans_type = SYNCHRONOUS_EVERY_SYNC
        pdo.enabled = True
        return node

    def _check_ids(self) -> None:
        sync_id = self.config.sync_id
        if sync_id in self.rpdo_ids:
            raise self.input_error("sync_id", f"0x{sync_id:03X} is also an RPDO COB-ID",
                                   "use the CANopen default sync_id = 0x080")
        if max(self.rpdo_ids) > 0x7FF:
            raise self.input_error("rpdo_cob_id_base", "puts an RPDO COB-ID above 0x7FF",
                                   "use the CiA 301 default rpdo_cob_id_base = 0x200")
        tpdo_ids = {self.config.feedback_cob_id_base + node for node in self.node_ids}
        if tpdo_ids & (set(self.rpdo_ids) | {sync_id}):
            raise self.input_error("feedback_cob_id_base", "puts a TPDO COB-ID on an RPDO or the "
                                   "SYNC", "use the CiA 301 default feedback_cob_id_base = 0x180")

    # ------------------------------------------------------------ encoding

    def velocity_units(self, wheel_radps: np.ndarray) -> np.ndarray:
        """rad/s at the wheel (m, n) -> 0x60FF values (m, n) int32 (rpm or counts/s at the motor)."""
        revps = motor_revps(self, wheel_radps)
        per_rev = 60.0 if self.config.velocity_unit == "rpm" else float(self.config.counts_per_rev)
        return np.clip(np.rint(revps * per_rev), INT32_MIN, INT32_MAX).astype(np.int32)

    def canopen_pdo(self, wheel: int, value: int) -> tuple[int, bytes]:
        """The RPDO frame canopen itself builds for ``value`` on ``wheel``'s node (a cross-check)."""
        pdo = self.nodes[wheel].rpdo[1]
        pdo["Target velocity"].raw = int(value)
        pdo.transmit()
        (frame,) = self._net.take()
        return frame

    def sdo_download(self, wheel: int, index: int, value: int) -> Any:
        """Expedited SDO download request writing ``value`` to object ``index``:0 of ``wheel``'s node."""
        constants = self._co.sdo.constants
        node = self.nodes[wheel]
        data = self._od[index].encode_raw(value)
        command = (constants.REQUEST_DOWNLOAD | constants.EXPEDITED | constants.SIZE_SPECIFIED
                   | ((4 - len(data)) << 2))
        payload = constants.SDO_STRUCT.pack(command, index, 0) + data.ljust(4, b"\0")
        return message(node.sdo.rx_cobid, payload)

    def _heartbeat(self) -> Any:
        state = {v: k for k, v in self._co.nmt.NMT_STATES.items()}["OPERATIONAL"]
        return message(0x700 + self.config.heartbeat_node_id, bytes([state]))

    def _with_heartbeat(self, ticks: list[Tick]) -> list[Tick]:
        if not self.config.heartbeat_node_id:
            return ticks
        every = max(1, int(round(self.config.heartbeat_period_s * self.rate_hz)))
        beat = (self._heartbeat(),)
        return [tick + beat if i % every == 0 else tick for i, tick in enumerate(ticks)]

    def _pdo_ticks(self, wheel_radps: np.ndarray) -> list[Tick]:
        values = np.ascontiguousarray(self.velocity_units(wheel_radps), dtype="<i4")
        data = np.zeros(values.shape + (self.pdo_len,), dtype=np.uint8)
        off = self.velocity_offset
        data[..., off:off + 4] = values.view(np.uint8).reshape(values.shape + (4,))
        return array_ticks(self.rpdo_ids, data, trailer=(self._sync,))

    # ------------------------------------------------------------ frames

    def _zero_tick(self) -> Tick:
        return self._pdo_ticks(np.zeros((1, self.table.n_wheels)))[0]

    def _each_node(self, index: int, value: int) -> Tick:
        """Zero velocity + SYNC, then an SDO write of ``value`` to ``index`` on every node."""
        return self._zero_tick() + tuple(self.sdo_download(w, index, value)
                                         for w in range(len(self.nodes)))

    def start_ticks(self) -> list[Tick]:
        for node in self.nodes:
            node.nmt.state = "OPERATIONAL"
        nmt = tuple(message(can_id, data) for can_id, data in self._net.take())
        settle = [self._zero_tick()] * self.ticks_for(self.config.state_delay_s)
        ticks: list[Tick] = [nmt] + settle
        mode = self.config.operation_mode
        if mode != "none":
            ticks += [self._each_node(MODES_OF_OPERATION, OPERATION_MODES[mode])] + settle
        for word in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION):
            ticks += [self._each_node(CONTROLWORD, word)] + settle
        return self._with_heartbeat(ticks)

    def table_ticks(self) -> Sequence[Tick]:
        return self._with_heartbeat(self._pdo_ticks(self.table.wheel_radps))

    def ramp_ticks(self, from_row: int, ramp_wheel_radps: np.ndarray) -> list[Tick]:
        return self._with_heartbeat(self._pdo_ticks(ramp_wheel_radps))

    def stop_ticks(self, cause: StopCause, from_row: int, ramp_len: int) -> list[Tick]:
        end = self.config.end_state
        tick = self._zero_tick() if end == "none" else self._each_node(CONTROLWORD, CW_END[end])
        return self._with_heartbeat([tick] * STOP_REPEATS)

    # ------------------------------------------------------------ load

    def tick_dlcs(self) -> tuple[int, ...]:
        return (self.pdo_len,) * self.table.n_wheels + (len(self._sync.data),)

    def feedback_dlcs_hz(self) -> Sequence[tuple[int, float]]:
        cfg = self.config
        frames = [(TPDO_DLC, cfg.feedback_rate_hz * self.table.n_wheels)]
        if cfg.heartbeat_node_id:
            frames.append((1, 1.0 / cfg.heartbeat_period_s))
        return tuple(frames)


def feedback_source(adapter: CanopenAdapter) -> FeedbackSource:
    """The registry's read-back slot: 0x606C of each drive's TPDO in rad/s at the wheel
    (expected while ``feedback_rate_hz`` > 0)."""
    from ..feedback.readers import Cia402Reader, FeedbackSource
    from ..feedback.units import cia402_conversion
    robot, cfg = adapter.table.robot, adapter.config
    conversion = cia402_conversion(cfg.velocity_unit, cfg.counts_per_rev, robot.gear_ratio,
                                   robot.directions)
    reader = Cia402Reader(conversion, adapter.node_ids, cob_id_base=cfg.feedback_cob_id_base,
                          offset=cfg.feedback_offset)
    return FeedbackSource("canopen TPDO 0x606C", frames=reader,
                          samples_per_s=cfg.feedback_rate_hz * adapter.table.n_wheels,
                          expected=cfg.feedback_rate_hz > 0)
