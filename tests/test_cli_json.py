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


def _journal_with_a_run(path):
    import numpy as np

    from stringfold.rig.journal import Journal
    from stringfold.rig.run_log import CycleRow

    with Journal(path) as journal:
        writer = journal.start_run(kind="run", port="/dev/ttyFAKE", servo_ids=[1, 2],
                                   rig_config={"final_reel_mm": [5.0, 6.0]})
        for k in range(5):
            cmd = np.array([k, 1.2 * k], float)
            writer.cycle(CycleRow(k, 0.01 * k, 0.5 * k, cmd, np.array([k, k]),
                                  cmd - 0.25, np.array([k, k]), np.array([100.0 + k, -40.0]),
                                  np.zeros(2), np.zeros(2), np.ones(2)))
        writer.event("pause", "operator")
        writer.finish("completed", "the schedule ended")
        return writer.run_id


def test_runs_json_says_what_the_text_says(tmp_path, capsys):
    path = tmp_path / "j.sqlite"
    run_id = _journal_with_a_run(path)
    assert main(["runs", "list", "--journal", str(path)]) == 0
    text = capsys.readouterr().out
    assert main(["runs", "list", "--json", "--journal", str(path)]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert (row["id"], row["cycles"], row["outcome"], row["state"]) == (run_id, 5, "completed",
                                                                      "finished")
    assert text.split()[:3] == [str(run_id), "run", row["started"]]
    assert "5 cycles" in text and "completed" in text and "finished" in text
    assert main(["runs", "show", str(run_id), "--journal", str(path)]) == 0
    text = capsys.readouterr().out
    assert main(["runs", "show", str(run_id), "--json", "--journal", str(path)]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["outcome"] == "completed" and shown["stop_reason"] == "the schedule ended"
    # each command against the next cycle's position
    assert shown["max_tracking_error_mm"] == pytest.approx([0.75, 0.95])
    assert shown["max_current_ma"] == [104.0, 40.0] and len(shown["cycle_rows"]) == 5
    assert [e["kind"] for e in shown["events"]] == ["pause"]
    for t, tr, cur in zip(shown["threads"], shown["max_tracking_error_mm"],
                          shown["max_current_ma"]):
        assert (f"winch {t['winch']} (servo {t['servo']}): stands at {t['present_mm']:.2f} mm "
                f"of {t['final_reel_mm']:.2f} mm; largest tracking error {tr:.2f} mm, "
                f"current {cur:.0f} mA") in text
    assert "outcome: completed (finished): the schedule ended" in text
    assert "event " in text and "pause: operator" in text
