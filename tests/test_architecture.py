"""Architecture rules of the `ucmr_policy` package, read from its source with `ast` (nothing is imported).

* Layers: constants, physics <- audio <- envs, encoders <- rl, rewards <- policies <- fewshot (the
  second paper, EC² and its baselines) <- testing (stand-in data for tests and smoke runs, which no
  production path imports). A module imports from its own layer or the ones below. data_tools,
  recipes and lerobot_policy_ucmr sit on top of the package, which never imports them, not even
  lazily inside a function.
* The second paper stays apart: no module outside `fewshot/` imports it or names one of its modules
  as an entry point (a gymnasium `entry_point="...fewshot.x:Env"` string imports it when the env is
  made); only the plugin entry and the layers above the package reach it.
* No import cycles among the package's modules.
* One definition of each contract constant: no module but `constants.py` binds a name that
  `constants.py` defines at module level, none writes the sample rate 48000, and none gives 20 or
  0.05 to a name that says frame rate or tick length (0.05 is also a length in metres elsewhere).

`ucmr_policy/__init__.py` is exempt from the layers and the cycle check: it is the plugin entry,
which imports envs to register the gymnasium ids, so it sits above every layer by design (and Python
runs it before any submodule anyway). In return no module of the package may import a name from it;
importing its submodules is what `from ucmr_policy import physics` does, and that is fine.

Every checker takes a package directory, so the last tests run them on small packages written to
`tmp_path` that break each rule once: the rules can fail.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "ucmr_policy"
# The first name below the package decides a module's layer; higher layers may import lower ones.
LAYERS = {
    "constants": 0,
    "physics": 0,
    "audio": 1,
    "envs": 2,
    "encoders": 2,
    "rl": 3,
    "rewards": 3,
    "policies": 4,
    "fewshot": 5,
    "testing": 6,
}
SECOND_PAPER = "fewshot"  # EC², R3M, BC-Z, MetaWorld, few-shot BC: above the UCMR core, which never reaches it
ABOVE_THE_PACKAGE = ("data_tools", "recipes", "lerobot_policy_ucmr")

SAMPLE_RATE_LITERAL = 48_000
TICK_LITERAL_S = 0.05
FPS_LITERAL = 20
# Bindings whose name says "frame rate" or "tick length": where 20 and 0.05 mean the contract.
FPS_NAME = re.compile(r"fps|frame_rate|frames_per_s|control_hz|control_rate", re.IGNORECASE)
TICK_NAME = re.compile(r"tick|window_s|duration_s|frame_s|period_s|step_s|(^|_)dt$", re.IGNORECASE)


@dataclass(frozen=True)
class Module:
    name: str
    path: Path
    tree: ast.Module

    @property
    def is_package(self) -> bool:
        return self.path.name == "__init__.py"


@dataclass(frozen=True)
class Import:
    """One import statement's target, as an absolute dotted name, and where it was written."""

    importer: str
    target: str  # `from X import y`: X.y when that is a module, else X (whose namespace is read)
    line: int


def package_modules(package_dir: Path) -> dict[str, Module]:
    root = package_dir.parent
    modules = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        name = ".".join(parts)
        modules[name] = Module(name, path, ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
    return modules


def _resolve_relative(module: Module, level: int, name: str | None) -> str:
    package = module.name if module.is_package else module.name.rpartition(".")[0]
    base = package.rsplit(".", level - 1)[0] if level > 1 else package
    return f"{base}.{name}" if name else base


def _dynamic_import_target(call: ast.Call) -> str | None:
    """`importlib.import_module("x")` / `__import__("x")` with a literal name."""
    func = call.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
    if name not in ("import_module", "__import__") or not call.args:
        return None
    first = call.args[0]
    return first.value if isinstance(first, ast.Constant) and isinstance(first.value, str) else None


def package_imports(modules: dict[str, Module]) -> list[Import]:
    """Every import in every module, at any depth (inside functions and branches too)."""
    found = []
    for module in modules.values():
        for node in ast.walk(module.tree):
            if isinstance(node, ast.Import):
                found += [Import(module.name, alias.name, node.lineno) for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve_relative(module, node.level, node.module) if node.level else node.module
                for alias in node.names:
                    submodule = f"{base}.{alias.name}"
                    found.append(Import(module.name, submodule if submodule in modules else base, node.lineno))
            elif isinstance(node, ast.Call) and (target := _dynamic_import_target(node)):
                found.append(Import(module.name, target, node.lineno))
    return found


def imports_from_above(modules: dict[str, Module]) -> list[str]:
    return [
        f"{item.importer}:{item.line} imports {item.target}"
        for item in package_imports(modules)
        if item.target.split(".")[0] in ABOVE_THE_PACKAGE
    ]


def imports_of_the_entry(modules: dict[str, Module], package: str) -> list[str]:
    """Names taken from the exempt top-level `__init__` (its submodules are fine)."""
    return [
        f"{item.importer}:{item.line} imports from the plugin entry {package}"
        for item in package_imports(modules)
        if item.target == package and item.importer != package
    ]


def imports_of_the_second_paper(modules: dict[str, Module], package: str) -> list[str]:
    """Modules outside `fewshot/` (the exempt entry aside) that import it or name one of its modules."""
    inside = f"{package}.{SECOND_PAPER}"

    def in_it(name: str) -> bool:
        return name == inside or name.startswith(f"{inside}.")

    entry_point = re.compile(rf"{re.escape(inside)}(\.\w+)*(:\w+)?")
    found = [
        f"{item.importer}:{item.line} imports {item.target}, the second paper"
        for item in package_imports(modules)
        if in_it(item.target) and not in_it(item.importer) and item.importer != package
    ]
    for module in modules.values():
        if in_it(module.name) or module.name == package:
            continue
        for node in ast.walk(module.tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and entry_point.fullmatch(node.value):
                found.append(f"{module.name}:{node.lineno} names {node.value}, the second paper")
    return found


def internal_edges(modules: dict[str, Module], package: str) -> set[tuple[str, str]]:
    """importer -> imported module, both inside the package, the exempt entry left out."""
    edges = set()
    for item in package_imports(modules):
        target = item.target
        while target not in modules and "." in target:  # a dynamic import of a name: its nearest module
            target = target.rpartition(".")[0]
        if target in modules and package not in (item.importer, target) and target != item.importer:
            edges.add((item.importer, target))
    return edges


def _layer_name(module_name: str) -> str | None:
    parts = module_name.split(".")
    return parts[1] if len(parts) > 1 else None


def unlayered_modules(modules: dict[str, Module], package: str) -> list[str]:
    return sorted(name for name in modules if name != package and _layer_name(name) not in LAYERS)


def upward_imports(modules: dict[str, Module], package: str) -> list[str]:
    violations = []
    for importer, target in sorted(internal_edges(modules, package)):
        low, high = _layer_name(importer), _layer_name(target)
        if low in LAYERS and high in LAYERS and LAYERS[high] > LAYERS[low]:
            violations.append(f"{importer} (layer {low}) imports {target} (layer {high}, above it)")
    return violations


def import_cycles(modules: dict[str, Module], package: str) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    graph: dict[str, list[str]] = {name: [] for name in modules}
    for importer, target in internal_edges(modules, package):
        graph[importer].append(target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for successor in graph[node]:
            if successor not in index:
                visit(successor)
                low[node] = min(low[node], low[successor])
            elif successor in on_stack:
                low[node] = min(low[node], index[successor])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for name in sorted(graph):
        if name not in index:
            visit(name)
    return cycles


def _module_level_bindings(tree: ast.Module) -> list[tuple[str, int]]:
    """Names bound at module level (through if / try / with blocks, not into functions or classes)."""
    bound = []

    def targets(node: ast.expr) -> list[str]:
        if isinstance(node, ast.Name):
            return [node.id]
        if isinstance(node, (ast.Tuple, ast.List)):
            return [name for element in node.elts for name in targets(element)]
        if isinstance(node, ast.Starred):
            return targets(node.value)
        return []

    def walk(statements: list[ast.stmt]) -> None:
        for node in statements:
            if isinstance(node, ast.Assign):
                bound.extend((name, node.lineno) for target in node.targets for name in targets(target))
            elif isinstance(node, (ast.AnnAssign, ast.AugAssign)):
                bound.extend((name, node.lineno) for name in targets(node.target))
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                bound.append((node.name, node.lineno))
                continue  # their bodies are local scopes
            for block in ("body", "orelse", "finalbody"):
                walk(getattr(node, block, []))
            for handler in getattr(node, "handlers", []):
                walk(handler.body)

    walk(tree.body)
    return bound


def constant_redefinitions(modules: dict[str, Module], package: str) -> list[str]:
    constants_module = modules.get(f"{package}.constants")
    if constants_module is None:
        return [f"{package}/constants.py is missing"]
    defined = {name for name, _ in _module_level_bindings(constants_module.tree) if not name.startswith("__")}
    return [
        f"{module.name}:{line} redefines {name} from constants.py"
        for module in modules.values()
        if module is not constants_module
        for name, line in _module_level_bindings(module.tree)
        if name in defined
    ]


def _number(node: ast.expr | None) -> float | None:
    """The value of a literal number or of arithmetic on literal numbers (so `1 / 20` counts)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        value = _number(node.operand)
        return None if value is None else (-value if isinstance(node.op, ast.USub) else value)
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.Div)):
        left, right = _number(node.left), _number(node.right)
        if left is None or right is None or (isinstance(node.op, ast.Div) and right == 0):
            return None
        operations = {ast.Add: left + right, ast.Sub: left - right, ast.Mult: left * right}
        return left / right if isinstance(node.op, ast.Div) else operations[type(node.op)]
    return None


def _named_values(tree: ast.Module) -> list[tuple[str, ast.expr, int]]:
    """(name, value) for assignments, keyword arguments, parameter defaults and str-keyed dict items."""
    named = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                name = target.id if isinstance(target, ast.Name) else getattr(target, "attr", None)
                if name and node.value is not None:
                    named.append((name, node.value, node.lineno))
        elif isinstance(node, ast.Call):
            named += [(kw.arg, kw.value, node.lineno) for kw in node.keywords if kw.arg]
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            positional = node.args.posonlyargs + node.args.args
            for arg, default in zip(positional[len(positional) - len(node.args.defaults) :], node.args.defaults):
                named.append((arg.arg, default, node.lineno))
            for arg, default in zip(node.args.kwonlyargs, node.args.kw_defaults):
                if default is not None:
                    named.append((arg.arg, default, node.lineno))
        elif isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and isinstance(key.value, str):
                    named.append((key.value, value, node.lineno))
    return named


def timing_literals(modules: dict[str, Module], package: str) -> list[str]:
    violations = []
    for module in modules.values():
        if module.name == f"{package}.constants":
            continue
        for node in ast.walk(module.tree):
            if isinstance(node, ast.Constant) and _number(node) == SAMPLE_RATE_LITERAL:
                violations.append(f"{module.name}:{node.lineno} spells the sample rate {SAMPLE_RATE_LITERAL}")
        for name, value_node, line in _named_values(module.tree):
            value = _number(value_node)
            if value is None:
                continue
            if FPS_NAME.search(name) and value == FPS_LITERAL:
                violations.append(f"{module.name}:{line} spells the frame rate: {name} = {FPS_LITERAL}")
            if TICK_NAME.search(name) and abs(value - TICK_LITERAL_S) < 1e-12:
                violations.append(f"{module.name}:{line} spells the tick length: {name} = {TICK_LITERAL_S}")
    return violations


# -- the package -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def modules() -> dict[str, Module]:
    found = package_modules(PACKAGE_DIR)
    # The rules below would pass vacuously on an empty walk.
    assert {
        "ucmr_policy",
        "ucmr_policy.constants",
        "ucmr_policy.envs.flow",
        "ucmr_policy.audio.synthesis",
        "ucmr_policy.fewshot.ec2",
        "ucmr_policy.fewshot.policies.fewshot_bc.modeling_fewshot_bc",
    } <= set(found)
    return found


def test_the_package_never_imports_the_layers_above_it(modules):
    violations = imports_from_above(modules)
    assert not violations, "\n".join(violations)


def test_no_module_imports_names_from_the_plugin_entry(modules):
    violations = imports_of_the_entry(modules, "ucmr_policy")
    assert not violations, "\n".join(violations)


def test_every_module_belongs_to_a_layer(modules):
    unlayered = unlayered_modules(modules, "ucmr_policy")
    assert not unlayered, f"give these a place in LAYERS: {unlayered}"


def test_imports_point_down_the_layers(modules):
    violations = upward_imports(modules, "ucmr_policy")
    assert not violations, "\n".join(violations)


def test_no_import_cycles(modules):
    assert internal_edges(modules, "ucmr_policy"), "no edges found: the walk is broken"
    cycles = import_cycles(modules, "ucmr_policy")
    assert not cycles, "\n".join(" <-> ".join(cycle) for cycle in cycles)


def test_the_second_paper_sits_above_the_core_which_never_reaches_it(modules):
    edges = internal_edges(modules, "ucmr_policy")
    # fewshot/ is walked and builds on the core (else the rules below hold vacuously for it).
    assert ("ucmr_policy.fewshot.ec2", "ucmr_policy.encoders.factory") in edges
    assert ("ucmr_policy.fewshot.lerobot_config", "ucmr_policy.constants") in edges
    violations = imports_of_the_second_paper(modules, "ucmr_policy")
    assert not violations, "\n".join(violations)


def test_contract_constants_are_defined_once(modules):
    violations = constant_redefinitions(modules, "ucmr_policy")
    assert not violations, "\n".join(violations)


def test_no_sample_rate_tick_or_fps_literals_outside_constants(modules):
    violations = timing_literals(modules, "ucmr_policy")
    assert not violations, "\n".join(violations)


# -- the checkers can fail -------------------------------------------------------------------------


def _write_package(root: Path, files: dict[str, str]) -> Path:
    for relative, text in files.items():
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root / "pkg"


_CHECKERS = {
    "above": imports_from_above,
    "entry": lambda found: imports_of_the_entry(found, "pkg"),
    "unlayered": lambda found: unlayered_modules(found, "pkg"),
    "upward": lambda found: upward_imports(found, "pkg"),
    "second_paper": lambda found: imports_of_the_second_paper(found, "pkg"),
    "cycle": lambda found: [" ".join(cycle) for cycle in import_cycles(found, "pkg")],
    "redefinition": lambda found: constant_redefinitions(found, "pkg"),
    "literal": lambda found: timing_literals(found, "pkg"),
}
_CLEAN = {
    "pkg/__init__.py": "from pkg.envs import sim\n__version__ = '1'\n",
    "pkg/constants.py": "FPS = 20\nTICK_S = 1.0 / FPS\nHUMAN, ROBOT = 0, 1\n\n\n"
    "def window_samples(rate):\n    return rate\n",
    "pkg/physics.py": "from pkg.constants import TICK_S\nGRAVITY = 9.81\n",
    "pkg/audio/__init__.py": "from pkg.audio.synth import render\n",
    "pkg/audio/synth.py": "from .. import physics\nfrom ..constants import TICK_S\n\n\ndef render(duration_s=TICK_S):\n"
    "    return physics.GRAVITY * 0.05\n",
    "pkg/envs/__init__.py": "from . import sim\n",
    "pkg/envs/sim.py": "import pkg.audio.synth\nfrom pkg.envs import helpers\nfrom pkg import physics\n"
    "from pkg.constants import FPS\nmass = 0.05\nmetadata = {'render_fps': FPS}\n",
    "pkg/envs/helpers.py": "import numpy\n",
    "pkg/fewshot/__init__.py": "from pkg.constants import FPS\nMODEL_ID = 'pkg/Model-v0'\n",
    "pkg/fewshot/model.py": "from pkg.envs import sim\nfrom pkg.fewshot import MODEL_ID\n"
    "from pkg.constants import TICK_S\n",
    "pkg/testing/__init__.py": "",
    "pkg/testing/data.py": "from pkg.envs import sim\n",
}


def test_the_checkers_accept_a_clean_package(tmp_path):
    package = _write_package(tmp_path, _CLEAN)
    found = package_modules(package)
    assert len(found) == len(_CLEAN)
    assert ("pkg.envs.sim", "pkg.audio.synth") in internal_edges(found, "pkg")
    assert ("pkg.envs.sim", "pkg.physics") in internal_edges(found, "pkg")
    assert ("pkg.fewshot.model", "pkg.envs.sim") in internal_edges(found, "pkg")
    assert imports_from_above(found) == []
    assert imports_of_the_entry(found, "pkg") == []
    assert unlayered_modules(found, "pkg") == []
    assert upward_imports(found, "pkg") == []
    assert imports_of_the_second_paper(found, "pkg") == []
    assert import_cycles(found, "pkg") == []
    assert constant_redefinitions(found, "pkg") == []
    assert timing_literals(found, "pkg") == []


@pytest.mark.parametrize(
    ("relative", "text", "checker", "expected"),
    [
        pytest.param(
            "pkg/envs/lazy.py",
            "def load():\n    from data_tools.store import open_store\n",
            "above",
            "data_tools",
            id="lazy-data_tools",
        ),
        pytest.param(
            "pkg/envs/lazy.py",
            "import importlib\nimportlib.import_module('recipes.demo')\n",
            "above",
            "recipes",
            id="import_module-recipes",
        ),
        pytest.param("pkg/envs/version.py", "from pkg import __version__\n", "entry", "plugin entry", id="entry-name"),
        pytest.param("pkg/utils.py", "X = 1\n", "unlayered", "pkg.utils", id="new-subpackage"),
        pytest.param(
            "pkg/audio/up.py",
            "def f():\n    from pkg.envs import sim\n",
            "upward",
            "pkg.envs.sim",
            id="audio-imports-envs-in-function",
        ),
        pytest.param(
            "pkg/physics.py", "from pkg.audio import synth\n", "upward", "pkg.audio.synth", id="physics-imports-audio"
        ),
        pytest.param(
            "pkg/envs/helpers.py", "from pkg.fewshot import model\n", "upward", "pkg.fewshot", id="core-imports-fewshot"
        ),
        pytest.param(
            "pkg/envs/helpers.py",
            "def load():\n    from pkg.fewshot.model import sim\n",
            "second_paper",
            "pkg.fewshot.model",
            id="core-imports-fewshot-in-function",
        ),
        pytest.param(
            "pkg/envs/helpers.py",
            "ENTRY_POINT = 'pkg.fewshot.model:Env'\n",
            "second_paper",
            "pkg.fewshot.model:Env",
            id="core-names-a-fewshot-entry-point",
        ),
        pytest.param(
            "pkg/testing/data.py",
            "from pkg import fewshot\n",
            "second_paper",
            "pkg.fewshot",
            id="testing-above-fewshot-imports-it",
        ),
        pytest.param(
            "pkg/fewshot/model.py",
            "from pkg.testing import data\n",
            "upward",
            "pkg.testing",
            id="fewshot-imports-testing",
        ),
        pytest.param(
            "pkg/envs/helpers.py", "from pkg.envs.sim import mass\n", "cycle", "pkg.envs.helpers", id="module-cycle"
        ),
        pytest.param(
            "pkg/fewshot/__init__.py",
            "from pkg.fewshot.model import sim\n",
            "cycle",
            "pkg.fewshot.model",
            id="fewshot-init-cycle",
        ),
        pytest.param(
            "pkg/audio/synth.py", "from pkg.audio import render\n", "cycle", "pkg.audio.synth", id="package-init-cycle"
        ),
        pytest.param("pkg/envs/helpers.py", "TICK_S = 0.1\n", "redefinition", "TICK_S", id="tick-redefined"),
        pytest.param("pkg/fewshot/model.py", "FPS = 30\n", "redefinition", "FPS", id="fewshot-redefines-fps"),
        pytest.param(
            "pkg/envs/helpers.py",
            "if True:\n    HUMAN, ROBOT = 1, 0\n",
            "redefinition",
            "HUMAN",
            id="tuple-in-if-redefined",
        ),
        pytest.param(
            "pkg/envs/helpers.py",
            "def window_samples(rate):\n    return 1\n",
            "redefinition",
            "window_samples",
            id="function-redefined",
        ),
        pytest.param(
            "pkg/envs/helpers.py",
            "class Config:\n    sample_rate: int = 48_000\n",
            "literal",
            "48000",
            id="class-field-48000",
        ),
        pytest.param(
            "pkg/envs/helpers.py",
            "def make(rate=48000.0):\n    return rate\n",
            "literal",
            "48000",
            id="default-48000.0",
        ),
        pytest.param(
            "pkg/envs/helpers.py", "metadata = {'render_fps': 20}\n", "literal", "render_fps", id="render_fps-20"
        ),
        pytest.param("pkg/envs/helpers.py", "make(fps=20)\n", "literal", "fps", id="fps-keyword-20"),
        pytest.param("pkg/envs/helpers.py", "STEP_TICK = 1 / 20\n", "literal", "STEP_TICK", id="tick-one-twentieth"),
        pytest.param(
            "pkg/envs/helpers.py", "def step(dt=0.05):\n    return dt\n", "literal", "dt", id="dt-default-0.05"
        ),
    ],
)
def test_the_checkers_catch_each_violation(tmp_path, relative, text, checker, expected):
    package = _write_package(tmp_path, {**_CLEAN, relative: text})
    report = _CHECKERS[checker](package_modules(package))
    assert any(expected in line for line in report), report
