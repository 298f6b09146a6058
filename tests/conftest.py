"""Shared fixtures: where the third-party patterns are, and small file writers.

The third-party patterns (``../shared/patterns``, or ``STRINGFOLD_SHARED_PATTERNS``) are
required in CI (``CI`` set: a test that needs them fails without them); elsewhere such
tests skip, and the session's last lines say how many skipped and why.
"""
from __future__ import annotations

import collections
import os
from pathlib import Path

# as the command line does (planner/cli.py): one BLAS thread, before numpy loads
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_PATTERNS = Path(os.environ.get("STRINGFOLD_SHARED_PATTERNS",
                                      ROOT.parent / "shared" / "patterns"))


@pytest.fixture(scope="session")
def shared_patterns() -> Path:
    if not SHARED_PATTERNS.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"third-party patterns not found at {SHARED_PATTERNS}")
        pytest.skip(f"third-party patterns not found at {SHARED_PATTERNS}")
    return SHARED_PATTERNS


SVG_HEAD = '<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="100mm" viewBox="0 0 100 100">'
SQUARE = '<rect x="0" y="0" width="100" height="100" fill="none" stroke="#000"/>'


@pytest.fixture
def write_svg(tmp_path):
    """write_svg(body, square=True) -> path of an SVG with a 100 mm square sheet."""

    def write(body: str, square: bool = True, name: str = "p.svg", head: str = SVG_HEAD) -> Path:
        path = tmp_path / name
        path.write_text(head + "\n" + (SQUARE + "\n" if square else "") + body + "\n</svg>\n")
        return path

    return write


@pytest.fixture(scope="session")
def small_plan(tmp_path_factory):
    """A small validated plan (built-in pleat, 3 pleats, 12 mm edges; about 10 s), one winch
    per thread, written to a folder: ``(plan, record, folder)``."""
    from stringfold.planner import PlanOptions, StringOptions, load_pattern, make_plan, save_plan

    pattern = load_pattern("builtin:curved-pleat?pleats=3", epsilon=12.0)
    plan = make_plan(pattern, PlanOptions(strings=StringOptions(omega=0.01, solutions=1), rounds=1,
                                          winches="per-thread"),
                     edge_length=12.0, compare=False)
    out = tmp_path_factory.mktemp("small_plan")
    record, _ = save_plan(plan, out)
    return plan, record, out


def pytest_terminal_summary(terminalreporter):
    """Say how many tests skipped and why (a skip is never silent)."""
    skipped = terminalreporter.stats.get("skipped", [])
    if not skipped:
        return
    reasons = collections.Counter()
    for report in skipped:
        longrepr = report.longrepr
        reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
        reasons[reason.removeprefix("Skipped: ")] += 1
    terminalreporter.write_sep("-", f"{len(skipped)} tests skipped")
    for reason, n in reasons.most_common():
        terminalreporter.write_line(f"{n:4d} skipped: {reason}")
