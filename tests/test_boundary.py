"""The robot-side core (perception, control and the modules they share) imports nothing from the
simulator, the data tools, rosbags or torch."""

from __future__ import annotations

import json
import subprocess
import sys

FORBIDDEN = ("edgedrive.sim", "edgedrive.data", "rosbags", "torch", "torchvision")

_PROBE = """
import importlib, json, pkgutil, sys
import edgedrive.perception, edgedrive.control
import edgedrive.camera, edgedrive.geometry, edgedrive.messages, edgedrive.signs, edgedrive.types
names = []
for pkg in (edgedrive.perception, edgedrive.control):
    for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        importlib.import_module(info.name)
        names.append(info.name)
print(json.dumps({"imported": names, "modules": sorted(sys.modules)}))
"""


def test_perception_and_control_import_no_sim_data_rosbags_or_torch():
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True, timeout=120
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert "edgedrive.control.sign_controller" in result["imported"]
    assert "edgedrive.perception.line" in result["imported"]
    leaked = [
        m for m in result["modules"] if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)
    ]
    assert leaked == []


def _imports(path) -> set[str]:
    """Every module an edgedrive source file imports, absolute names (function-level too)."""
    import ast

    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


def _offenders(below: str, forbidden: tuple[str, ...]) -> list[str]:
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "src" / "edgedrive"
    return [
        f"{p.relative_to(src)} imports {m}"
        for p in sorted((src / below).rglob("*.py") if below else src.rglob("*.py"))
        for m in sorted(_imports(p))
        if any(m == f or m.startswith(f + ".") for f in forbidden)
        and not (not below and p.relative_to(src).parts[0] in ("cli", "__main__.py"))
    ]


def test_no_library_module_imports_the_cli():
    """argparse code lives in edgedrive.cli; the library raises and returns."""
    assert _offenders("", ("edgedrive.cli",)) == []


def test_the_hardware_drivers_import_no_ros_sim_or_training():
    """Cameras and motor drivers are plain classes; the nodes in edgedrive.ros wire them."""
    forbidden = ("rclpy", "edgedrive.ros", "edgedrive.sim", "edgedrive.learn", "torch")
    assert _offenders("hardware", forbidden) == []


# The training code, one package per model kind (docs/architecture.md, "Model kinds").
MODEL_KINDS = ("line", "pilot", "signs")

#: The modules that stay at edgedrive.learn because more than one kind uses them (or, for
#: models/export/quantize/x3_toolchain, the line model's export path that the others reuse).
#: A module for one kind goes into learn/<kind>/, not here.
LEARN_SHARED = {
    "__init__.py",
    "configs.py",
    "distributed.py",
    "export.py",
    "export_steps.py",
    "int8_rewrites.py",
    "latency.py",
    "models.py",
    "plots.py",
    "quantize.py",
    "quiet_export.py",
    "runtime.py",
    "x3_toolchain.py",
}

#: The packages outside learn/ that may import it: the CLI verbs and the demos.
LEARN_USERS = ("cli", "pipelines")

#: The code that runs on the robot, where torch is not installed (a robot installs the
#: runtime extra: onnxruntime, numpy, OpenCV).
ROBOT_SIDE = (
    "perception",
    "control",
    "hardware",
    "teleop",
    "ros",
    "camera.py",
    "contract.py",
    "geometry.py",
    "messages.py",
    "signs.py",
    "types.py",
)


def _src():
    from pathlib import Path

    return Path(__file__).resolve().parents[1] / "src" / "edgedrive"


def _importers(paths, forbidden: tuple[str, ...]) -> list[str]:
    """'file imports module' for each import of a forbidden module (or below it) in paths."""
    src = _src()
    return [
        f"{p.relative_to(src)} imports {m}"
        for p in sorted(paths)
        for m in sorted(_imports(p))
        if any(m == f or m.startswith(f + ".") for f in forbidden)
    ]


def test_learn_holds_one_package_per_model_kind_and_the_shared_modules():
    learn = _src() / "learn"
    for kind in MODEL_KINDS:
        assert (learn / kind / "__init__.py").is_file(), f"learn/{kind}/ is not a package"
        assert (learn / kind / "train.py").is_file(), f"learn/{kind}/ has no train.py"
    assert (_src() / "pipelines" / "dagger.py").is_file()  # eval and training in turn
    top = {p.name for p in learn.iterdir() if p.suffix == ".py"}
    packages = {p.name for p in learn.iterdir() if (p / "__init__.py").is_file()}
    assert top - LEARN_SHARED == set(), "a module for one model kind belongs in learn/<kind>/"
    assert packages == set(MODEL_KINDS)


def test_each_model_kind_imports_no_other_kind():
    learn = _src() / "learn"
    for kind in MODEL_KINDS:
        others = tuple(f"edgedrive.learn.{k}" for k in MODEL_KINDS if k != kind)
        assert _importers((learn / kind).rglob("*.py"), others) == [], kind


def test_only_the_cli_and_the_pipelines_import_learn():
    """The training extra (torch) stays optional: no library module outside learn/ needs it."""
    src = _src()
    outside = [
        p for p in src.rglob("*.py") if p.relative_to(src).parts[0] not in ("learn", *LEARN_USERS)
    ]
    assert len(outside) > 100  # the walk found the tree
    assert _importers(outside, ("edgedrive.learn",)) == []


def test_the_robot_side_imports_no_torch_and_no_training_code():
    """Every import statement (function-level ones too), not only what an import loads."""
    src = _src()
    paths = [
        p
        for name in ROBOT_SIDE
        for p in ((src / name).rglob("*.py") if (src / name).is_dir() else [src / name])
    ]
    assert all(p.is_file() for p in paths)
    assert any(p.relative_to(src).parts[0] == "ros" for p in paths)
    forbidden = ("torch", "torchvision", "edgedrive.learn")
    assert _importers(paths, forbidden) == []


def test_learn_imports_no_eval():
    """Training must not need the evaluation code; the shared pieces move below both."""
    assert _importers((_src() / "learn").rglob("*.py"), ("edgedrive.eval",)) == []


def _private_imports(paths) -> list[str]:
    """'file imports module._name' for each private name taken from another top-level package."""
    import ast

    src = _src()
    found = []
    for p in sorted(paths):
        own = p.relative_to(src).parts[0].removesuffix(".py")
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if not (isinstance(node, ast.ImportFrom) and node.module and not node.level):
                continue
            parts = node.module.split(".")
            if parts[0] != "edgedrive" or len(parts) < 2 or parts[1] == own:
                continue
            found += [
                f"{p.relative_to(src)} imports {node.module}.{a.name}"
                for a in node.names
                if a.name.startswith("_") and not a.name.startswith("__")
            ]
    return found


def test_no_package_takes_another_package_s_private_names():
    """A name another package needs is public API (or the code moves), not ``_name``."""
    assert _private_imports(_src().rglob("*.py")) == []


def test_the_ros_nodes_and_the_view_import_no_eval():
    """A node runs on the robot: the scenario worlds and the sign oracle it builds on live in
    ``sim/`` and ``data/``, below the evaluation code."""
    src = _src()
    paths = [p for name in ("ros", "view") for p in (src / name).rglob("*.py")]
    assert _importers(paths, ("edgedrive.eval",)) == []


def test_data_imports_no_sim():
    """The simulator writes data's formats (sim/record.py, sim/sign_data.py); the bag, dataset
    and importer code knows nothing of the simulator."""
    assert _importers((_src() / "data").rglob("*.py"), ("edgedrive.sim",)) == []


def test_perception_and_control_name_no_sim_or_data_anywhere():
    """The probe above sees what importing loads; this reads every import statement, so a
    function-level or type-checking import of the simulator or the data tools is caught too."""
    paths = [p for name in ("perception", "control") for p in (_src() / name).rglob("*.py")]
    assert _importers(paths, ("edgedrive.sim", "edgedrive.data")) == []


def test_config_imports_no_storage():
    """config.py reads local files; a loader that takes a URL fetches it first
    (profile_source.local_file), so config -> storage -> data -> config is no circle."""
    assert _importers([_src() / "config.py"], ("edgedrive.storage",)) == []


def test_every_edgedrive_module_named_in_the_tree_exists():
    """Each ``edgedrive.X`` that a source, tool, benchmark or test imports (function-level
    imports too) is a module or package of the tree: a move leaves no stale import behind."""
    import ast
    from pathlib import Path

    root = _src().parents[1]
    src = _src()
    missing = []
    for folder in ("src", "tools", "benchmarks", "tests"):
        for p in sorted((root / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    mods = [node.module]
                elif isinstance(node, ast.Import):
                    mods = [a.name for a in node.names]
                else:
                    continue
                for mod in mods:
                    if mod.split(".")[0] != "edgedrive":
                        continue
                    rel = src.parent / Path(*mod.split("."))
                    if not (rel.with_suffix(".py").is_file() or (rel / "__init__.py").is_file()):
                        missing.append(f"{p.relative_to(root)}:{node.lineno} {mod}")
    assert missing == []
