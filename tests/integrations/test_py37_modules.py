"""The modules that run inside LMDrive's / BEVDriver's own environments (Python 3.7/3.8, no tls-assist core):
Python 3.7 syntax, nothing but the standard library and numpy (and each other), and importable without the core."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "tls_assist" / "integrations"
PY37_MODULES = ["__init__", "settings", "client", "engine", "sensors", "lmdrive", "bevdriver", "agent"]
PY37_FILES = [PACKAGE / f"{m}.py" for m in PY37_MODULES] + [PACKAGE / "entry" / "tls_assist_agent.py",
                                                            PACKAGE / "entry" / "__init__.py"]
# what each may import at module level besides the standard library
ALLOWED = {"numpy", "tls_assist", "leaderboard"}
# names that do not exist on Python 3.7
NEWER = {"removeprefix", "removesuffix", "cached_property", "prod", "isqrt", "pairwise", "TypedDict", "Literal",
         "Protocol", "Final", "get_origin", "get_args", "zoneinfo", "graphlib", "tomllib", "cache"}


@pytest.mark.parametrize("path", PY37_FILES, ids=lambda p: p.name if p.parent == PACKAGE else "entry/" + p.name)
def test_python37_syntax_and_imports(path):
    source = path.read_text()
    tree = ast.parse(source, filename=str(path), feature_version=(3, 7))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "__future__":
            pytest.fail(f"{path.name}: 'from __future__ import ...' is not needed and not 3.7-safe for everything")
        if isinstance(node, (ast.AnnAssign, ast.arg)) and getattr(node, "annotation", None) is not None:
            pytest.fail(f"{path.name}:{node.lineno}: annotations are avoided in the 3.7 modules")
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.returns is not None:
            pytest.fail(f"{path.name}:{node.lineno}: return annotations are avoided in the 3.7 modules")
        if isinstance(node, ast.NamedExpr):
            pytest.fail(f"{path.name}:{node.lineno}: walrus operator")
        if isinstance(node, ast.Attribute) and node.attr in NEWER:
            pytest.fail(f"{path.name}:{node.lineno}: .{node.attr} is newer than Python 3.7")
        if isinstance(node, ast.alias) and node.name.split(".")[-1] in NEWER:
            pytest.fail(f"{path.name}:{node.lineno}: import of {node.name}, newer than Python 3.7")
    for node in tree.body:  # module-level imports only: imports inside functions or try blocks are optional
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module]
        for name in names:
            top = name.split(".")[0]
            assert top in sys.stdlib_module_names or top in ALLOWED, f"{path.name} imports {name}"
            if top == "tls_assist" and name != "tls_assist":
                module = name.split(".")
                assert module[:2] == ["tls_assist", "integrations"] and (len(module) == 2
                                                                          or module[2] in PY37_MODULES), \
                    f"{path.name} imports {name}, which is not one of the 3.7 modules"


def test_client_is_standalone_stdlib_and_numpy():
    tree = ast.parse((PACKAGE / "client.py").read_text(), feature_version=(3, 7))
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert imported - set(sys.stdlib_module_names) == {"numpy"}


def _fresh_python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=str(PACKAGE.parents[1]))
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_client_file_imports_alone_and_the_adapters_without_the_core():
    # the client as a copied single file: nothing of tls-assist, no cv2
    out = _fresh_python(
        "import sys; sys.path.insert(0, 'tls_assist/integrations'); import client\n"
        "bad = [m for m in sys.modules if m.startswith(('tls_assist', 'cv2', 'onnxruntime', 'yaml'))]\n"
        "print('BAD', bad)")
    assert "BAD []" in out
    # the adapters and the wrapper agent, imported as they are inside LMDrive's environment
    out = _fresh_python(
        "import sys; sys.path.insert(0, '.')\n"
        "import tls_assist.integrations.agent, tls_assist.integrations.lmdrive, tls_assist.integrations.bevdriver\n"
        "sys.path.insert(0, 'tls_assist/integrations/entry'); import tls_assist_agent\n"
        "assert tls_assist_agent.get_entry_point() == 'TlsAssistAgent'\n"
        "core = ('tls_assist.pipeline', 'tls_assist.config', 'cv2', 'onnxruntime', 'yaml', 'carla')\n"
        "print('BAD', [m for m in sys.modules if m.startswith(core)])")
    assert "BAD []" in out
