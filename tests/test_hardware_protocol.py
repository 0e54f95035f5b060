"""Hardware protocol (round trips, golden bytes, every rejection), safety filter and the
link/safety config checks. No sockets, no MuJoCo."""

import math
import random
import struct
import zlib

import pytest

from peg_torchrl.robot.config import LinkConfig, SafetyConfig
from peg_torchrl.robot.protocol import (
    COMMAND_SIZE,
    STATE_SIZE,
    ZERO6,
    Command,
    ControllerState,
    Mode,
    PacketError,
    PacketType,
    State,
    Status,
    decode,
    encode,
    encode_command,
    encode_state,
)
from peg_torchrl.robot.safety import SafetyFilter, SafetyStop

# The golden packets of docs/protocol.md.
GOLDEN_RUN = bytes.fromhex(
    "5045474801018400070000000000000015cd5b07000000000300000000000000000000000000e03f000000000000d0bf"
    "00000000000024c07b14ae47e17a843f7b14ae47e17a94bf000000000000000000000000000000000000000000000000"
    "00000000000000000000000000000000000000000000000000000000000000006b8310b8")
GOLDEN_STATE = bytes.fromhex(
    "504547480102d4000900000007000000050000000000000015cd5b070000000004000000010000001027000000000000"
    "002d3101000000009a9999999999b93f9a9999999999c9bf000000000000e03f000000000000f03f00000000000000c0"
    "0000000000000000000000000000000000000000000000000000000000002440000000000000000000000000000000000000"
    "000000000000000000000000e03f000000000000d0bf00000000000024c07b14ae47e17a843f7b14ae47e17a94bf00000000"
    "00000000000000000000f83f5ee5d0f6")
RUN = Command(seq=7, mode=Mode.RUN, wrench=(0.5, -0.25, -10.0, 0.01, -0.02, 0.0), t_send_ns=123456789)
STATE = State(seq=9, echo_seq=7, state=ControllerState.RUNNING, status=Status.LIMIT_HIT,
              pose=(0.1, -0.2, 0.5, 1.0, -2.0, 0.0), wrench=(0.0, 0.0, 10.0, 0.0, 0.0, 0.0),
              applied_wrench=(0.5, -0.25, -10.0, 0.01, -0.02, 0.0), period_us=10000, time_ns=20_000_000,
              t_send_ns=5, t_echo_ns=123456789, penetration_um=1.5)


def test_golden_bytes():
    assert encode_command(RUN) == GOLDEN_RUN
    assert encode_state(STATE) == GOLDEN_STATE
    assert decode(GOLDEN_RUN) == RUN and decode(GOLDEN_STATE) == STATE
    assert len(GOLDEN_RUN) == COMMAND_SIZE == 132 and len(GOLDEN_STATE) == STATE_SIZE == 212


def test_layout_matches_the_spec_offsets():
    b = GOLDEN_RUN
    assert b[0:4] == b"PEGH" and b[4] == 1 and b[5] == PacketType.COMMAND
    assert struct.unpack_from("<H", b, 6)[0] == 132
    assert struct.unpack_from("<I", b, 8)[0] == 7  # seq
    assert struct.unpack_from("<Q", b, 16)[0] == 123456789  # t_send_ns
    assert b[24] == Mode.RUN
    assert struct.unpack_from("<6d", b, 32) == RUN.wrench
    assert struct.unpack_from("<6d", b, 80) == ZERO6
    assert struct.unpack_from("<I", b, 128)[0] == zlib.crc32(b[:128])
    s = GOLDEN_STATE
    assert struct.unpack_from("<I", s, 12)[0] == 7  # echo_seq
    assert struct.unpack_from("<Q", s, 24)[0] == 123456789  # t_echo_ns
    assert s[32] == ControllerState.RUNNING and struct.unpack_from("<I", s, 36)[0] == Status.LIMIT_HIT
    assert struct.unpack_from("<I", s, 40)[0] == 10000
    assert struct.unpack_from("<6d", s, 56) == STATE.pose
    assert struct.unpack_from("<6d", s, 104) == STATE.wrench
    assert struct.unpack_from("<6d", s, 152) == STATE.applied_wrench
    assert struct.unpack_from("<d", s, 200)[0] == 1.5
    assert struct.unpack_from("<I", s, 208)[0] == zlib.crc32(s[:208])


def test_round_trips_of_random_packets():
    rng = random.Random(0)
    for _ in range(300):
        vec = tuple(rng.uniform(-1e3, 1e3) for _ in range(6))
        c = Command(rng.randrange(2**32), rng.choice(list(Mode)), vec, vec[::-1], rng.randrange(2**64))
        assert decode(encode(c)) == c
        s = State(rng.randrange(2**32), rng.randrange(2**32), rng.choice(list(ControllerState)),
                  Status(rng.randrange(64)), vec, vec, vec, rng.randrange(2**32), rng.randrange(2**64),
                  rng.randrange(2**64), rng.randrange(2**64), rng.uniform(0, 10))
        assert decode(encode(s)) == s


def _resealed(data: bytes, offset: int, fmt: str, value) -> bytes:
    b = bytearray(data)
    struct.pack_into(fmt, b, offset, value)
    struct.pack_into("<I", b, len(b) - 4, zlib.crc32(bytes(b[:-4])))
    return bytes(b)


@pytest.mark.parametrize("data, reason", [
    (b"", "short"),
    (GOLDEN_RUN[:20], "short"),
    (b"XXXX" + GOLDEN_RUN[4:], "magic"),
    (_resealed(GOLDEN_RUN, 4, "<B", 2), "version"),
    (_resealed(GOLDEN_RUN, 5, "<B", 9), "type"),
    (GOLDEN_RUN[:-1], "length"),
    (GOLDEN_RUN + b"\0", "length"),
    (_resealed(GOLDEN_RUN, 6, "<H", 131), "length"),
    (GOLDEN_RUN[:-4] + b"\0\0\0\0", "crc"),
    (GOLDEN_RUN[:40] + bytes([GOLDEN_RUN[40] ^ 1]) + GOLDEN_RUN[41:], "crc"),
    (_resealed(GOLDEN_RUN, 24, "<B", 99), "value"),  # unknown mode
    (_resealed(GOLDEN_RUN, 32, "<d", math.nan), "value"),
    (_resealed(GOLDEN_RUN, 40, "<d", math.inf), "value"),
    (_resealed(GOLDEN_STATE, 32, "<B", 42), "value"),  # unknown controller state
    (_resealed(GOLDEN_STATE, 36, "<I", 1 << 20), "value"),  # unknown status bit
])
def test_bad_packets_are_refused_with_a_reason(data, reason):
    with pytest.raises(PacketError) as info:
        decode(data)
    assert info.value.reason == reason


def test_expected_type_is_enforced():
    with pytest.raises(PacketError, match="packet type 1 is invalid") as info:
        decode(GOLDEN_RUN, expect=PacketType.STATE)
    assert info.value.reason == "type"
    assert decode(GOLDEN_STATE, expect=PacketType.STATE) == STATE


def test_fuzzed_bytes_only_ever_raise_packet_error():
    rng = random.Random(1)
    outcomes = {"ok": 0}
    for i in range(10_000):
        kind = i % 4
        if kind == 0:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
        elif kind == 1:
            data = GOLDEN_STATE[: rng.randrange(len(GOLDEN_STATE))]
        elif kind == 2:  # one flipped bit
            data = bytearray(GOLDEN_STATE)
            j = rng.randrange(len(data))
            data[j] ^= 1 << rng.randrange(8)
            data = bytes(data)
        else:  # random body behind a valid header, resealed: reaches the value checks
            body = bytearray(GOLDEN_RUN)
            for j in range(24, 128):
                body[j] = rng.randrange(256)
            struct.pack_into("<I", body, 128, zlib.crc32(bytes(body[:128])))
            data = bytes(body)
        try:
            decode(data)
            outcomes["ok"] += 1
        except PacketError as e:
            outcomes[e.reason] = outcomes.get(e.reason, 0) + 1
    assert outcomes["crc"] > 2000 and outcomes["length"] > 2000 and outcomes["value"] > 0
    assert outcomes["ok"] < 2500  # only resealed random bodies can pass


def test_command_fields_are_checked_at_construction():
    with pytest.raises(ValueError, match="wrench=.*expected 6 numbers"):
        Command(1, Mode.RUN, (1.0, 2.0))
    with pytest.raises(ValueError):
        Command(1, 77)


# --- config ---------------------------------------------------------------------------------


def test_a_limit_above_the_robot_maximum_is_refused():
    with pytest.raises(ValueError, match=r"safety.max_down_force_n=150.*robot_max_force_n=78.45.*refused"):
        SafetyConfig(max_down_force_n=150.0)
    with pytest.raises(ValueError, match=r"safety.max_torque_nm=8.*robot_max_torque_nm=5"):
        SafetyConfig(max_torque_nm=8.0)
    SafetyConfig(max_torque_nm=8.0, robot_max_torque_nm=10.0)


@pytest.mark.parametrize("field, value", [("robot_max_force_n", 1e9), ("robot_max_force_n", 100.0),
                                          ("robot_max_torque_nm", 17.0)])
def test_robot_maxima_are_bounded_by_the_gp8_rated_values(field, value):
    from peg_torchrl.emulator import EmulatorConfig
    from peg_torchrl.robot.config import GP8_RATED_FORCE_N, GP8_RATED_TORQUE_NM

    rated = GP8_RATED_FORCE_N if field == "robot_max_force_n" else GP8_RATED_TORQUE_NM
    with pytest.raises(ValueError, match=rf"safety.{field}={value!r} is invalid: expected .*{rated:g}.*GP8"):
        SafetyConfig(**{field: value})
    with pytest.raises(ValueError, match=rf"{field}={value!r} is invalid: expected .*{rated:g}.*GP8"):
        EmulatorConfig(**{field: value})


def test_workspace_and_signs_of_the_limits_are_checked():
    with pytest.raises(ValueError, match="safety.workspace_z_min_mm"):
        SafetyConfig(workspace_z_min_mm=30.0)
    with pytest.raises(ValueError, match="safety.max_lateral_force_n=-1"):
        SafetyConfig(max_lateral_force_n=-1.0)


def test_link_config_checks():
    with pytest.raises(ValueError, match="link.bind_host='localhost' is invalid: expected an IPv4"):
        LinkConfig(bind_host="localhost")
    with pytest.raises(ValueError, match="link.watchdog_periods=0"):
        LinkConfig(watchdog_periods=0)
    with pytest.raises(ValueError, match="link.bind_port=70000"):
        LinkConfig(bind_port=70000)
    with pytest.raises(ValueError, match="link.reply_timeout_s=0"):
        LinkConfig(reply_timeout_s=0.0)


# --- safety filter ------------------------------------------------------------------------------

POSE0 = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


def test_clamp_to_limits_and_rate_limit(caplog):
    f = SafetyFilter(SafetyConfig(max_down_force_n=12.0, max_up_force_n=4.0, max_lateral_force_n=2.0,
                                  max_torque_nm=0.1, max_force_rate_n_per_s=1000.0), 0.01)
    f.reset()
    with caplog.at_level("DEBUG", logger="peg_torchrl.hardware.safety"):
        out = f((30.0, -30.0, -120.0, 1.0, -1.0, 0.05), POSE0, ZERO6)
    # clamped to (2, -2, -12, 0.1, -0.1, 0.05), then at most 10 N per 10 ms from zero, then
    # the lateral force scaled to its 2 N norm
    r = 2.0 / 2 ** 0.5
    assert out == pytest.approx([r, -r, -10.0, 0.1, -0.1, 0.05])
    out = f((30.0, -30.0, -120.0, 1.0, -1.0, 0.05), POSE0, ZERO6)
    assert out[2] == pytest.approx(-12.0)
    out = f((0.0, 0.0, 50.0, 0.0, 0.0, 0.0), POSE0, ZERO6)
    assert out[2] == pytest.approx(-2.0)  # the rate limit on the way back too
    assert f.counts["clamp_Fz"] == 3 and f.counts["rate_Fz"] == 2 and f.counts["clamp_Mx"] == 2
    assert f.counts["clamp_lateral"] == 2
    assert any("Fz -120 clamped to -12" in r.getMessage() for r in caplog.records)
    assert any(r.levelname == "WARNING" for r in caplog.records)  # the first of each kind
    assert max(f.max_abs_sent[:3]) <= 12.0


def test_within_limits_passes_unchanged():
    f = SafetyFilter(SafetyConfig(), 0.01)
    w = (0.0, 0.0, -10.0, 0.03, -0.02, 0.01)
    assert f(w, POSE0, (0.0, 0.0, 9.0, 0.0, 0.0, 0.0)) == list(w)
    assert f((0.0, 0.0, 3.0, 0.0, 0.0, 0.0), POSE0, ZERO6) == [0.0, 0.0, 3.0, 0.0, 0.0, 0.0]
    assert not f.counts


def test_workspace_face_zeroes_outward_force_and_beyond_margin_stops(caplog):
    limits = SafetyConfig(workspace_xy_mm=2.0, workspace_z_max_mm=5.0, workspace_stop_margin_mm=1.0)
    f = SafetyFilter(limits, 0.01)
    on_face = (2.1, 0.0, 5.2, 0.0, 0.0, 0.0)
    out = f((1.0, 1.0, 3.0, 0.0, 0.0, 0.0), on_face, ZERO6)
    assert out[0] == 0.0 and out[1] == 1.0 and out[2] == 0.0
    out = f((-1.0, 0.0, -3.0, 0.0, 0.0, 0.0), on_face, ZERO6)  # inward is allowed
    assert out[0] == -1.0 and out[2] == -3.0
    with caplog.at_level("ERROR"), pytest.raises(SafetyStop, match="outside the workspace box") as info:
        f(ZERO6, (3.5, 0.0, 1.0, 0.0, 0.0, 0.0), ZERO6)
    assert info.value.reason == "workspace" and f.counts["stop_workspace"] == 1
    assert any("SAFE-STOP" in r.getMessage() for r in caplog.records)


def test_measured_force_and_torque_limits_stop():
    f = SafetyFilter(SafetyConfig(max_measured_force_n=30.0, max_measured_torque_nm=1.0), 0.01)
    with pytest.raises(SafetyStop, match=r"force 31.00 N is above the limit max_measured_force_n=30"):
        f(ZERO6, POSE0, (0.0, 0.0, 31.0, 0.0, 0.0, 0.0))
    with pytest.raises(SafetyStop, match="measured torque"):
        f(ZERO6, POSE0, (0.0, 0.0, 0.0, 1.5, 0.0, 0.0))
    with pytest.raises(SafetyStop):
        f(ZERO6, POSE0, (math.nan, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert f.stats()["stops"] == {"measured_force": 2, "measured_torque": 1}


def test_the_controllers_reply_is_checked_against_what_was_sent():
    f = SafetyFilter(SafetyConfig(), 0.01)
    sent = (0.0, 0.0, -10.0, 0.0, 0.0, 0.0)
    f.check_reply(sent, (0.0, 0.0, -10.2, 0.0, 0.0, 0.01), limit_hit=False)  # within tolerance
    with pytest.raises(SafetyStop, match=r"applied Fz -100 where -10 was sent \(tolerance 0.5\)"):
        f.check_reply(sent, (0.0, 0.0, -100.0, 0.0, 0.0, 0.0), limit_hit=False)
    with pytest.raises(SafetyStop, match="applied Mx"):
        f.check_reply(sent, (0.0, 0.0, -10.0, math.nan, 0.0, 0.0), limit_hit=False)
    with pytest.raises(SafetyStop, match="LIMIT_HIT"):
        f.check_reply(sent, sent, limit_hit=True)
    assert f.stats()["stops"] == {"applied_wrench": 2, "controller_limit": 1}


def test_reset_targets_and_start_distributions_against_the_workspace():
    c = SafetyConfig()
    assert c.pose_outside((1.0, -1.0, 1.0, 2.0, 2.0, 0.0)) is None
    assert "workspace_xy_mm" in c.pose_outside((-130.0, 119.0, 500.0, 0.0, 0.0, 0.0))
    assert "workspace_z_max_mm" in c.pose_outside((0.0, 0.0, 500.0, 0.0, 0.0, 0.0))
    assert "finite" in c.pose_outside((math.inf, 0.0, 1.0, 0.0, 0.0, 0.0))
    c.check_start_distribution(1.0, 1.0)
    with pytest.raises(ValueError, match="task.start.xy_range_mm=1000000.0 is invalid"):
        c.check_start_distribution(1e6, 1.0)
    with pytest.raises(ValueError, match="task.start.height_mm=500.0 is invalid"):
        c.check_start_distribution(1.0, 500.0)


def test_non_finite_wrench_is_refused():
    f = SafetyFilter(SafetyConfig(), 0.01)
    with pytest.raises(ValueError, match="expected 6 finite numbers"):
        f((math.nan, 0, 0, 0, 0, 0), POSE0, ZERO6)
    with pytest.raises(ValueError):
        f((1.0, 2.0), POSE0, ZERO6)
