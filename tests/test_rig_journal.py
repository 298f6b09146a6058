"""The run journal on the lockstep bus (virtual clock, the real dynamixel_sdk): one row per
cycle without a gap, committed as the run goes; the live CSV and ``runs export`` give the
run log's CSV; the end hold keeps torque on past the watchdog and ``release`` pays out;
a lost port ends the run with the journal closed; ``runs list|show`` and the refusal of a
new run while one of the same rig is open."""
from __future__ import annotations

import errno
import json
import sqlite3

import numpy as np
import pytest

from stringfold.firmware_sim.control_table import Item
from stringfold.firmware_sim.lockstep import LockstepBus
from stringfold.planner.cli import main as cli_main
from stringfold.planner.plan.schedules import Schedule
from stringfold.rig import FoldRunner, MotorsBus, RunStopped, SafetyEnvelope, Winch
from stringfold.rig.end_hold import release_threads
from stringfold.rig.errors import OpenRunError, PortLostError
from stringfold.rig.journal import COMMIT_PERIOD_S, SCHEMA_VERSION, Journal
from stringfold.rig.run_session import fold_journaled, refuse_open_runs

BAUD = 1_000_000
IDS = [1, 2, 3]
REEL = [6.0, 9.0, -1.5]


def _sched(reel_mm=REEL, duration=1.5, rows=7, rigged=200.0):
    t = np.linspace(0, 1, rows)
    L = rigged - t[:, None] * np.asarray(reel_mm, dtype=float)[None, :]
    return Schedule("per-loop", t, t * duration, L, np.arange(len(reel_mm)))


def _rig():
    sim = LockstepBus.from_ids(IDS, baud=BAUD, return_delay=0)
    bus = MotorsBus(sim.port_handler(), IDS, baud=BAUD, time_source=sim.clock)
    runner = FoldRunner(bus, [Winch(i, k) for k, i in enumerate(IDS)],
                        SafetyEnvelope(max_reel_mm=50, max_speed_mm_s=20))
    return sim, bus, runner


def _writer(journal, runner, tmp_path):
    (tmp_path / "plan.json").write_text("{}")
    return journal.start_run(kind="run", port="lockstep", servo_ids=IDS, plan_dir=tmp_path,
                             baud=BAUD, winches=runner.winches,
                             rig_config={"final_reel_mm": REEL}, speed_scale=1.0,
                             control_hz=runner.control_hz)


def test_a_journaled_run_has_every_cycle_committed_as_it_goes_and_exports_its_csv(tmp_path):
    sim, bus, runner = _rig()
    seen = []
    with Journal(tmp_path / "j.sqlite") as journal, sim, bus:
        writer = _writer(journal, runner, tmp_path)
        reader = sqlite3.connect(tmp_path / "j.sqlite")  # another process's view

        def progress(schedule_s, duration_s):
            n = reader.execute("SELECT COUNT(*) FROM cycles").fetchone()[0]
            lines = (tmp_path / "live.csv").read_text().count("\n")
            seen.append((writer.cycles, n, lines))

        log = fold_journaled(runner, bus, writer, _sched(), speed_scale=1.0, names=None,
                             log_path=tmp_path / "live.csv", hold=False, progress=progress)
        c = journal.cycles(writer.run_id)
        run = journal.run(writer.run_id)
        version = journal.db.execute("PRAGMA user_version").fetchone()[0]
        mode = journal.db.execute("PRAGMA journal_mode").fetchone()[0]
    assert version == SCHEMA_VERSION and mode == "wal"
    assert run["outcome"] == "completed" and run["ended_utc"] and not run["holding"]
    # one row per cycle, numbered without a gap, the same as the run's log
    n = len(log.time_s)
    assert n > 150 and run["cycles"] == n
    np.testing.assert_array_equal(c["cycle"], np.arange(n))
    np.testing.assert_allclose(c["present_mm"], log.present_mm)
    np.testing.assert_allclose(c["commanded_mm"], log.commanded_mm)
    assert np.isfinite(c["present_ticks"]).all() and (c["torque"] == 1).all()
    np.testing.assert_allclose(c["schedule_s"][-1], 1.5)
    # committed as the run went: never more than COMMIT_PERIOD_S behind, the CSV flushed
    per_commit = round(COMMIT_PERIOD_S * runner.control_hz)
    assert all(handed - committed <= per_commit + 1 for handed, committed, _ in seen)
    assert all(lines == handed + 1 for handed, _, lines in seen)  # header + a row per cycle
    # the live CSV, the run log's and the export are the same file
    live = (tmp_path / "live.csv").read_text()
    assert live == log.to_csv()
    assert cli_main(["runs", "export", str(writer.run_id), "--csv", str(tmp_path / "x.csv"),
                     "--journal", str(tmp_path / "j.sqlite")]) == 0
    assert (tmp_path / "x.csv").read_text() == live


def test_the_end_hold_keeps_torque_on_past_the_watchdog_and_release_pays_out(tmp_path):
    sim, bus, runner = _rig()
    with Journal(tmp_path / "j.sqlite") as journal, sim, bus:
        writer = _writer(journal, runner, tmp_path)
        log = fold_journaled(runner, bus, writer, _sched(), speed_scale=1.0, names=None,
                             hold=True)
        assert log.completed and log.holding
        bus.connect()  # fold_journaled disconnected it; the servos go on holding
        sim.clock.sleep(3.0)  # three times the run's Bus Watchdog, nobody talking
        for k, i in enumerate(IDS):
            s = sim.servo(i)
            assert s.torque_on and s.get(Item.BUS_WATCHDOG) == 0
            assert runner.winches[k].reel_for(s.get(Item.PRESENT_POSITION)) == \
                pytest.approx(REEL[k], abs=0.05)
        assert journal.run(writer.run_id)["holding"] == 1
        # a new run of this rig is refused while it holds, naming the way on
        with pytest.raises(OpenRunError, match=r"holding its threads .* rig release"):
            refuse_open_runs(journal, "lockstep", IDS)
        rel = journal.start_run(kind="release", parent_id=writer.run_id, port="lockstep",
                                servo_ids=IDS)
        done = release_threads(bus, runner.winches, rate_mm_s=3.0, sinks=[rel])
        rel.finish("completed", "released")
        # paid out to home (a winch that had paid out stays), at 3 mm/s: about 3 s
        np.testing.assert_allclose(done["to_mm"], [0.0, 0.0, -1.5], atol=0.1)
        assert not any(sim.servo(i).torque_on for i in IDS)
        assert journal.run(rel.run_id)["cycles"] >= 140


def test_a_lost_port_stops_the_run_and_closes_its_journal(tmp_path):
    sim, bus, runner = _rig()
    with Journal(tmp_path / "j.sqlite") as journal, sim, bus:
        writer = _writer(journal, runner, tmp_path)
        port = bus.handlers()[1]

        def unplug(schedule_s, duration_s):
            if schedule_s >= 0.5:
                def gone(_packet):
                    raise OSError(errno.EIO, "Input/output error")
                port.writePort = gone

        with pytest.raises(RunStopped) as info:
            fold_journaled(runner, bus, writer, _sched(), speed_scale=1.0, names=None,
                           hold=True, progress=unplug)
        assert isinstance(info.value.__cause__, PortLostError)
        assert "serial port lockstep lost" in str(info.value) and "Input/output" in str(info.value)
        run = journal.run(writer.run_id)
    assert run["outcome"] == "lost port" and run["ended_utc"] and not run["holding"]
    assert run["stop_reason"].startswith("serial port lockstep lost")
    assert run["cycles"] == len(info.value.run_log.time_s)  # the last, unread one too
    assert info.value.run_log.unreachable == IDS  # nothing reached after the loss


def test_runs_list_and_show_and_an_open_run_refuses_a_new_one_until_abandoned(
        tmp_path, capsys):
    sim, bus, runner = _rig()
    path = tmp_path / "j.sqlite"
    with Journal(path) as journal, sim, bus:
        writer = _writer(journal, runner, tmp_path)

        def killed(schedule_s, duration_s):  # the program dies: the journal gets no end
            if schedule_s >= 0.8:            # (tests/test_rig_exit_paths.py kills for real)
                raise SystemExit(9)

        runner.prepare()
        runner.home()
        with pytest.raises(SystemExit):
            runner.run(_sched(), sinks=[writer], progress=killed)
        committed = writer.committed_cycles  # what a kill -9 leaves: the cycles committed
    assert committed >= 0.8 * 100
    assert cli_main(["runs", "list", "--json", "--journal", str(path)]) == 0
    runs = json.loads(capsys.readouterr().out)
    assert [(r["id"], r["outcome"], r["cycles"], r["state"]) for r in runs] == [
        (writer.run_id, None, committed, "unfinished")]
    assert {"id", "plan", "started", "outcome", "cycles"} <= set(runs[0])
    assert cli_main(["runs", "show", str(writer.run_id), "--json", "--journal", str(path)]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert [r["cycle"] for r in shown["cycle_rows"]] == list(range(committed))
    assert shown["ended"] is None and len(shown["max_current_ma"]) == 3
    assert [t["final_reel_mm"] for t in shown["threads"]] == REEL
    assert cli_main(["runs", "show", str(writer.run_id), "--journal", str(path)]) == 0
    assert "never (killed or a power cut" in capsys.readouterr().out
    with Journal(path) as journal:
        with pytest.raises(OpenRunError) as info:
            refuse_open_runs(journal, "lockstep", [3, 2, 1])
        text = str(info.value)
        assert f"stringfold rig resume {writer.run_id}" in text
        assert f"--abandon {writer.run_id}" in text and "ended without a stop" in text
        refuse_open_runs(journal, "lockstep", [4])  # another rig: free
        refuse_open_runs(journal, "lockstep", IDS, abandon=[writer.run_id])  # no raise
        assert journal.open_runs("lockstep", IDS) == []

