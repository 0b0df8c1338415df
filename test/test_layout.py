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
              "closed_loop": {"shared", "model", "control", "sim"},
              "ros": {"shared", "model", "control", "sim", "closed_loop"},   # (the composed loop's steady periods)
              "tools": {"shared", "model", "control", "sim", "closed_loop", "ros"}}


def _module(f: Path) -> str:
    return ".".join(f.relative_to(PKG).with_suffix("").parts)


def _graph():
    """module ('layer.name' or 'layer.package.name') -> the package modules it imports."""
    mods = {_module(f) for f in PKG.rglob("*.py") if f.name != "__init__.py"}
    packages = {_module(f.parent / "x.py").rsplit(".", 1)[0] for f in PKG.rglob("__init__.py") if f.parent != PKG}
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
                name = ".".join(mod)
                if name in mods:
                    deps.add(name)
                elif name in packages or not mod:    # from . import a, b  /  from ..layer import a
                    deps |= {f"{name}.{a.name}".lstrip(".") for a in node.names}
                else:
                    deps.add(name)                  # a module that does not exist: reported below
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
    missing = sorted({d for deps in g.values() for d in deps if d not in g})
    assert not missing, f"imports of modules that do not exist: {missing}"


def test_the_ros_layer_shows_the_two_nodes_and_their_plumbing():
    """ros/: the servo's room, the controller's room and the shared plumbing, each a package; the
    servo's and the controller's parts do not import each other (they meet in plumbing's bus
    and in bringup)."""
    ros = PKG / "ros"
    assert sorted(p.name for p in ros.iterdir() if p.is_dir() and (p / "__init__.py").exists()) == \
        ["controller", "plumbing", "servo"]
    assert sorted(f.name for f in ros.glob("*.py")) == ["__init__.py", "bringup.py"]
    g = _graph()
    cross = [(m, d) for m, deps in g.items() for d in deps
             if {m.split(".")[1:2][0] if m.startswith("ros.") else "", d.split(".")[1:2][0] if d.startswith("ros.") else ""}
             == {"servo", "controller"}]
    assert not cross, cross
    up = [(m, d) for m, deps in g.items() if m.startswith("ros.plumbing.") for d in deps
          if d.startswith(("ros.servo.", "ros.controller."))]
    assert not up, up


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
    assert "model.kinematics" in g["control.admission"] and "model.params" in g["model.kinematics"] | g["model.dynamics"]


# ------------------------------------------------------------ one job per class
MAX_CLASS_LINES = 350


def _classes():
    for f in PKG.rglob("*.py"):
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.ClassDef):
                yield f"{_module(f)}.{n.name}", n


def _too_long(classes, limit=MAX_CLASS_LINES):
    return sorted((n.end_lineno - n.lineno + 1, name) for name, n in classes if n.end_lineno - n.lineno + 1 > limit)


def test_no_class_is_longer_than_350_lines():
    assert not _too_long(_classes()), _too_long(_classes())


# ------------------------------------------------------------ rclpy through its public API only
def _rclpy_private_names() -> set[str]:
    """The private attributes rclpy's own classes keep (self._x = ...), read from its sources."""
    import re

    import rclpy
    names = set()
    for f in Path(rclpy.__file__).parent.rglob("*.py"):
        names |= set(re.findall(r"self\.(_[a-zA-Z]\w*)\s*[:=]", f.read_text()))
    return names


def _private_uses(tree: ast.AST, rclpy_private: set[str], own: set[str]) -> list[str]:
    """Where code reaches past rclpy's public API: an import of a private rclpy module or name,
    a private attribute of another object that this package does not define itself, or (in a
    class derived from an rclpy node) one of rclpy's own private attributes through self."""
    bad = []
    rclpy_bases = {"Node", "LifecycleNode", "LifecycleNodeMixin"}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("rclpy"):
            if any(p.startswith("_") for p in node.module.split(".")) or any(a.name.startswith("_") for a in node.names):
                bad.append(ast.unparse(node))
        if isinstance(node, ast.ClassDef) and {ast.unparse(b).split(".")[-1] for b in node.bases} & rclpy_bases:
            bad += [f"{node.name}: {ast.unparse(a)}" for a in ast.walk(node)
                    if isinstance(a, ast.Attribute) and a.attr in rclpy_private]
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))
                and node.attr not in own):
            bad.append(ast.unparse(node))
    return bad


def _own_names() -> set[str]:
    own = set()
    for f in PKG.rglob("*.py"):
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.Attribute) and isinstance(n.ctx, ast.Store):
                own.add(n.attr)
            elif isinstance(n, (ast.FunctionDef, ast.ClassDef)):
                own.add(n.name)
    return own


# the one private name used on purpose: MuJoCo's binding's pointers, for its mj_step with the GIL
# kept, in the module that fences that FFI (and checks the call against the binding's at creation)
ALLOWED_PRIVATE = {"sim.gil_step": {"m._address", "d._address"}}


def test_no_private_attribute_of_rclpy_is_used():
    priv, own = _rclpy_private_names(), _own_names()
    assert "_state_machine" in priv and "_service_change_state" in priv
    bad = {_module(f): _private_uses(ast.parse(f.read_text()), priv, own) for f in PKG.rglob("*.py")}
    bad = {m: [x for x in b if x not in ALLOWED_PRIVATE.get(m, ())] for m, b in bad.items()}
    bad = {m: b for m, b in bad.items() if b}
    assert not bad, bad


def test_the_class_and_api_checks_find_what_they_look_for():
    tree = ast.parse("class A:\n" + "    x = 1\n" * 400)
    assert _too_long([("m.A", tree.body[0])]) == [(401, "m.A")]
    patched = ast.parse("srv = node._service_change_state\nfrom rclpy.impl import _rclpy\n"
                        "class N(LifecycleNode):\n    def s(self):\n        return self._state_machine\n")
    found = _private_uses(patched, {"_state_machine", "_service_change_state"}, set())
    assert len(found) == 3, found


# ------------------------------------------------------------ the FFI in one module
FFI_MODULES = ("ros.plumbing.ffi",      # rcl / rmw
               "sim.gil_step")          # libmujoco's mj_step, the GIL kept; libc's clock for the compiled loop
FENCED = ("ctypes", "_ctypes", "rclpy.impl", "rclpy._rclpy_pybind11", "cffi")


def _ffi_uses(tree: ast.AST) -> list[str]:
    """Imports of ctypes / rclpy.impl (any alias or form: import x as y, from x import y,
    from rclpy import impl, __import__ / importlib.import_module with the name as a string)."""
    bad = []

    def fenced(name: str) -> bool:
        return any(name == f or name.startswith(f + ".") for f in FENCED)
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            bad += [a.name for a in n.names if fenced(a.name)]
        elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
            if fenced(n.module) or any(fenced(f"{n.module}.{a.name}") for a in n.names):
                bad.append(f"from {n.module} import {', '.join(a.name for a in n.names)}")
        elif isinstance(n, ast.Call) and ast.unparse(n.func) in ("__import__", "importlib.import_module", "import_module"):
            if n.args and isinstance(n.args[0], ast.Constant) and isinstance(n.args[0].value, str) \
                    and fenced(n.args[0].value):
                bad.append(ast.unparse(n))
    return bad


def test_every_ctypes_and_rclpy_impl_use_is_in_the_ffi_module():
    found = {_module(f): _ffi_uses(ast.parse(f.read_text())) for f in PKG.rglob("*.py")}
    for m in FFI_MODULES:
        assert found.pop(m), f"the ffi module {m} itself uses them"
    assert not {m: b for m, b in found.items() if b}, {m: b for m, b in found.items() if b}


def test_the_ffi_check_finds_every_form():
    src = ("import ctypes as c\nfrom ctypes import CDLL\nfrom rclpy import impl\n"
           "import rclpy.impl.implementation_singleton as s\nimportlib.import_module('ctypes')\n"
           "__import__('rclpy.impl')\nimport rclpy\nfrom rclpy.node import Node\n")
    assert len(_ffi_uses(ast.parse(src))) == 6, _ffi_uses(ast.parse(src))
