"""The design card's structure, read from the code itself (``ast`` of every module, imports
inside functions included), and the wheel that holds it.

- every import of the project is under the one name ``stringfold``;
- planner imports none of the other packages; firmware_sim never the rig or calibration;
  the rig never calibration, nor firmware_sim outside its demo;
- outside the planner, the planner is used only through its public API
  (``from stringfold.planner import NAME``, NAME one of its ``__all__``);
- no module imports another module's private (underscore) name;
- no module is longer than 450 lines.
"""
from __future__ import annotations

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import stringfold.planner

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planner", "rig", "firmware_sim", "calibration")
FORBIDDEN = {
    "planner": {"rig", "firmware_sim", "calibration"},
    "firmware_sim": {"rig", "calibration"},
    "rig": {"calibration", "firmware_sim"},
    "calibration": {"firmware_sim"},
}
#: modules allowed one otherwise forbidden package: the demo rehearses on the emulated bus
EXCEPTIONS = {("rig.demo", "firmware_sim")}
MAX_LINES = 450


def _modules() -> dict[str, Path]:
    """Dotted name under ``stringfold`` (``rig.demo``, ``planner.plan.pipeline``) -> file."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path):
    """Every import of a module as ``(target, imported names, line)``: target an absolute
    dotted name, ``stringfold.`` prefixes removed; names empty for ``import x``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
                target = "stringfold." + target
            else:
                target = node.module or ""
            yield target, [a.name for a in node.names], node.lineno


def _project_target(target: str) -> str | None:
    """The module under ``stringfold`` an import names, or None for a third-party one."""
    if target == "stringfold" or target.startswith("stringfold."):
        return target[len("stringfold."):] if target != "stringfold" else ""
    return None


def test_every_module_is_parsed():
    assert len(MODULES) > 60
    for pkg in PACKAGES:
        assert pkg in MODULES and any(m.startswith(pkg + ".") for m in MODULES)


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_follow_the_design(package):
    bad = []
    for name, path in MODULES.items():
        if name.split(".")[0] != package:
            continue
        where = f"{path.relative_to(ROOT)}"
        for target, names, line in _imports(name, path):
            top = target.split(".")[0]
            if top in PACKAGES:
                bad.append(f"{where}:{line}: 'import {target}' is not under stringfold")
                continue
            inner = _project_target(target)
            if inner is None:
                continue
            head = inner.split(".")[0]
            if head in FORBIDDEN[package] and (name, head) not in EXCEPTIONS:
                bad.append(f"{where}:{line}: {package} must not import stringfold.{head}")
            if head == "planner" and package != "planner":
                if inner != "planner":
                    bad.append(f"{where}:{line}: stringfold.{inner} is not the planner's public "
                               "API (import from stringfold.planner)")
                else:
                    missing = [n for n in names if n not in stringfold.planner.__all__]
                    if missing:
                        bad.append(f"{where}:{line}: {missing} not in stringfold.planner.__all__")
            private = [n for n in names if n.startswith("_") and inner != name
                       and n != "__version__"]
            if private and inner not in (name, name.rpartition(".")[0]):
                bad.append(f"{where}:{line}: imports private {private} from stringfold.{inner}")
    assert not bad, "\n".join(bad)


def test_the_public_api_resolves():
    for n in stringfold.planner.__all__:
        assert getattr(stringfold.planner, n) is not None, n


def test_no_module_is_too_long():
    long = {str(p.relative_to(ROOT)): n for p in MODULES.values()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_importing_the_package_is_cheap():
    """``import stringfold.planner`` loads no numerics (the CLI's --help stays fast)."""
    code = ("import sys, stringfold, stringfold.planner\n"
            "heavy = sorted(m for m in ('numpy', 'scipy', 'trimesh', 'cv2', 'matplotlib', "
            "'shapely') if m in sys.modules)\n"
            "print(heavy)\nsys.exit(1 if heavy else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_the_wheel_installs_only_stringfold(tmp_path):
    """A wheel built from pyproject.toml holds the package ``stringfold`` (with the plan
    schema) and its dist-info, and no other top-level name (PyPI has ``planner`` and ``rig``
    distributions that would clash)."""
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w",
                        str(tmp_path), str(ROOT)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    (wheel,) = tmp_path.glob("stringfold-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"stringfold"}, tops
    assert "stringfold/planner/formats/schemas/plan.json" in names
    assert "stringfold/__main__.py" in names and "stringfold/__init__.py" in names
    # every module of the four packages (pyproject.toml lists the subpackages by name)
    assert {f"stringfold/{p.relative_to(ROOT).as_posix()}" for p in MODULES.values()} <= set(names)
    assert not any(n.startswith("stringfold/tests/") or n.startswith("stringfold/benchmarks/")
                   for n in names)
