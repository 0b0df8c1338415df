"""The package's layers and imports: every module lives in one layer, imports point down the
layer order only, and they form no cycle (function-level imports included, imports for
annotations only (``if TYPE_CHECKING:``) excepted: params <-> kinematics had one)."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "delta_control"
LAYERS = ("shared", "model", "control", "sim", "closed_loop", "ros", "tools")
# what each layer may import: shared vocabulary < robot model < {controller, simulator: neither
# knows the other} < the closed loop without ROS < the ROS nodes < the tools
MAY_IMPORT = {"shared": set(), "model": {"shared"}, "control": {"shared", "model"}, "sim": {"shared", "model"},
              "closed_loop": {"shared", "model", "control", "sim"}, "ros": {"shared", "model", "control", "sim"},
              "tools": {"shared", "model", "control", "sim", "closed_loop", "ros"}}


def _module(f: Path) -> str:
    return ".".join(f.relative_to(PKG).with_suffix("").parts)


def _graph():
    """module ('layer.name') -> the package modules it imports."""
    g = {}
    for f in PKG.rglob("*.py"):
        if f.name == "__init__.py":
            continue
        me = _module(f)
        tree = ast.parse(f.read_text())
        skip = {id(n) for b in ast.walk(tree) if isinstance(b, ast.If) and ast.unparse(b.test) == "TYPE_CHECKING"
                for n in ast.walk(b)}
        deps = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and id(node) not in skip:
                if node.level:
                    mod = me.split(".")[:-node.level] + (node.module.split(".") if node.module else [])
                elif node.module and node.module.split(".")[0] == "delta_control":
                    mod = node.module.split(".")[1:]
                else:
                    continue
                if len(mod) == 2:
                    deps.add(".".join(mod))
                else:                               # from . import a, b  /  from ..layer import a
                    deps |= {".".join(mod + [a.name]) for a in node.names}
        g[me] = deps - {me}
    return g


def _cycle(g):
    def dfs(u, path):
        for v in g.get(u, ()):
            if v in path:
                return path[path.index(v):] + [v]
            found = dfs(v, path + [v])
            if found:
                return found
        return None
    for u in g:
        found = dfs(u, [u])
        if found:
            return found
    return None


def test_every_module_lives_in_a_layer():
    top = sorted(f.name for f in PKG.glob("*.py"))
    assert top == ["__init__.py"], top
    g = _graph()
    assert len(g) > 20 and all(m.split(".")[0] in LAYERS for m in g), sorted(g)
    assert all(d in g for deps in g.values() for d in deps), "an import names a module that does not exist"


def _layer_violations(g):
    return [(m, d) for m, deps in g.items() for d in deps
            if d.split(".")[0] != m.split(".")[0] and d.split(".")[0] not in MAY_IMPORT[m.split(".")[0]]]


def test_imports_point_down_the_layers_only():
    assert set(MAY_IMPORT) == set(LAYERS)
    bad = _layer_violations(_graph())
    assert not bad, bad


def test_no_import_cycle():
    assert _cycle(_graph()) is None, " -> ".join(_cycle(_graph()))


def test_the_checks_find_what_they_look_for():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
    assert _layer_violations({"sim.x": {"control.core"}, "control.core": {"model.robot"}}) == [("sim.x", "control.core")]
    g = _graph()
    assert "model.kinematics" in g["control.core"] and "model.params" in g["model.kinematics"] | g["model.dynamics"]
