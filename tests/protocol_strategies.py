"""Hypothesis strategies for the multiplexed native-protocol values (CONTROL opcodes, STATUS pages),
shared by the CAN, serial and DBC tests."""

from __future__ import annotations

from hypothesis import strategies as st

from firmware_protocol import (ConfigResult, ControlClear, ControlConfigA, ControlConfigB, ControlHold,
                               ControlPlay, ControlSession, ErrorFlag, Mode, ReceiverState, StatusBuffer,
                               StatusClock, StatusCounters, StatusEchoA, StatusEchoB, StatusFaults, StatusFlag,
                               StatusLink, StatusRows, StatusState)

u8 = st.integers(0, 255)
u16 = st.integers(0, 65535)
u32 = st.integers(0, 2**32 - 1)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
states = st.sampled_from(list(ReceiverState))

control_values = st.one_of(
    st.builds(ControlConfigA, u8, u8, st.sampled_from(list(Mode)), u32),
    st.builds(ControlConfigB, u8, u16, f32),
    st.builds(ControlPlay), st.builds(ControlHold), st.builds(ControlClear, u16),
    st.builds(ControlSession, u8, u16),
)
status_values = st.one_of(
    st.builds(StatusState, states, u8.map(StatusFlag), st.integers(0, 31).map(ErrorFlag), u16, u16),
    st.builds(StatusBuffer, states, u16, u16, u16),
    st.builds(StatusEchoA, u8, u8, st.integers(0, 7).map(Mode), u32),
    st.builds(StatusEchoB, u8.map(ConfigResult), u16, f32),
    st.builds(StatusCounters, u8, u16, u16, u16),
    st.builds(StatusClock, states, u16, u32),
    st.builds(StatusFaults, states, u16, u16, u16),
    st.builds(StatusLink, states, u16, u16, u16),
    st.builds(StatusRows, states, u16, u16, u16),
)
