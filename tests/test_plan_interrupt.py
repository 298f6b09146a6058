"""Ctrl-C during a plan: exit 130 at once, the worker processes gone, no output folder (and
an existing one as it was). No wall-clock assertions: the time to exit is measured, not
tested (it was 51 s in validation; the figures are in the commit and the README)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import pytest

from stringfold.planner.formats.atomic import interrupt_deferred, write_files
from stringfold.planner.plan.interrupts import workers_stopped_on_interrupt

EXE = shutil.which("stringfold")


def _children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is ``pid``, from /proc."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _sleep(seconds):
    time.sleep(seconds)
    return seconds


def test_ctrl_c_in_validation_stops_the_workers_and_writes_nothing(tmp_path):
    out = tmp_path / "plan"
    cmd = [EXE] if EXE else [sys.executable, "-m", "stringfold"]
    proc = subprocess.Popen(
        cmd + ["plan", "builtin:curved-pleat?pleats=3", "--edge-length", "12", "-o", str(out),
               "--winches", "per-thread", "--rounds", "1", "--solutions", "3", "--jobs", "2",
               "--no-compare"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    seen = []
    try:
        for line in proc.stderr:  # "  strings 1: ..." closes that stage: validation starts
            seen.append(line)
            if line.startswith("  strings 1:"):
                break
        else:
            pytest.fail("the plan ended before validation: " + "".join(seen))
        workers = []
        for _ in range(200):  # the pool forks its workers on the first job
            workers = _children(proc.pid)
            if len(workers) >= 2:
                break
            time.sleep(0.02)
        assert len(workers) == 2, seen
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    assert stdout == ""
    assert not [w for w in workers if _alive(w)]
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no folder, no staging folder


def test_workers_stopped_on_interrupt_ends_a_pool_with_running_jobs():
    with pytest.raises(KeyboardInterrupt):
        with workers_stopped_on_interrupt():
            with ProcessPoolExecutor(2, mp_context=get_context("fork")) as pool:
                futures = [pool.submit(_sleep, 60) for _ in range(4)]
                workers = [p.pid for p in pool._processes.values()]
                os.kill(os.getpid(), signal.SIGINT)
                futures[0].result()
    assert len(workers) == 2 and not [w for w in workers if _alive(w)]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_write_files_is_all_or_nothing(tmp_path, monkeypatch):
    old = tmp_path / "old"
    old.mkdir()
    (old / "plan.json").write_text("before")
    (old / "notes.txt").write_text("mine")
    real_fsync, calls = os.fsync, []

    def interrupted_fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", interrupted_fsync)
    for folder in (old, tmp_path / "new"):
        calls.clear()
        with pytest.raises(KeyboardInterrupt):
            write_files(folder, {"plan.json": b"after", "plan.npz": b"x"})
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old"]  # no new, no staging
    assert (old / "plan.json").read_text() == "before"
    assert sorted(p.name for p in old.iterdir()) == ["notes.txt", "plan.json"]
    write_files(old, {"plan.json": b"after", "plan.npz": b"x"})
    assert sorted(p.name for p in old.iterdir()) == ["notes.txt", "plan.json", "plan.npz"]
    assert (old / "plan.json").read_text() == "after"
    new = write_files(tmp_path / "a" / "new", {"s.csv": b"1"})
    assert new == [tmp_path / "a" / "new" / "s.csv"] and new[0].read_bytes() == b"1"
    umask = os.umask(0)
    os.umask(umask)
    assert (new[0].parent.stat().st_mode & 0o777) == 0o777 & ~umask  # not mkdtemp's 0700
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "old"]


def test_ctrl_c_is_held_back_while_files_are_renamed():
    done = []
    with pytest.raises(KeyboardInterrupt):
        with interrupt_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)  # the handler runs here: it must only note the signal
            done.append(True)
    assert done == [True]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
