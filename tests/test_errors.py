"""One error family: every error a user can cause is a StringfoldError with its exit code,
and the CLI turns it into one line on stderr and that code."""
from __future__ import annotations

import importlib
import inspect
import pkgutil
import subprocess
import sys

import stringfold
from stringfold.planner import (EXIT_BAD_INPUT, EXIT_FAULT, EXIT_INTERRUPTED, EXIT_VERDICT,
                                InputError, PatternError, StringfoldError)
from stringfold.planner.cli import main

#: exceptions that never reach a user: each is caught where it is raised
INTERNAL = {
    # noding reports an overlap to the pattern builder, which raises a PatternError naming it
    "stringfold.planner.patterns.noding.OverlapError",
    # the emulator's status-packet errors: they become error bytes on the wire
    "stringfold.firmware_sim.protocol.ServoError",
}


def _all_exception_classes():
    for info in pkgutil.walk_packages(stringfold.__path__, "stringfold."):
        if info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, BaseException) and cls.__module__ == module.__name__:
                yield f"{cls.__module__}.{cls.__qualname__}", cls


def test_every_error_is_a_stringfold_error_with_an_exit_code():
    found = dict(_all_exception_classes())
    assert len(found) >= 10  # the walk saw the packages' errors
    outside = sorted(n for n, c in found.items()
                     if not issubclass(c, StringfoldError) and n not in INTERNAL)
    assert not outside, f"errors outside the StringfoldError family: {outside}"
    assert INTERNAL <= set(found), "an INTERNAL entry names a class that no longer exists"
    for name, cls in found.items():
        if issubclass(cls, InputError):
            assert cls.exit_code == EXIT_BAD_INPUT, name
        elif issubclass(cls, StringfoldError):  # faults 4; a port that will not open 2
            assert cls is StringfoldError or cls.exit_code in (
                EXIT_BAD_INPUT, EXIT_VERDICT, EXIT_FAULT, EXIT_INTERRUPTED), name


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "broken.svg"
    bad.write_text("<svg><path d='M 0 0 L")
    assert main(["inspect", str(bad)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("stringfold inspect: error: ")
    assert "broken.svg" in err[0] and "Traceback" not in err[0]


def test_a_pattern_error_is_a_value_error_naming_where():
    e = PatternError("no sheet outline", "p.svg:3")
    assert isinstance(e, ValueError) and str(e) == "p.svg:3: no sheet outline"


def test_version_comes_from_the_package_metadata():
    from importlib.metadata import version

    r = subprocess.run([sys.executable, "-m", "stringfold", "--version"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0
    assert r.stdout.strip() == f"stringfold {version('stringfold')}" == f"stringfold {stringfold.__version__}"
