"""``stringfold --help`` lists every command without importing its plug-in; a command
imports only its own (behaviour, not timing: ``benchmarks/`` has no CLI timings)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from stringfold.planner.cli import COMMAND_HELP, build_parser, command_entry_points

HEAVY = ("numpy", "scipy", "shapely", "cv2", "matplotlib", "triangle")

# run main(argv) in a fresh interpreter and report which packages it imported
PROBE = """
import json, sys
from stringfold.planner.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
mods = sorted({m.split('.')[0] for m in sys.modules} & set(%r))
sf = sorted(m for m in sys.modules if m.startswith('stringfold.'))
print(json.dumps({"code": code, "heavy": mods, "stringfold": sf}), file=sys.stderr)
""" % (HEAVY,)


def probe(*argv):
    r = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True,
                       timeout=120)
    return r, json.loads(r.stderr.strip().splitlines()[-1])


def test_top_level_help_lists_every_command_and_imports_no_plug_in():
    r, seen = probe("--help")
    assert seen["code"] == 0
    assert seen["heavy"] == []
    assert not [m for m in seen["stringfold"] if ".commands" in m or m.startswith(
        ("stringfold.rig", "stringfold.calibration", "stringfold.firmware_sim"))]
    for name in command_entry_points():
        assert f"    {name} " in r.stdout, name
    assert COMMAND_HELP["plan"] in r.stdout


@pytest.mark.parametrize("argv", [["--version"], ["-q", "--version"]])
def test_version_imports_nothing_heavy(argv):
    r, seen = probe(*argv)
    assert seen["code"] == 0 and r.stdout.startswith("stringfold ")
    assert seen["heavy"] == []


def test_a_command_loads_only_its_own_plug_in():
    r, seen = probe("sweep", "--help", "-v")
    assert seen["code"] == 0 and "usage: stringfold sweep" in r.stdout
    assert not [m for m in seen["stringfold"] if m.startswith(("stringfold.rig",
                                                               "stringfold.calibration"))]
    assert "stringfold.planner.commands.pattern_commands" not in seen["stringfold"]


def test_an_unknown_command_is_named_with_the_valid_ones():
    r, seen = probe("fnord")
    assert seen["code"] == 2 and "invalid choice: 'fnord'" in r.stderr and "'plan'" in r.stderr


def test_the_help_table_matches_what_each_plug_in_registers():
    """COMMAND_HELP is what ``--help`` shows without the plug-ins: it must say what they
    say once loaded."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    registered = {a.dest: a.help for a in sub._choices_actions}
    for name in command_entry_points():
        assert registered[name] == COMMAND_HELP.get(name), (
            f"{name}: its plug-in's help changed; say it in COMMAND_HELP (planner/cli.py) too")


def test_an_unknown_plug_in_is_listed_and_a_broken_one_named(monkeypatch, capsys):
    from importlib.metadata import EntryPoint

    import stringfold.planner.cli as cli

    real = cli.entry_points
    fake = EntryPoint("frob", "stringfold_no_such_plugin.cmds:register", cli.ENTRY_POINT_GROUP)
    monkeypatch.setattr(cli, "entry_points",
                        lambda group: [*real(group=group), fake])
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert "frob" in out and "(plug-in stringfold_no_such_plugin.cmds:register)" in out
    assert cli.main(["frob", "-v"]) == 2
    err = capsys.readouterr().err
    assert "command 'frob' failed to load (stringfold_no_such_plugin.cmds:register)" in err
    assert "ModuleNotFoundError" in err
