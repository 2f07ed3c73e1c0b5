"""The house rules that code review would otherwise have to remember."""

from __future__ import annotations

import ast
import typing
from pathlib import Path

import closedchain
from closedchain import compile_scenario, load_scenario
from closedchain.control import CONTROLLERS, CompiledController
from closedchain.loop import LOOPS
from closedchain.scenario.schema import Controller

ROOT = Path(closedchain.__file__).parent


def _imports(path: Path, package: str) -> set[str]:
    """closedchain modules that a file imports, outside ``if TYPE_CHECKING:`` blocks."""
    tree = ast.parse(path.read_text())
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING"
            for n in ast.walk(node)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip or not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            parts = package.split(".")[: len(package.split(".")) - node.level + 1]
            target = ".".join(parts + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        if target.startswith("closedchain"):
            out.add(target)
            out.update(f"{target}.{alias.name}" for alias in node.names)
    return out


def test_the_import_graph_has_no_cycle():
    modules = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        graph[name] = {m for m in _imports(path, package) if m in modules and m != name}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in graph[node]:
            assert state.get(nxt) != 1, "import cycle: " + " -> ".join(stack[stack.index(nxt):] + [node, nxt])
            if nxt not in state:
                visit(nxt, stack + [node])
        state[node] = 2

    for name in graph:
        if name not in state:
            visit(name, [])


def test_every_scenario_controller_is_registered_compiled_and_has_its_loop():
    names = set(typing.get_args(Controller.model_fields["type"].annotation))
    assert names == set(CONTROLLERS)
    for name in sorted(names):
        system = compile_scenario(load_scenario("paper", [f"controller.type='{name}'", "simulation.duration=0.02"]))
        ctrl = CONTROLLERS[name](system)
        assert isinstance(ctrl, CompiledController) and type(ctrl.settings) in LOOPS


NUMPY_MATH = {"exp", "log", "log2", "log10", "expm1", "log1p", "sin", "cos", "tan", "arcsin", "arccos", "arctan",
              "arctan2", "sinh", "cosh", "tanh", "hypot", "power", "cbrt"}
"""numpy functions with a math twin: numpy's own implementations (SIMD, SVML on AVX-512 machines) differ from the
C library's in the last bit for some arguments, and numba compiles both spellings to the C library's."""


def _is_kernel(decorator: ast.expr) -> bool:
    target = decorator.func if isinstance(decorator, ast.Call) else decorator
    return isinstance(target, ast.Name) and target.id in {"kernel", "inner_kernel", "loop_kernel"}


def test_kernels_take_transcendental_functions_from_math_so_both_tiers_give_the_same_bits():
    """A kernel runs compiled or as Python (the interpreted tier), with the same results to the last bit. numba turns
    ``np.exp(x)`` of a scalar into the C library's exp, while Python's ``np.exp`` runs numpy's own, which on an AVX-512
    machine (an AMD EPYC here) differs for about 5 % of arguments: so kernels spell it ``math.exp``."""
    found = []
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if not isinstance(fn, ast.FunctionDef) or not any(_is_kernel(d) for d in fn.decorator_list):
                continue
            for node in ast.walk(fn):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in NUMPY_MATH
                        and isinstance(node.func.value, ast.Name) and node.func.value.id == "np"):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {fn.name}: np.{node.func.attr}")
    assert not found, "use math.* for scalars inside kernels:\n" + "\n".join(found)
