"""The package layout (DESIGN.md "The layout"): folders as ela layers, the wheel, the import direction."""

from __future__ import annotations

import ast
import configparser
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
LAYERS = ("platform", "sim", "models", "workers", "orchestration")
METHODS = ("gst", "prograsp", "cliprt")  # each has a package in every layer but platform (DESIGN.md)
DATA_SUFFIXES = (".json", ".yaml", ".xml", ".txt")  # pyproject's package-data patterns
# layer -> the ela layers it may import (DESIGN.md: platform <- sim, models <- workers <- orchestration)
ALLOWED = {
    "platform": {"platform"},
    "sim": {"platform", "sim"},
    "models": {"platform", "models"},
    "workers": {"platform", "sim", "models", "workers"},
    "orchestration": set(LAYERS),
}


def layer_files(suffixes: tuple[str, ...]) -> list[Path]:
    """Files under the five layer folders with one of ``suffixes``, skipping caches and hidden folders."""
    out = []
    for layer in LAYERS:
        for path in sorted((ROOT / layer).rglob("*")):
            rel = path.relative_to(ROOT)
            hidden = any(p == "__pycache__" or p.startswith(".") for p in rel.parts)
            if path.is_file() and path.suffix in suffixes and not hidden:
                out.append(rel)
    return out


# ---- platform/ never shadows the standard library -----------------------------------------------


def test_platform_folder_has_no_init():
    assert not (ROOT / "platform" / "__init__.py").exists(), (
        "platform/__init__.py would shadow stdlib platform"
    )


def test_import_platform_from_repo_root_is_the_stdlib():
    code = (
        "import sys, sysconfig, platform, ela.platform, ela.platform.home\n"
        "assert sys.path[0] in ('', sys.argv[1]), sys.path[0]\n"
        "print(platform.__file__); print(sysconfig.get_paths()['stdlib']); print(platform.system())\n"
        "print(list(ela.platform.__path__)[0]); print(ela.platform.home.__file__)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(ROOT)], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    platform_file, stdlib, system, ela_platform_dir, home_file = out.stdout.split("\n")[:5]
    assert Path(platform_file).resolve().is_relative_to(Path(stdlib).resolve())
    assert system  # platform.system() works ("Linux")
    assert Path(ela_platform_dir).resolve() == ROOT / "platform"
    assert Path(home_file).resolve() == ROOT / "platform" / "home.py"


# ---- the wheel holds every module, the data files and the console script ------------------------


@pytest.fixture(scope="module")
def wheel_build(tmp_path_factory) -> tuple[Path, str]:
    """Build the wheel offline from a copy of the tree (the repo itself is left untouched); returns
    (the wheel, the build's output)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for layer in LAYERS:
        shutil.copytree(ROOT / layer, src / layer, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    cmd = [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--skip-dependency-check"]
    # PYTHONDONTWRITEBYTECODE only makes setuptools say that it skips byte-compiling
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    out = subprocess.run(
        [*cmd, "--outdir", str(tmp / "dist"), str(src)], capture_output=True, text=True, timeout=300, env=env
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    (path,) = (tmp / "dist").glob("*.whl")
    return path, out.stdout + out.stderr


@pytest.fixture(scope="module")
def wheel(wheel_build) -> zipfile.ZipFile:
    with zipfile.ZipFile(wheel_build[0]) as zf:
        yield zf


def test_wheel_builds_without_warnings(wheel_build):
    warnings = [line for line in wheel_build[1].splitlines() if "warn" in line.lower()]
    assert not warnings, "the build warns (pyproject.toml):\n" + "\n".join(warnings)


def test_wheel_is_the_free_distribution_name_with_an_spdx_license(wheel):
    from ela.orchestration.cli import DISTRIBUTION

    (meta,) = [n for n in wheel.namelist() if n.endswith(".dist-info/METADATA")]
    fields = dict(line.split(": ", 1) for line in wheel.read(meta).decode().split("\n\n")[0].splitlines())
    assert fields["Name"] == DISTRIBUTION == PYPROJECT["project"]["name"] == "ela-robotics"
    assert fields["License-Expression"] == "Apache-2.0"


def test_wheel_contains_every_module(wheel):
    names = set(wheel.namelist())
    expected = [f"ela/{rel.as_posix()}" for rel in layer_files((".py",))]
    assert "ela/platform/home.py" in expected
    missing = [name for name in expected if name not in names]
    assert not missing, f"modules missing from the wheel (fix pyproject's packages): {missing}"
    assert "ela/platform/__init__.py" not in names and "ela/__init__.py" not in names


def test_wheel_contains_package_data(wheel):
    names = set(wheel.namelist())
    missing = [f"ela/{rel.as_posix()}" for rel in layer_files(DATA_SUFFIXES)]
    missing = [name for name in missing if name not in names]
    assert not missing, f"data files missing from the wheel (fix pyproject's package-data): {missing}"


def test_wheel_has_the_ela_console_script(wheel):
    (entry_points,) = [n for n in wheel.namelist() if n.endswith(".dist-info/entry_points.txt")]
    parser = configparser.ConfigParser()
    parser.read_string(wheel.read(entry_points).decode())
    assert parser["console_scripts"]["ela"].strip() == "ela.orchestration.cli:main"


# ---- every third-party import is a declared dependency, and every dependency is imported ----------

# import names whose distribution packages_distributions() does not name: pin installs pinocchio
# under cmeel.prefix, and ray vendors psutil (platform/cluster.py)
IMPORT_DISTRIBUTIONS = {"pinocchio": {"pin"}, "psutil": {"ray"}}
PAIRED = {"torchvision"}  # declared only to be installed as torch's matching pair (open_clip imports it)


def _distribution_name(requirement: str) -> str:
    return re.split(r"[\s\[<>=!~;]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def third_party_imports() -> dict[str, str]:
    """Top-level name of every non-stdlib, non-ela import in the layers -> one file importing it."""
    found: dict[str, str] = {}
    for rel in layer_files((".py",)):
        for _, module in imported_modules(rel):
            top = module.split(".")[0]
            if top and top != "ela" and top not in sys.stdlib_module_names:
                found.setdefault(top, rel.as_posix())
    return found


def test_every_imported_package_is_declared_and_every_dependency_imported():
    project = PYPROJECT["project"]
    declared = {_distribution_name(r) for r in project["dependencies"]}
    extras = {_distribution_name(r) for reqs in project["optional-dependencies"].values() for r in reqs}
    known, where = packages_distributions(), third_party_imports()
    providers = {
        top: IMPORT_DISTRIBUTIONS.get(top) or {_distribution_name(d) for d in known.get(top, [])}
        for top in where
    }
    undeclared = {
        f"{top} ({where[top]})": sorted(dists)
        for top, dists in providers.items()
        if not dists & (declared | extras)
    }
    assert not undeclared, f"imported but not in pyproject's dependencies: {undeclared}"
    imported = set().union(*providers.values())
    unused = sorted(declared - imported - PAIRED)
    assert not unused, f"declared in pyproject's dependencies but imported nowhere: {unused}"


# ---- imports go one way ---------------------------------------------------------------------


def imported_modules(rel: Path, source: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module name) for every import in the module at repo path ``rel``, relative
    ones resolved, plus ``importlib.import_module("...")`` calls with a literal name."""
    source = (ROOT / rel).read_text() if source is None else source
    package = ["ela", *rel.with_suffix("").parts[:-1]]  # the package the module lives in
    out = []
    for node in ast.walk(ast.parse(source, filename=str(rel))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            out.append((node.lineno, module))
            if node.module is None or module == "ela":  # from .. import sim / from ela import models
                out += [(node.lineno, f"{module}.{alias.name}") for alias in node.names]
        elif isinstance(node, ast.Call) and _literal_import(node):
            out.append((node.lineno, node.args[0].value))
    return out


def _literal_import(call: ast.Call) -> bool:
    """``importlib.import_module("ela.x")`` or ``__import__("ela.x")`` with a literal name."""
    name = getattr(call.func, "attr", getattr(call.func, "id", ""))
    first = call.args[0] if call.args else None
    literal = isinstance(first, ast.Constant) and isinstance(first.value, str)
    return name in ("import_module", "__import__") and literal


def violations(check) -> list[str]:
    found = []
    for rel in layer_files((".py",)):
        for line, module in imported_modules(rel):
            problem = check(rel.parts[0], module)
            if problem:
                found.append(f"{rel}:{line}: imports {module} ({problem})")
    return found


def test_layers_import_only_downward():
    def check(layer: str, module: str) -> str | None:
        parts = module.split(".")
        if parts[0] == "ela" and len(parts) > 1 and parts[1] in LAYERS and parts[1] not in ALLOWED[layer]:
            return f"{layer} may import only {', '.join(sorted(ALLOWED[layer]))}"
        return None

    found = violations(check)
    assert not found, "imports against the layer direction:\n" + "\n".join(found)


def test_nothing_imports_orchestration_but_orchestration():
    def check(layer: str, module: str) -> str | None:
        hit = module == "ela.orchestration" or module.startswith("ela.orchestration.")
        return "only orchestration imports orchestration" if hit and layer != "orchestration" else None

    found = violations(check)
    assert not found, "\n".join(found)


def test_layers_are_imported_as_ela_layers_not_bare_folders():
    # `import models.x` works only with the repo root on sys.path; `import platform` is the stdlib's
    bare = {"sim", "models", "workers", "orchestration"}
    found = violations(lambda layer, m: "use ela.<layer>" if m.split(".")[0] in bare else None)
    assert not found, "\n".join(found)


def test_the_checker_sees_relative_and_dynamic_imports():
    source = (
        "from ..models import clip\nfrom ela import models\nimport importlib\n"
        "importlib.import_module('ela.orchestration.cli')\nfrom . import scene\nimport ela.workers.x as w\n"
    )
    found = {m for _, m in imported_modules(Path("sim/probe.py"), source)}  # as if at sim/probe.py
    assert {"ela.models", "ela.orchestration.cli", "ela.sim", "ela.sim.scene", "ela.workers.x"} <= found
    deeper = {m for _, m in imported_modules(Path("sim/tasks/probe.py"), "from ...models import x")}
    assert "ela.models" in deeper and "ela.sim.models" not in deeper


# ---- a package per method in each layer ------------------------------------------------------


@pytest.mark.parametrize("layer", LAYERS[1:])
def test_every_layer_has_a_package_per_method(layer):
    missing = [m for m in METHODS if not (ROOT / layer / m / "__init__.py").is_file()]
    assert not missing, f"{layer}/ lacks the method packages {missing}"


def test_no_flat_method_modules_at_layer_level():
    # gst_*.py / cliprt_*.py / prograsp_*.py beside the packages is the old flat house; entry points excepted
    entry_points = {
        "orchestration/gst_iter.py",
        "orchestration/prograsp_eval.py",
        "orchestration/cliprt_ablation.py",
    }
    flat = [
        rel.as_posix()
        for rel in layer_files((".py",))
        if len(rel.parts) == 2 and rel.stem.split("_")[0] in METHODS and rel.as_posix() not in entry_points
    ]
    assert not flat, f"method modules outside their method's package: {flat}"


def test_methods_do_not_import_each_other():
    def check(layer: str, module: str, rel: Path) -> str | None:
        own = rel.parts[1] if len(rel.parts) > 2 and rel.parts[1] in METHODS else None
        parts = module.split(".")
        other = parts[2] if len(parts) > 2 and parts[0] == "ela" and parts[2] in METHODS else None
        if own and other and other != own:
            return f"{own} code imports {other}: move the shared piece to its layer's top level"
        return None

    found = [
        f"{rel}:{line}: imports {module} ({problem})"
        for rel in layer_files((".py",))
        for line, module in imported_modules(rel)
        if (problem := check(rel.parts[0], module, rel))
    ]
    assert not found, "\n".join(found)
