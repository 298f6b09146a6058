"""``rig run --realtime-priority`` / ``rig resume --realtime-priority``: an opt-in, the control
loop's process at real-time round-robin priority when the OS allows it, else a warning and
ordinary priority (the default)."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from stringfold.planner.cli import build_parser


@pytest.fixture(scope="module")
def parser():
    return build_parser(load=["rig"])


@pytest.mark.parametrize("action", [["run", "plan"], ["resume", "3"]])
def test_the_flag_is_opt_in_on_run_and_resume(parser, action):
    assert parser.parse_args(["rig", *action]).realtime_priority is False
    assert parser.parse_args(["rig", *action, "--realtime-priority"]).realtime_priority is True


@pytest.mark.skipif(not hasattr(os, "SCHED_RR"), reason="no POSIX real-time scheduling")
def test_raising_the_priority_says_what_was_granted():
    # in a child process: the test's own process keeps its priority
    code = ("import os; from stringfold.rig.run_command import raise_control_priority as r; "
            "print(r()); print(os.sched_getscheduler(0) == os.SCHED_RR)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.splitlines()
    assert out[0] in ("real-time round-robin priority", "ordinary priority (real-time refused)")
    assert out[1] == str(out[0].startswith("real-time"))
