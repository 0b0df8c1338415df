"""The package's module-level imports form no cycle (params <-> kinematics had one)."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "delta_control"


def _graph():
    g = {}
    for f in PKG.glob("*.py"):
        deps = set()
        for node in ast.parse(f.read_text()).body:          # module level only (not TYPE_CHECKING blocks)
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                deps |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
        g[f.stem] = deps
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


def test_no_import_cycle_at_module_level():
    assert _cycle(_graph()) is None, " -> ".join(_cycle(_graph()))


def test_the_cycle_finder_finds_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
