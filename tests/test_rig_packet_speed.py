"""The rig's stand-ins for the SDK's CRC and byte stuffing give the SDK's own results
(rig/packet_speed.py; MotorsBus puts them on its PacketHandler)."""
from __future__ import annotations

import random

import dynamixel_sdk as sdk

from stringfold.rig.packet_speed import crc16, skip_stuffing, table_update_crc


def test_the_crc_is_the_sdks_for_any_bytes_and_start():
    ph = sdk.PacketHandler(2.0)
    rnd = random.Random(7)
    for _ in range(200):
        data = [rnd.randrange(256) for _ in range(rnd.randrange(0, 90))]
        start = rnd.randrange(65536)
        n = rnd.randrange(0, len(data) + 1)
        assert table_update_crc(start, data, n) == ph.updateCRC(start, data, n)
        assert crc16(bytes(data[:n]), start) == ph.updateCRC(start, data, n)


def _packet(rnd, params):
    length = len(params) + 3  # instruction, parameters, CRC (2)
    return [0xFF, 0xFF, 0xFD, 0x00, rnd.randrange(253), length & 0xFF, length >> 8,
            0x83, *params, 0, 0] + [0] * 4


def test_stuffing_leaves_a_packet_as_the_sdks_does_with_or_without_ff_ff_fd():
    ph = sdk.PacketHandler(2.0)
    fast = skip_stuffing(sdk.PacketHandler(2.0).addStuffing)
    rnd = random.Random(3)
    stuffed = 0
    for k in range(300):
        params = [rnd.choice([0xFF, 0xFD, rnd.randrange(256)]) for _ in range(rnd.randrange(1, 40))]
        if k % 3 == 0:  # goal values whose bytes hold the header pattern
            at = rnd.randrange(len(params))
            params[at:at] = [0xFF, 0xFF, 0xFD]
        a, b = _packet(rnd, params), None
        b = list(a)
        out_a, out_b = ph.addStuffing(a), fast(b)
        assert out_a == out_b and a == b  # returned and left in place alike
        stuffed += bytes(params).find(b"\xff\xff\xfd") >= 0
    assert stuffed > 50
