"""The controller keys of the mission's [stream.odrive], [stream.vesc], [stream.canopen]:
defaults, every key read, bad values and unknown keys named by file and field,
and the keys of the mission's protocol surviving a table file round trip."""

from __future__ import annotations

import dataclasses

import pytest

from streamer.errors import MissionError
from streamer.mission import parse_mission
from streamer.protocols.cia402 import CanopenConfig
from streamer.protocols.odrive import OdriveConfig
from streamer.protocols.vesc import VescConfig
from tests.tablemaker import ROBOT_TOML
from tests.tools_support import require_module

SOURCE = "base.toml"


def mission(stream_toml: str):
    text = ROBOT_TOML.format(extra="") + "\n" + stream_toml
    return parse_mission(text.encode(), SOURCE)


def chosen(name: str, stream_toml: str = ""):
    """The config the StreamConfig keeps for a mission naming protocol ``name``."""
    return mission(f'[stream]\nprotocol = "{name}"\n' + stream_toml).stream.config


def test_defaults_without_any_controller_table():
    odrive, vesc, canopen = chosen("odrive"), chosen("vesc"), chosen("canopen")
    assert odrive == OdriveConfig() and vesc == VescConfig()
    assert canopen == CanopenConfig()
    assert (odrive.bitrate, vesc.bitrate, canopen.bitrate) == (250_000, 500_000, 500_000)
    assert odrive.node_ids == vesc.controller_ids == canopen.node_ids == ()
    assert mission("").stream.config is None  # native has no [stream.native] table


FULL = {
    "odrive": ("""[stream.odrive]
node_ids = [3, 1, 2]
start_state = "none"
end_state = "none"
set_controller_mode = false
state_delay_s = 0.2
bitrate = 1000000
heartbeat_rate_hz = 0
encoder_rate_hz = 50
listen = true
""", OdriveConfig(node_ids=(3, 1, 2), start_state="none", end_state="none",
                  set_controller_mode=False, state_delay_s=0.2, bitrate=1_000_000,
                  heartbeat_rate_hz=0.0, encoder_rate_hz=50.0, listen=True)),
    "vesc": ("""[stream.vesc]
controller_ids = [10, 11, 12]
pole_pairs = 14
end_state = "brake"
brake_current_a = 4.5
bitrate = 250000
status_rate_hz = 0
listen = true
""", VescConfig(controller_ids=(10, 11, 12), pole_pairs=14, end_state="brake",
                brake_current_a=4.5, bitrate=250_000, status_rate_hz=0.0, listen=True)),
    "canopen": ("""[stream.canopen]
node_ids = [5, 6, 7]
velocity_unit = "counts_per_s"
counts_per_rev = 8192
rpdo_cob_id_base = 0x300
sync_id = 0x081
operation_mode = "pv"
end_state = "disable"
state_delay_s = 0
heartbeat_node_id = 0x7F
heartbeat_period_s = 0.02
bitrate = 1000000
feedback_rate_hz = 100
feedback_cob_id_base = 0x280
feedback_offset = 0
""", CanopenConfig(node_ids=(5, 6, 7), velocity_unit="counts_per_s", counts_per_rev=8192,
                   rpdo_cob_id_base=0x300, sync_id=0x081, operation_mode="pv",
                   end_state="disable", state_delay_s=0.0, heartbeat_node_id=0x7F,
                   heartbeat_period_s=0.02, bitrate=1_000_000, feedback_rate_hz=100.0,
                   feedback_cob_id_base=0x280, feedback_offset=0)),
}


@pytest.mark.parametrize("name", sorted(FULL))
def test_every_key_is_read(name):
    toml, expected = FULL[name]
    assert mission(toml).protocols[name] == expected  # read (and checked) for a native mission too
    assert chosen(name, toml) == expected


@pytest.mark.parametrize("name", sorted(FULL))
def test_every_config_field_is_a_documented_key(name):
    # the TOML of FULL sets every field: a field added without a key fails here
    toml, expected = FULL[name]
    keys = {line.split("=")[0].strip() for line in toml.splitlines()[1:] if "=" in line}
    assert keys == {f.name for f in dataclasses.fields(expected)}


@pytest.mark.parametrize("name,toml,field", [
    ("odrive", "[stream.odrive]\nnode_id = [0, 1, 2]\n", "stream.odrive.node_id"),
    ("vesc", "[stream.vesc]\npolepairs = 7\n", "stream.vesc.polepairs"),
    ("canopen", "[stream.canopen]\nheartbeat = 5\n", "stream.canopen.heartbeat"),
])
def test_unknown_keys_are_errors(name, toml, field):
    with pytest.raises(MissionError) as err:
        mission(toml)
    text = str(err.value)
    assert text.startswith(f"{SOURCE}: {field}: unknown key") and "known keys" in text


@pytest.mark.parametrize("toml,field,needle", [
    ("[stream.odrive]\nbitrate = 2000000\n", "stream.odrive.bitrate", "10000..1000000"),
    ("[stream.odrive]\nbitrate = 5000\n", "stream.odrive.bitrate", "10000..1000000"),
    ("[stream.odrive]\nstate_delay_s = -1\n", "stream.odrive.state_delay_s", ">= 0"),
    ("[stream.odrive]\nstate_delay_s = 60\n", "stream.odrive.state_delay_s", "at most"),
    ("[stream.odrive]\nencoder_rate_hz = -5\n", "stream.odrive.encoder_rate_hz", ">= 0"),
    ("[stream.odrive]\nset_controller_mode = 1\n", "stream.odrive.set_controller_mode", "true or false"),
    ("[stream.vesc]\nlisten = \"yes\"\n", "stream.vesc.listen", "true or false"),
    ("[stream.odrive]\nnode_ids = [0, 64, 1]\n", "stream.odrive.node_ids", "0..63"),
    ("[stream.vesc]\nend_state = \"coast\"\n", "stream.vesc.end_state", "'release'"),
    ("[stream.vesc]\nend_state = \"brake\"\n", "stream.vesc.brake_current_a", "brake_current_a ="),
    ("[stream.vesc]\nbrake_current_a = -2\n", "stream.vesc.brake_current_a", ">= 0"),
    ("[stream.vesc]\nstatus_rate_hz = \"fast\"\n", "stream.vesc.status_rate_hz", "number"),
    ("[stream.vesc]\ncontroller_ids = [1, 1, 2]\n", "stream.vesc.controller_ids", "repeated"),
    ("[stream.canopen]\noperation_mode = \"csp\"\n", "stream.canopen.operation_mode", "'csv'"),
    ("[stream.canopen]\nend_state = \"off\"\n", "stream.canopen.end_state", "'quick_stop'"),
    ("[stream.canopen]\nheartbeat_node_id = 128\n", "stream.canopen.heartbeat_node_id", "0..127"),
    ("[stream.canopen]\nheartbeat_period_s = 0\n", "stream.canopen.heartbeat_period_s", "> 0"),
    ("[stream.canopen]\nnode_ids = [0, 1, 2]\n", "stream.canopen.node_ids", "1..127"),
])
def test_bad_values_name_the_field_and_the_fix(toml, field, needle):
    with pytest.raises(MissionError) as err:
        mission(toml)
    text = str(err.value)
    assert text.startswith(f"{SOURCE}: {field}: ") and "(fix: " in text and needle in text
    assert "\n" not in text


@pytest.mark.parametrize("name", sorted(FULL))
def test_controller_keys_survive_the_table_file(tmp_path, name):
    from streamer.table import SetpointTable
    from streamer.tablebuild import build_table
    toml = "\n".join(t for t, _ in FULL.values())
    m = mission(f'[stream]\nprotocol = "{name}"\n' + toml)
    table, _ = build_table(m, rate_hz=100.0)
    table.save(tmp_path / "t.npz")
    loaded = SetpointTable.load(tmp_path / "t.npz")
    assert loaded.stream.protocol == name and loaded.stream.config == FULL[name][1]


def test_one_registry_names_the_protocols_their_configs_and_adapters():
    import dataclasses

    from streamer.mission import StreamConfig
    from streamer.protocolconf import PROTOCOLS
    from streamer.protocols import adapter_class
    assert not {f.name for f in dataclasses.fields(StreamConfig)} & set(PROTOCOLS)  # no field each
    with_config = {name for name, entry in PROTOCOLS.items() if entry.config is not None}
    assert with_config == {name for name, entry in PROTOCOLS.items() if entry.parse is not None}
    assert with_config == set(FULL)
    for name in PROTOCOLS:
        if name == "canopen":
            require_module("canopen", "pip install '.[canopen]'")
        assert adapter_class(name).name == name
    for name in with_config:
        assert PROTOCOLS[name].default_config() == FULL[name][1].__class__()
