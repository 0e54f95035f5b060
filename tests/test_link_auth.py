"""The optional pre-shared key (docs/protocol.md, Authentication): tags on every command,
checked by the emulated controller through real sockets on loopback; key files; the
golden authenticated packet; both ends refusing a disagreement about the key."""

import hashlib
import hmac
import os
import socket
import struct
import time
import zlib
from pathlib import Path

import pytest

from peg_torchrl.emulator import EmulatorConfig, RobotEmulator
from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.robot import ControllerLink, ControllerRefused, LinkConfig
from peg_torchrl.robot.auth import TAG_SIZE, command_tag, load_key, parse_key, tag_valid
from peg_torchrl.robot.protocol import (
    COMMAND_AUTH_SIZE,
    COMMAND_SIZE,
    Command,
    ControllerState,
    Mode,
    PacketError,
    Status,
    decode,
    encode_command,
)

KEY_HEX = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f"
KEY = bytes.fromhex(KEY_HEX)
LOOSE = dict(realtime=False, watchdog_periods=100, reply_timeout_s=0.5)
TASK = TaskConfig.from_overrides(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
START = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
#: The authenticated RUN of docs/protocol.md (seq 7, session 0x01020304, key KEY_HEX), as the
#: C tests read it.
GOLDEN_AUTH = next(bytes.fromhex(line.split()[1]) for line in
                   (Path(__file__).resolve().parents[1] / "controller" / "tests" / "golden_packets.txt")
                   .read_text().splitlines() if line.startswith("run_auth "))


def key_file(tmp_path, text=KEY_HEX, mode=0o600, name="link.key"):
    path = tmp_path / name
    path.write_text(text + "\n")
    os.chmod(path, mode)
    return str(path)


def test_an_authenticated_command_is_148_bytes_with_the_tag_before_the_crc():
    cmd = Command(seq=7, mode=Mode.RUN, wrench=(0.5, -0.25, -10.0, 0.01, -0.02, 0.0), t_send_ns=123456789)
    data = encode_command(cmd, KEY, session=0x01020304)
    assert len(data) == COMMAND_AUTH_SIZE == COMMAND_SIZE + TAG_SIZE == 148
    assert data == GOLDEN_AUTH
    assert data[6] == 148 and data[25] == 1  # the length field, the flags byte
    # the tag: HMAC-SHA256 over the session (u32 LE) and bytes 0..127, first 16 bytes
    tag = hmac.new(KEY, struct.pack("<I", 0x01020304) + data[:128], hashlib.sha256).digest()[:16]
    assert data[128:144] == tag == command_tag(KEY, 0x01020304, data[:128])
    assert data[144:] == struct.pack("<I", zlib.crc32(data[:144]))
    back = decode(data)
    assert back.tagged and back.seq == 7 and back.wrench == cmd.wrench
    assert tag_valid(KEY, 0x01020304, data)
    assert not tag_valid(KEY, 0x01020305, data)  # another session
    assert not tag_valid(bytes(32), 0x01020304, data)  # another key
    assert not decode(encode_command(cmd)).tagged


@pytest.mark.parametrize("edit, reason", [
    (lambda d: d[:25] + b"\x00" + d[26:], "crc"),  # flags cleared, CRC not renewed
    (lambda d: d[:-20] + d[-4:], "length"),  # tag cut out
])
def test_a_damaged_authenticated_command_is_dropped_by_reason(edit, reason):
    data = encode_command(Command(seq=3, mode=Mode.HOLD), KEY, 9)
    with pytest.raises(PacketError) as e:
        decode(edit(data))
    assert e.value.reason == reason


def test_flags_that_disagree_with_the_size_are_refused():
    data = bytearray(encode_command(Command(seq=3, mode=Mode.HOLD)))
    data[25] = 1  # says "tagged" in a 132-byte command
    data[-4:] = struct.pack("<I", zlib.crc32(bytes(data[:-4])))
    with pytest.raises(PacketError) as e:
        decode(bytes(data))
    assert e.value.reason == "value" and "flags" in str(e.value)


def test_key_files(tmp_path):
    assert load_key(key_file(tmp_path)) == KEY
    with pytest.raises(ValueError, match=r"open to group or others \(mode 0644\); make it private"):
        load_key(key_file(tmp_path, mode=0o644, name="open.key"))
    with pytest.raises(ValueError, match="a key of 8 bytes is invalid: expected 16 to 64 bytes"):
        load_key(key_file(tmp_path, text="00" * 8, name="short.key"))
    with pytest.raises(ValueError, match="expected hexadecimal digits only"):
        parse_key("not a key at all, not hex")
    with pytest.raises(ValueError, match="auth_key_file='/nonexistent/link.key' is invalid: cannot read"):
        load_key("/nonexistent/link.key")
    with pytest.raises(ValueError, match="link.auth_key_file="):
        ControllerLink(config=LinkConfig(auth_key_file=str(tmp_path / "missing.key")))
    with pytest.raises(ValueError, match="expected a regular file"):
        load_key(str(tmp_path))


def emulator(tmp_path, keyed=True, **kw):
    cfg = EmulatorConfig(port=0, watchdog_periods=100,
                         auth_key_file=key_file(tmp_path, name="controller.key") if keyed else None, **kw)
    return RobotEmulator(TASK, cfg)


def link(port, key_path=None, **kw):
    return ControllerLink("127.0.0.1", port, 0.01, LinkConfig(**{**LOOSE, **kw}, auth_key_file=key_path))


def test_an_episode_over_an_authenticated_link(tmp_path):
    with emulator(tmp_path) as emu, link(emu.address[1], key_file(tmp_path)) as pc:
        st = pc.start()
        assert st.status & Status.AUTH_REQUIRED and st.session != 0 and pc.authenticated
        assert pc.exchange(Mode.RESET, start_pose=START).state == ControllerState.READY
        for _ in range(5):
            st = pc.exchange(Mode.RUN, (0.0, 0.0, -5.0, 0.0, 0.0, 0.0))
        assert st.state == ControllerState.RUNNING and st.session == emu.session
        assert emu.counts["auth_failed"] == 0 and emu.counts["run"] == 5


def test_a_pc_without_the_key_is_told_to_set_it(tmp_path):
    with emulator(tmp_path) as emu, link(emu.address[1]) as pc:
        with pytest.raises(ControllerRefused, match="takes only authenticated commands: set env.link.auth"):
            pc.start()
        assert emu.peer is None and emu.counts["auth_failed"] >= 1


def test_a_pc_with_another_key_is_refused(tmp_path):
    other = key_file(tmp_path, text="ff" * 32, name="other.key")
    with emulator(tmp_path) as emu, link(emu.address[1], other) as pc:
        with pytest.raises(ControllerRefused, match="refused the key in link.auth_key_file=.*different keys"):
            pc.start()
        assert emu.peer is None


def test_a_pc_with_a_key_refuses_a_controller_that_does_not_check_it(tmp_path):
    with emulator(tmp_path, keyed=False) as emu, link(emu.address[1], key_file(tmp_path)) as pc:
        with pytest.raises(ControllerRefused, match="does not check authenticated commands"):
            pc.start()


def test_forged_and_replayed_commands_are_dropped_and_a_safe_stop_needs_no_key(tmp_path):
    """From the owner's own address and port (a spoofer on the PC): an untagged RUN, a RUN
    with a wrong tag, and a RUN recorded in the previous session all move nothing and are
    counted; an untagged SAFE_STOP stops."""
    with emulator(tmp_path) as emu, link(emu.address[1], key_file(tmp_path)) as pc:
        pc.start()
        pc.exchange(Mode.RESET, start_pose=START)
        pc.exchange(Mode.RUN, (0.0, 0.0, -5.0, 0.0, 0.0, 0.0))
        old_session = emu.session
        recorded = encode_command(Command(seq=pc._seq + 50, mode=Mode.RUN, wrench=(0, 0, -100.0, 0, 0, 0)),
                                  KEY, old_session)
        pc.start()  # a new session: a new number
        assert emu.session != old_session
        pc.exchange(Mode.RESET, start_pose=START)
        sock = pc.sock  # the owner's own address and port
        push = (0, 0, -100.0, 0, 0, 0)
        forged = encode_command(Command(seq=pc._seq + 10, mode=Mode.RUN, wrench=push), bytes(32), emu.session)
        for data in (encode_command(Command(seq=pc._seq + 5, mode=Mode.RUN, wrench=push)), forged, recorded):
            sock.sendto(data, emu.address)
        deadline = time.monotonic() + 2
        while emu.counts["auth_failed"] < 3 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert emu.counts["auth_failed"] == 3 and emu.max_abs_applied[2] <= 5.0
        assert emu.state == ControllerState.READY
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.bind(("127.0.0.1", 0))
        raw.sendto(encode_command(Command(seq=1, mode=Mode.SAFE_STOP)), emu.address)
        raw.close()
        deadline = time.monotonic() + 2
        while emu.state != ControllerState.SAFE_STOPPED and time.monotonic() < deadline:
            time.sleep(0.005)
        assert emu.state == ControllerState.SAFE_STOPPED


def test_the_emulator_command_line_refuses_an_open_key_file(tmp_path, capsys):
    from peg_torchrl.emulator import main

    assert main(["port=0", f"auth_key_file={key_file(tmp_path, mode=0o640)}"]) == 1
    assert "open to group or others" in capsys.readouterr().err


def test_the_hardware_env_runs_an_episode_with_env_link_auth_key_file(tmp_path):
    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.envs.hardware import make_hardware_env

    with emulator(tmp_path) as emu:
        env = make_hardware_env(0, host="127.0.0.1", port=emu.address[1], task=TASK,
                                link={**LOOSE, "auth_key_file": key_file(tmp_path)})
        try:
            td = env.rollout(300, ScriptedExpert(seed=0).as_module(), break_when_any_done=True)
            assert bool(td["next", "terminated"][-1]) and env.base_env.link.authenticated
        finally:
            env.close()
        assert emu.counts["auth_failed"] == 0 and emu.counts["run"] == td.shape[0]
