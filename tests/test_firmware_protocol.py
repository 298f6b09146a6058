"""Protocol 2.0 framing of the servo emulator, checked against the SDK's own routines."""
from __future__ import annotations

import random

import dynamixel_sdk as dxl
import pytest

from stringfold.firmware_sim.protocol import (
    BROADCAST_ID,
    FastSegment,
    Instruction,
    PacketParser,
    build_fast_reply,
    build_instruction,
    build_status,
    crc16,
    fast_reply_length,
    parse_status,
    reply_order,
    stuff,
    unstuff,
)


def test_crc_vector_and_sdk_agree():
    assert build_instruction(1, Instruction.PING) == bytes.fromhex("FFFFFD0001030001194E")
    ph = dxl.PacketHandler(2.0)
    rng = random.Random(1)
    for n in (0, 1, 7, 300):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert crc16(data) == ph.updateCRC(0, list(data), n)
    # running CRC equals the CRC of the concatenation
    assert crc16(b"\x01\x02\x03", crc16(b"\xff\xff")) == crc16(b"\xff\xff\x01\x02\x03")


@pytest.mark.parametrize("params", [
    bytes([116, 0, 0xFF, 0xFF, 0xFD, 0x00]),
    bytes([116, 0, 0xFF, 0xFF, 0xFD, 0xFD]),
    bytes([0xFF, 0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD]),
    bytes(range(250, 256)) * 3,
])
def test_stuffing_matches_sdk_and_round_trips(params):
    ph = dxl.PacketHandler(2.0)
    body = bytes([Instruction.WRITE]) + params
    raw = [0xFF, 0xFF, 0xFD, 0x00, 1, (len(body) + 2) & 0xFF, (len(body) + 2) >> 8] + list(body) + [0, 0]
    sdk = bytes(ph.addStuffing(raw))
    ours = build_instruction(1, Instruction.WRITE, params)
    assert ours[:-2] == sdk[:-2]  # same bytes and LEN (the SDK adds the CRC later)
    assert unstuff(stuff(body)) == body
    pk = PacketParser().feed(ours)
    assert len(pk) == 1 and pk[0].crc_ok and pk[0].params == params


def test_parser_resyncs_on_garbage_and_split_input():
    a = build_instruction(1, Instruction.READ, bytes([132, 0, 4, 0]))
    b = build_instruction(2, Instruction.PING)
    stream = b"\x00\xff\x13\xff\xff\xfd" + a + b"\xff\xff" + b
    parser = PacketParser()
    got = []
    for i in range(0, len(stream), 3):  # arrives in small pieces
        got += parser.feed(stream[i:i + 3])
    assert [(p.servo_id, p.instruction) for p in got] == [(1, Instruction.READ),
                                                          (2, Instruction.PING)]
    assert all(p.crc_ok for p in got)
    assert parser.garbage_bytes > 0 and parser.pending == 0


def test_parser_reports_crc_error_and_skips_status_packets():
    bad = bytearray(build_instruction(3, Instruction.PING))
    bad[-1] ^= 0x55
    parser = PacketParser()
    got = parser.feed(bytes(build_status(1, 0, b"\x01")) + bytes(bad))
    assert len(got) == 1 and got[0].servo_id == 3 and not got[0].crc_ok
    assert parser.crc_errors == 1


def test_parser_drops_impossible_length_and_keeps_going():
    junk = b"\xff\xff\xfd\x00\x01\xff\x7f"  # LEN 32767: impossible
    good = build_instruction(1, Instruction.PING)
    assert [p.servo_id for p in PacketParser().feed(junk + good)] == [1]


def test_status_round_trip_with_stuffing():
    data = bytes([0xFF, 0xFF, 0xFD, 0x00])
    st, rest = parse_status(build_status(7, 0x80 | 4, data) + b"\x01")
    assert st.servo_id == 7 and st.error == 0x84 and st.params == data and st.crc_ok
    assert rest == b"\x01"


def test_fast_reply_layout_running_crc_and_sdk_parse():
    segs = [FastSegment(1, 0, bytes([1, 2, 3, 4])), FastSegment(2, 0x80, bytes([0xFF, 0xFF, 0xFD, 0]))]
    pk = build_fast_reply(segs)
    length = pk[5] | pk[6] << 8
    assert pk[4] == BROADCAST_ID and pk[7] == 0x55 and length == fast_reply_length([4, 4])
    assert len(pk) == 7 + length
    # each segment's CRC is the running CRC from the first byte through its data
    first_end = 8 + 2 + 4
    assert pk[first_end] | pk[first_end + 1] << 8 == crc16(pk[:first_end])
    assert pk[-2] | pk[-1] << 8 == crc16(pk[:-2])  # the last one is the packet CRC
    assert b"\xff\xff\xfd\x00\xfd" not in pk[7:]  # not stuffed
    # announced longer than sent: a truncated packet
    short = build_fast_reply(segs[:1], fast_reply_length([4, 4]))
    assert (short[5] | short[6] << 8) == length and len(short) < 7 + length


def test_reply_order():
    p = PacketParser().feed(build_instruction(BROADCAST_ID, Instruction.SYNC_READ,
                                              bytes([132, 0, 4, 0, 3, 1, 2])))[0]
    assert reply_order(p) == [3, 1, 2]
    p = PacketParser().feed(build_instruction(BROADCAST_ID, Instruction.BULK_READ,
                                              bytes([4, 132, 0, 4, 0, 2, 64, 0, 1, 0])))[0]
    assert reply_order(p) == [4, 2]
    p = PacketParser().feed(build_instruction(1, Instruction.PING))[0]
    assert reply_order(p) is None
