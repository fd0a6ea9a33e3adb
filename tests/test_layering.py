"""Data flows one way: readers → model → operations → writers, with a thin CLI on top.

Checked on the import statements of every module (at any depth, so imports inside
functions count too)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from .conftest import ROOT

PACKAGE = ROOT / "quatanim"
#: The math core: pure vectorized functions, no I/O, numpy only.
CORE = {"quatanim.quat", "quatanim.convert", "quatanim.interp"}
#: Operations and the rules they share: no reading or writing of files.
OPERATIONS = {
    "quatanim.model",
    "quatanim.checks",
    "quatanim.ops",
    "quatanim.resample",
    "quatanim.retime",
    "quatanim._certify",
    "quatanim.compress",
    "quatanim.options",
    "quatanim.errors",
    "quatanim.kinematics",
}
STDLIB = set(sys.stdlib_module_names)


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path) -> set[str]:
    """Every module `path` imports, as absolute dotted names."""
    tree = ast.parse(path.read_text(), str(path))
    package = module_name(path).rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            out.add(mod)
            # `from quatanim import quat` imports the submodule quatanim.quat.
            out.update(f"{mod}.{alias.name}" for alias in node.names)
    return out


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _first_party(names: set[str]) -> set[str]:
    return {n for n in names if n.split(".")[0] == "quatanim" and n in MODULES}


def _third_party(names: set[str]) -> set[str]:
    return {
        n.split(".")[0]
        for n in names
        if n.split(".")[0] not in STDLIB and n.split(".")[0] not in ("quatanim", "__future__")
    }


def test_the_package_is_what_this_test_knows():
    assert set(MODULES) >= CORE and set(MODULES) >= OPERATIONS


@pytest.mark.parametrize("name", sorted(CORE))
def test_math_core_imports_numpy_only(name: str):
    found = imports(MODULES[name])
    assert _third_party(found) <= {"numpy"}, name
    assert _first_party(found) <= CORE | {"quatanim"}, name


@pytest.mark.parametrize("name", sorted(MODULES))
def test_only_the_cli_imports_click(name: str):
    if name == "quatanim.cli":
        return
    assert "click" not in _third_party(imports(MODULES[name])), name


@pytest.mark.parametrize("name", sorted(OPERATIONS))
def test_operations_do_not_import_io(name: str):
    found = _first_party(imports(MODULES[name]))
    io = sorted(n for n in found if n.startswith("quatanim.io"))
    assert not io, f"{name} imports {io}"
    assert "quatanim.cli" not in found and "quatanim.pipeline" not in found, name


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n.startswith("quatanim.io")))
def test_readers_and_writers_do_not_import_commands(name: str):
    found = _first_party(imports(MODULES[name]))
    commands = {"quatanim.cli", "quatanim.pipeline", "quatanim.validate", "quatanim.info"}
    assert not found & commands, f"{name} imports {sorted(found & commands)}"


def test_this_test_sees_imports_inside_functions():
    found = imports(MODULES["quatanim.pipeline"])
    assert "quatanim.io.gltf_doc" in found  # imported inside read_clips


def test_option_declarations_are_cheap_to_import():
    """The CLI builds its options from `quatanim.options` at start-up: no numpy there."""
    found = imports(MODULES["quatanim.options"])
    assert _third_party(found) == set()
    assert _first_party(found) <= {"quatanim.errors", "quatanim"}
