"""``kill -9`` of ``rig run`` and of the bus, for real: processes on the wall clock over a pty.

Real time on purpose (marked ``realtime``): what is tested is what the operating system
does to the processes (a ``kill -9`` leaves no chance to clean up; a killed bus process
closes the pty under the rig) and what the journal on disk holds afterwards. The kill
waits until the journal shows the run well under way (polled), so a loaded host only
makes the tests slower, not wrong.
"""
from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from stringfold.planner.cli import main as cli_main
from stringfold.rig.__main__ import main as rig_main

BAUD = 1_000_000


def _sim_bus(ids):
    sim = subprocess.Popen([sys.executable, "-m", "stringfold.firmware_sim", "--servos",
                            ",".join(map(str, ids)), "--baud", str(BAUD), "--return-delay", "0"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    device = sim.stdout.readline().split(" ")[0].strip()
    assert device.startswith("/dev/"), sim.stderr.read()
    return sim, device


def _rig_run(folder, device, journal, tmp_path):
    return subprocess.Popen([sys.executable, "-m", "stringfold.rig", "run", str(folder),
                             "--port", device, "--baud", str(BAUD), "--yes", "--journal",
                             str(journal)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=tmp_path)


def _wait_for_cycles(journal, n, proc, timeout_s=60.0):
    """Until the journal has ``n`` cycles committed (the run well under way)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if journal.exists():
            try:
                with sqlite3.connect(journal) as db:
                    if db.execute("SELECT COUNT(*) FROM cycles").fetchone()[0] >= n:
                        return
            except sqlite3.OperationalError:  # the tables are not made yet
                pass
        time.sleep(0.05)
    pytest.fail(f"the run did not reach {n} journaled cycles in {timeout_s} s")


def _stop(sim):
    sim.send_signal(signal.SIGTERM)
    try:
        sim.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        sim.kill()


@pytest.mark.slow
@pytest.mark.realtime
def test_kill_9_of_rig_run_then_rig_resume_completes_the_fold(small_plan, tmp_path, capsys):
    """``kill -9`` of ``rig run`` at ~40%: the journal opens and lists every committed cycle,
    ``rig check`` and ``rig run`` say the run ended without a stop, ``rig resume`` ends every
    thread within 0.5 mm of the schedule's final reel and holds it (torque on after it
    exits) until ``rig release``."""
    _, record, folder = small_plan
    ids = list(range(1, record.schedule.lengths.shape[1] + 1))
    journal = tmp_path / "runs.sqlite"
    sim, device = _sim_bus(ids)
    port = ["--port", device, "--baud", str(BAUD)]
    try:
        run = _rig_run(folder, device, journal, tmp_path)
        _wait_for_cycles(journal, 200, run)  # of ~490
        run.send_signal(signal.SIGKILL)
        run.communicate(timeout=30)
        time.sleep(1.2)  # the servos' Bus Watchdog (1 s) stops them
        capsys.readouterr()
        assert cli_main(["runs", "show", "1", "--json", "--journal", str(journal)]) == 0
        killed = json.loads(capsys.readouterr().out)
        assert killed["ended"] is None and killed["cycles"] >= 200
        assert [r["cycle"] for r in killed["cycle_rows"]] == list(range(killed["cycles"]))
        rig_main(["check", *port, "--servos", ",".join(map(str, ids)), "--journal", str(journal)])
        assert "the last run ended without a stop: run 1" in capsys.readouterr().out
        assert rig_main(["run", str(folder), *port, "--yes", "--journal", str(journal)]) == 2
        err = capsys.readouterr().err
        assert "unfinished run" in err and "ended without a stop" in err
        assert "'stringfold rig resume 1'" in err and "--abandon 1" in err
        assert rig_main(["resume", "1", *port, "--yes", "--journal", str(journal)]) == 0
        out = capsys.readouterr().out
        assert "done: run 2 continued run 1" in out and "holding the final lengths" in out
        assert cli_main(["runs", "show", "2", "--json", "--journal", str(journal)]) == 0
        resumed = json.loads(capsys.readouterr().out)
        servos = ["--servos", ",".join(map(str, ids)), "--journal", str(journal)]
        rig_main(["check", *port, *servos])
        held = capsys.readouterr().out.splitlines()[1:len(ids) + 1]
        assert rig_main(["release", *port, "--rate", "10", "--journal", str(journal)]) == 0
        assert "released run 2" in capsys.readouterr().out
        rig_main(["check", *port, *servos])
        released = capsys.readouterr().out.splitlines()[1:len(ids) + 1]
    finally:
        _stop(sim)
    assert resumed["outcome"] == "completed" and resumed["parent"] == 1
    assert resumed["cycle_rows"][0]["schedule_s"] == pytest.approx(killed["schedule_s"][1],
                                                                   abs=0.02)
    final = np.array([t["final_reel_mm"] for t in resumed["threads"]])
    now = np.array([t["present_mm"] for t in resumed["threads"]])
    np.testing.assert_allclose(now, final, atol=0.5)
    np.testing.assert_allclose(final, record.schedule.lengths[0] - record.schedule.lengths[-1],
                               atol=1e-3)
    # the end hold keeps torque on after rig resume exits; rig release turns it off
    assert [row.split()[4] for row in held] == ["on"] * len(ids), held
    assert [row.split()[4] for row in released] == ["off"] * len(ids), released


@pytest.mark.slow
@pytest.mark.realtime
def test_kill_9_of_the_bus_mid_run_exits_4_in_one_line_with_the_journal_closed(
        small_plan, tmp_path):
    """The bus process killed mid-run (as an adapter pulled out): exit 4, one line on stderr
    and no traceback, the journal closed with the stop reason."""
    _, record, folder = small_plan
    ids = list(range(1, record.schedule.lengths.shape[1] + 1))
    journal = tmp_path / "runs.sqlite"
    sim, device = _sim_bus(ids)
    try:
        run = _rig_run(folder, device, journal, tmp_path)
        _wait_for_cycles(journal, 100, run)
        sim.send_signal(signal.SIGKILL)
        stdout, stderr = run.communicate(timeout=60)
    finally:
        _stop(sim)
    assert run.returncode == 4, stdout + stderr
    lines = [x for x in stderr.replace("\r", "\n").splitlines()
             if x.strip() and not x.startswith("fold:") and "overran" not in x]
    assert "Traceback" not in stderr
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"rig run: error: serial port {device} lost")
    assert "'stringfold rig resume 1'" in lines[0]
    with sqlite3.connect(journal) as db:
        ended, outcome, reason = db.execute(
            "SELECT ended_utc, outcome, stop_reason FROM runs WHERE id = 1").fetchone()
        cycles = db.execute("SELECT COUNT(*) FROM cycles WHERE run_id = 1").fetchone()[0]
    assert ended is not None and outcome == "lost port" and "lost" in reason
    assert cycles >= 100
