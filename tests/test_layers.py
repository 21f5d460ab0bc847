"""The layers import one way, ``estimator`` <- ``sim`` <- ``robot_app`` <- ``calibration`` (README, "Layout").

Every import statement of every module counts, function-local ones too: a lower layer that imports a
higher one inside a function still closes a cycle, only a hidden one.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAYERS = ("estimator", "sim", "robot_app", "calibration")  # lowest first


def imported_packages(path: Path) -> set[str]:
    """Top-level names of the packages that the module at ``path`` imports anywhere in its body.

    Relative imports stay inside the module's own package and are left out.
    """
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.partition(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module.partition(".")[0])
    return names


def test_imported_packages_sees_module_level_and_function_local_imports(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("import numpy as np\nfrom estimator.grasp import GraspSet\nfrom . import sibling\n\n\n"
                      "def f():\n    import robot_app.planning\n    from calibration import cli\n")
    assert imported_packages(source) == {"numpy", "estimator", "robot_app", "calibration"}


@pytest.mark.parametrize("layer", LAYERS)
def test_no_layer_imports_a_higher_one(layer):
    higher = set(LAYERS[LAYERS.index(layer) + 1:])
    modules = sorted((REPO / layer).rglob("*.py"))
    assert modules, f"no modules under {layer}/"
    wrong = [f"{p.relative_to(REPO)} imports {sorted(imported_packages(p) & higher)}"
             for p in modules if imported_packages(p) & higher]
    assert not wrong, f"{layer} may import only {list(LAYERS[:LAYERS.index(layer)])}:\n" + "\n".join(wrong)


def test_planning_and_the_app_config_import_no_mesh_library():
    # Planning runs in every cycle and at start-up; trimesh and open3d cost ~1 s of import and are
    # only needed by the grasp analysis and the simulator.
    code = ("import sys, robot_app.planning, robot_app.app_config; "
            "print(sorted(m for m in ('trimesh', 'open3d') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
