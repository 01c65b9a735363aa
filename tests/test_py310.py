"""The robot-side runtime stays Python 3.10 code (ROS 2 Humble, TROS, JetPack 6 run 3.10).

No 3.10 interpreter is here, so the check is static: the import closure of the robot's nodes,
drivers and the ``edgedrive node``/``up`` command, computed from the source (new modules are
covered as they are imported), goes through vermin (standard-library names and syntax by
version) and ruff's 3.10 parser (syntax newer than the interpreter running the suite, such as
3.12 f-strings). Run it alone: ``.venv/bin/python -m pytest tests/test_py310.py -q``.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "edgedrive"
TARGET = (3, 10)

#: Nodes that never run on a robot: the simulator bridge runs the simulator on a PC.
PC_ONLY_NODES = frozenset({"sim_bridge"})
#: Robot-side packages and modules, whole (every file under a package, imported or not yet).
ROBOT_PACKAGES = ("perception", "control", "hardware")
ROBOT_MODULES = (
    "edgedrive.messages",
    "edgedrive.types",
    "edgedrive.camera",
    "edgedrive.errors",
    "edgedrive.config",
    "edgedrive.compat",
    "edgedrive.ros.context",
    "edgedrive.ros.runner",
    "edgedrive.ros.launch",
    "edgedrive.ros.service",
)
#: CLI modules whose imports inside functions run on the robot too (``node``, ``up``,
#: ``calibrate``, ``camera``); the other verb modules count only for what ``edgedrive``
#: imports at start.
ROBOT_CLI = ("edgedrive.cli.ros", "edgedrive.cli.calibrate", "edgedrive.cli.camera")
#: Third-party packages the robot must never import (the train extra).
TRAIN_ONLY = frozenset({"torch", "torchvision", "onnx", "matplotlib", "ultralytics"})


def module_file(name: str) -> Path | None:
    """The source file of an edgedrive module or package, or None when there is none."""
    path = SRC.joinpath(*name.split("."))
    if (path / "__init__.py").is_file():
        return path / "__init__.py"
    if path.with_suffix(".py").is_file():
        return path.with_suffix(".py")
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return "TYPE_CHECKING" in ast.unparse(test)


def imported_names(path: Path, name: str, *, in_functions: bool) -> set[str]:
    """Every module name ``path`` (module ``name``) imports, ``from a import b`` as both
    ``a`` and ``a.b``; imports under ``if TYPE_CHECKING:`` never run and are left out."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for stmt in child.orelse:
                    visit_one(stmt)
                continue
            visit_one(child)

    def visit_one(child: ast.AST) -> None:
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            if in_functions:
                visit(child)
            return
        if isinstance(child, ast.Import):
            found.update(alias.name for alias in child.names)
        elif isinstance(child, ast.ImportFrom):
            if child.level:
                parts = package.split(".")
                base = parts[: len(parts) - child.level + 1]
                module = ".".join(base + ([child.module] if child.module else []))
            else:
                module = child.module or ""
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in child.names)
        visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
    return found


def _package_modules(package: Path) -> list[str]:
    return [
        ".".join(p.relative_to(SRC).with_suffix("").parts).removesuffix(".__init__")
        for p in sorted(package.rglob("*.py"))
    ]


def robot_roots() -> list[str]:
    """Where the robot side starts: every node but the PC-only ones, the robot packages, the
    robot-side modules, and the ``edgedrive`` command."""
    nodes = [
        f"edgedrive.ros.nodes.{p.stem}"
        for p in sorted((PKG / "ros" / "nodes").glob("*.py"))
        if p.stem != "__init__" and p.stem not in PC_ONLY_NODES
    ]
    packages = [m for pkg in ROBOT_PACKAGES for m in _package_modules(PKG / pkg)]
    modules = [m for m in ROBOT_MODULES if module_file(m) is not None]
    return ["edgedrive.ros.nodes", *nodes, *packages, *modules, *ROBOT_CLI]


def robot_closure() -> tuple[dict[str, Path], set[str]]:
    """The robot side's edgedrive modules (name -> file) and the third-party top-level
    packages they import. Imports inside functions count (nodes import lazily); for the CLI's
    verb modules other than :data:`ROBOT_CLI` only what runs at import counts."""
    modules: dict[str, Path] = {}
    third_party: set[str] = set()
    todo = [(name, True) for name in robot_roots()]
    todo += [("edgedrive.__main__", False), ("edgedrive.cli", False)]
    todo += [(m, False) for m in _package_modules(PKG / "cli")]
    done: set[tuple[str, bool]] = set()
    while todo:
        name, lazy = todo.pop()
        if name.startswith("edgedrive.cli."):  # a verb's own imports run only for that verb
            lazy = name in ROBOT_CLI
        if (name, lazy) in done:
            continue
        done.add((name, lazy))
        top = name.partition(".")[0]
        if top != "edgedrive":
            if top and top not in sys.stdlib_module_names:
                third_party.add(top)
            continue
        path = module_file(name)
        if path is None:  # a class or function imported from a module
            continue
        modules[name] = path
        parts = name.split(".")
        # Importing a.b.c runs a and a.b at import only; their functions count where named.
        todo += [(".".join(parts[:i]), False) for i in range(1, len(parts))]
        todo += [(m, lazy) for m in imported_names(path, name, in_functions=lazy)]
    return modules, third_party


def _relative(paths: list[Path]) -> list[str]:
    return [str(p.relative_to(SRC.parent)) for p in sorted(set(paths))]


def vermin_violations(files: list[Path]) -> tuple[int, str]:
    """vermin's exit status and report for ``files`` against 3.10 (annotations evaluated:
    pydantic and dataclasses read them at run time)."""
    run = "import sys; from vermin import main; sys.exit(main())"  # no vermin.__main__
    cmd = [sys.executable, "-c", run, f"-t={TARGET[0]}.{TARGET[1]}-", "--no-tips"]
    cmd += ["--violations", "--eval-annotations", "--no-parse-comments", "-q"]
    r = subprocess.run([*cmd, *map(str, files)], capture_output=True, text=True, timeout=300)
    return r.returncode, (r.stdout + r.stderr).strip()


def ruff_310_syntax(files: list[Path]) -> tuple[int, str]:
    """ruff's syntax errors for ``files`` parsed as Python 3.10 (no lint rules)."""
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    assert ruff, "ruff is not installed (the dev extra)"
    cmd = [ruff, "check", "--isolated", "--no-cache", "--target-version", "py310"]
    cmd += ["--select", "E9", "--output-format", "concise"]
    r = subprocess.run([*cmd, *map(str, files)], capture_output=True, text=True, timeout=120)
    return r.returncode, (r.stdout + r.stderr).strip()


@pytest.fixture(scope="module")
def closure() -> tuple[dict[str, Path], set[str]]:
    return robot_closure()


def test_closure_covers_the_robot_side(closure: tuple[dict[str, Path], set[str]]) -> None:
    modules, third_party = closure
    # What the nodes and the command import, found through their imports, not listed here.
    for name in (
        "edgedrive.ros.nodes.line_follower",
        "edgedrive.perception.preprocess",
        "edgedrive.control.teleop",
        "edgedrive.ros.runner",
        "edgedrive.cli.ros",
        "edgedrive.cli.common",
        "edgedrive.ros.service",
        "edgedrive.storage.paths",  # through config.py
    ):
        assert name in modules, f"{name} is missing from the robot closure"
    assert "edgedrive.ros.nodes.sim_bridge" not in modules
    assert {"numpy", "cv2", "onnxruntime"} <= third_party, sorted(third_party)


def test_robot_side_never_imports_the_train_extra(
    closure: tuple[dict[str, Path], set[str]],
) -> None:
    _, third_party = closure
    assert not third_party & TRAIN_ONLY, (
        f"the robot side imports {sorted(third_party & TRAIN_ONLY)} (the train extra)"
    )


def test_robot_side_is_python_310_for_vermin(closure: tuple[dict[str, Path], set[str]]) -> None:
    pytest.importorskip("vermin", reason="vermin is not installed (pip install vermin)")
    modules, _ = closure
    rc, report = vermin_violations(list(modules.values()))
    assert rc == 0, (
        "robot-side code needs Python > 3.10 (use edgedrive.compat for StrEnum and UTC; "
        f"files checked: {len(modules)}):\n{report}"
    )


def test_robot_side_is_python_310_syntax(closure: tuple[dict[str, Path], set[str]]) -> None:
    modules, _ = closure
    rc, report = ruff_310_syntax(list(modules.values()))
    assert rc == 0, f"robot-side syntax newer than Python 3.10:\n{report}"


def test_the_checks_catch_311_code(tmp_path: Path) -> None:
    """Each check fails on what it is for: 3.11 library names for vermin, 3.11 and 3.12
    syntax for ruff."""
    pytest.importorskip("vermin", reason="vermin is not installed (pip install vermin)")
    names = tmp_path / "names.py"
    names.write_text("from enum import StrEnum\nfrom datetime import UTC\nimport tomllib\n")
    rc, report = vermin_violations([names])
    assert rc != 0
    assert "enum.StrEnum" in report and "datetime.UTC" in report and "tomllib" in report
    syntax = tmp_path / "syntax.py"
    syntax.write_text(
        "def f(d):\n    try:\n        pass\n    except* ValueError:\n        pass\n"
        '    return f"{d["k"]}"\n'
    )
    rc, report = ruff_310_syntax([syntax])
    assert rc != 0
    assert "except*" in report and "f-string" in report
    rc, report = vermin_violations([PKG / "compat.py"])
    assert rc == 0, report


def test_compat_str_enum_behaves_like_the_311_one() -> None:
    """edgedrive.compat.StrEnum stands in for enum.StrEnum: str() and format() give the
    value, members compare equal to their strings, auto() gives the lower-case name."""
    import enum

    from edgedrive.compat import UTC, StrEnum

    class Mode(StrEnum):
        MANUAL = "manual"
        AUTO_PILOT = enum.auto()

    assert str(Mode.MANUAL) == "manual" and f"{Mode.MANUAL:>8}" == "  manual"
    assert Mode.MANUAL == "manual" and Mode("manual") is Mode.MANUAL
    assert Mode.AUTO_PILOT.value == "auto_pilot"
    assert isinstance(Mode.MANUAL, str)
    if sys.version_info >= (3, 11):
        import datetime

        class Real(enum.StrEnum):
            MANUAL = "manual"

        assert str(Mode.MANUAL) == str(Real.MANUAL) and f"{Mode.MANUAL}" == f"{Real.MANUAL}"
        assert datetime.UTC is UTC
