"""The package's imports form no cycle, function-level (lazy) imports included, imports for
annotations only (``if TYPE_CHECKING:``) excepted: params <-> kinematics had one."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "delta_control"


def _graph():
    g = {}
    for f in PKG.glob("*.py"):
        tree = ast.parse(f.read_text())
        skip = {id(n) for b in ast.walk(tree) if isinstance(b, ast.If) and ast.unparse(b.test) == "TYPE_CHECKING"
                for n in ast.walk(b)}
        deps = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and id(node) not in skip:
                deps |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
        g[f.stem] = deps - {f.stem}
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


def test_no_import_cycle():
    assert _cycle(_graph()) is None, " -> ".join(_cycle(_graph()))


def test_the_cycle_finder_finds_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
