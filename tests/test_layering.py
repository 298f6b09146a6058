"""The direction of imports of the design card: planner imports none of the others,
firmware_sim never the rig, the rig neither the emulator (outside its demo) nor calibration."""
from __future__ import annotations

import subprocess
import sys

import pytest

CASES = {
    "planner": {"rig", "firmware_sim", "calibration"},
    "firmware_sim": {"rig", "calibration"},
    "rig": {"firmware_sim", "calibration"},
}


@pytest.mark.parametrize("package", sorted(CASES))
def test_a_package_does_not_import_what_it_must_not(package):
    forbidden = sorted(CASES[package])
    code = (
        "import importlib, pkgutil, sys\n"
        f"pkg = importlib.import_module({package!r})\n"
        "for m in pkgutil.iter_modules(pkg.__path__):\n"
        "    if m.name != '__main__':\n"
        f"        importlib.import_module({package!r} + '.' + m.name)\n"
        f"bad = sorted({{n for n in sys.modules if n.split('.')[0] in {forbidden!r}}})\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"{package} imports {r.stdout.strip()} {r.stderr[-2000:]}"
