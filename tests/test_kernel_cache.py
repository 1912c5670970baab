"""Cached numba kernels that compile in code from other modules name those modules' digest.

numba stores a ``cache=True`` kernel on disk keyed to its own file's time stamp and size, and the
kernel holds the compiled code of every jitted function and constant it took from other modules.
After an edit (or a ``git pull``) of such a module in an editable install, kernels cached before
it would keep running the old code. So each kernel module that imports from the package sets
``KERNEL_DEPENDENCIES_SHA256`` to the digest of the modules it imports from: an edit there fails
this test until the constant is updated, and updating it changes the importing file, which makes
numba compile its kernels afresh.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONSTANT = "KERNEL_DEPENDENCIES_SHA256"


def _kernel_modules() -> list[Path]:
    files = [f for folder in ("neorl_torch", "baselines")
             for f in sorted((REPO / folder).rglob("*.py"))]
    return [f for f in files if "cache=True" in f.read_text()]


def _dependencies(tree: ast.Module) -> list[str]:
    """The package modules a module imports from (anywhere in it), sorted."""
    imports = [node for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    # a relative import would escape the digest; the package writes absolute ones
    assert all(node.level == 0 for node in imports), "a kernel module imports relatively"
    return sorted({node.module for node in imports
                   if node.module.split(".")[0] == "neorl_torch"})


def dependencies_digest(modules: list[str]) -> str:
    """First 16 hex digits of SHA-256 over each module's name and source bytes, in order."""
    digest = hashlib.sha256()
    for name in modules:
        origin = importlib.util.find_spec(name).origin
        digest.update(name.encode() + b"\0" + Path(origin).read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def _declared(tree: ast.Module) -> str | None:
    for node in tree.body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name) and node.targets[0].id == CONSTANT
                and isinstance(node.value, ast.Constant)):
            return node.value.value
    return None


def test_the_kernel_modules_are_found():
    names = {f.name for f in _kernel_modules()}
    assert {"_ovf_kernels.py", "_engine_kernels.py", "dqn_step.py", "dqn_lazy.py"} <= names


@pytest.mark.parametrize("path", _kernel_modules(), ids=lambda p: str(p.relative_to(REPO)))
def test_a_kernel_module_names_the_digest_of_what_it_compiles_in(path):
    tree = ast.parse(path.read_text())
    modules = _dependencies(tree)
    declared = _declared(tree)
    if not modules:
        assert declared is None, f"{path.name} imports nothing from the package; drop {CONSTANT}"
        return
    wanted = dependencies_digest(modules)
    assert declared == wanted, (
        f"{path.relative_to(REPO)} compiles in code of {', '.join(modules)}, which changed (or "
        f"{CONSTANT} is missing): numba's cache sees only this file, so set "
        f"{CONSTANT} = {wanted!r} in it, and its kernels are compiled afresh")


def test_the_digest_follows_a_dependency_edit(tmp_path, monkeypatch):
    package = tmp_path / "neorl_torch_probe"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "kernels.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    before = dependencies_digest(["neorl_torch_probe.kernels"])
    (package / "kernels.py").write_text("X = 2\n")
    assert dependencies_digest(["neorl_torch_probe.kernels"]) != before
