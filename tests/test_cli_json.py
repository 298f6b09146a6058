"""``--json`` of ``rig check`` (and ``runs``, in tests/test_rig_journal.py): one JSON
document on stdout, nothing else there, the same facts as the text."""
from __future__ import annotations

import json

import pytest

from stringfold.firmware_sim.bus import SimBus
from stringfold.planner.cli import main

BAUD = 1_000_000


@pytest.mark.realtime
def test_rig_check_json_says_what_the_table_says(capsys, tmp_path):
    with SimBus.from_ids([1, 2], baud=BAUD, return_delay=0) as sim:
        with sim.lock:
            sim.servo(2).inject_hardware_error(0x20, sim.clock())
        argv = ["rig", "check", "--port", sim.device_path, "--servos", "1-3", "--baud",
                str(BAUD), "--journal", str(tmp_path / "none.sqlite")]
        assert main(argv) == 4
        table = capsys.readouterr().out.splitlines()
        assert main(argv + ["--json"]) == 4
        out = capsys.readouterr().out
    doc = json.loads(out)  # the whole of stdout is the one object
    assert doc["ok"] is False and doc["port"] == sim.device_path and doc["baud"] == BAUD
    assert doc["journal"] == []
    one, two, three = doc["servos"]
    assert [s["id"] for s in doc["servos"]] == [1, 2, 3]
    assert one["reply"] and one["model"] == "XM430-W350" and one["hardware_error"] == 0
    assert one["torque"] is False and one["voltage_v"] == pytest.approx(12.0)
    assert two["hardware_error"] == 0x20 and two["hardware_errors"] == ["overload"]
    assert three["reply"] is False and three["error"] and three["model"] is None
    for row, s in zip(table[1:], doc["servos"]):  # the table's columns, servo by servo
        cells = row.split()
        assert cells[0] == str(s["id"])
        if s["reply"]:
            assert cells[1:4] == [s["model"], str(s["firmware"]), s["mode"]]
            assert cells[-2:] == [f"{s['voltage_v']:.1f}", str(s["temperature_c"])]
        else:
            assert cells[1:3] == ["no", "reply"]
