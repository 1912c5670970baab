"""The package's layers: every import between them goes one way, and the packaging maps them."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import neorl_torch

ROOT = Path(__file__).resolve().parents[1]

#: Bottom to top, as neorl_torch/__init__.py's docstring lists them. A module may import from
#: its own unit and from units of a lower rank only; units of one rank are independent.
LAYERS = [
    ("base", ("neorl_torch", "neorl_torch.keys", "neorl_torch.config", "neorl_torch.threads",
              "neorl_torch.compiled", "neorl_torch.kernel_flags", "neorl_torch.code_paths",
              "neorl_torch.configs")),
    ("envs", ("neorl_torch.envs",)),
    ("nres", ("neorl_torch.nres",)),
    ("agent", ("neorl_torch.agent",)),
    ("train", ("neorl_torch.train",)),
    ("baselines", ("neorl_torch.baselines",)),
    ("studies", ("neorl_torch.studies",)),
    ("playback", ("neorl_torch.playback",)),
    ("gymnav", ("neorl_torch.gymnav",)),
    ("cli", ("neorl_torch.cli", "neorl_torch.docs_configs")),
]
RANK = {"base": 0, "envs": 1, "nres": 1, "agent": 2, "train": 3, "baselines": 4, "studies": 5,
        "playback": 5, "gymnav": 5, "cli": 6}
#: Where each package's files are in the repository.
FOLDERS = {"neorl_torch": ROOT / "neorl_torch", "neorl_torch.baselines": ROOT / "baselines",
           "neorl_torch.configs": ROOT / "configs"}


def _modules() -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    modules = {}
    for package, folder in FOLDERS.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join([package, *parts])] = path
    return modules


MODULES = _modules()


def _unit(module: str) -> str:
    """The layer unit of a module of the package (the longest matching prefix)."""
    best, length = None, -1
    for unit, prefixes in LAYERS:
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > length:
                best, length = unit, len(prefix)
    assert best is not None, f"module {module} is in no layer"
    return best


def _imports(module: str, path: Path) -> list[tuple[int, str]]:
    """(line, imported module) of every import in a file, nested ones included."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            found.append((node.lineno, name))
            # ``from package import submodule`` imports the submodule.
            found += [(node.lineno, f"{name}.{alias.name}") for alias in node.names
                      if f"{name}.{alias.name}" in MODULES]
    return found


def test_every_module_is_in_a_layer_and_the_docstring_lists_the_layers():
    for module in MODULES:
        _unit(module)
    doc = neorl_torch.__doc__
    positions = [doc.index(f":mod:`neorl_torch.{name}`") for name in
                 ("keys", "envs", "agent", "train", "baselines", "studies", "cli")]
    assert positions == sorted(positions)


def test_imports_between_layers_go_one_way():
    upward = []
    for module, path in MODULES.items():
        unit = _unit(module)
        for line, target in _imports(module, path):
            if target == "baselines" or target.startswith("baselines."):
                upward.append(f"{path.relative_to(ROOT)}:{line} imports top-level {target}")
                continue
            if not (target == "neorl_torch" or target.startswith("neorl_torch.")):
                continue
            other = _unit(target)
            if other != unit and RANK[other] >= RANK[unit]:
                upward.append(f"{path.relative_to(ROOT)}:{line}: {unit} imports {other} ({target})")
    assert not upward, "imports against the layer order:\n" + "\n".join(upward)


def test_the_layer_check_sees_an_upward_import(tmp_path):
    # The check itself must be able to fail: an agent module importing the trainer.
    path = tmp_path / "bad.py"
    path.write_text("def f():\n    from neorl_torch.train.trainer import NeoRLTrainer\n")
    targets = [t for _, t in _imports("neorl_torch.agent.bad", path)]
    assert "neorl_torch.train.trainer" in targets
    assert RANK[_unit("neorl_torch.train.trainer")] > RANK[_unit("neorl_torch.agent.bad")]


def test_no_module_imports_by_name_at_run_time():
    # importlib.import_module("...") hides an import from this check (and from readers).
    hidden = [str(path.relative_to(ROOT)) for path in MODULES.values()
              if "import_module" in path.read_text()]
    assert not hidden


def test_repository_scripts_use_the_installed_baselines_name():
    offenders = []
    for folder in ("tests", "benchmarks"):
        for path in (ROOT / folder).rglob("*.py"):
            for line, target in _imports(path.stem, path):
                if target == "baselines" or target.startswith("baselines."):
                    offenders.append(f"{path.relative_to(ROOT)}:{line}")
    assert not offenders


def test_pyproject_lists_every_package_folder():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(project["tool"]["setuptools"]["packages"])
    packages = {m for m, p in MODULES.items() if p.name == "__init__.py"}
    assert listed == packages
    assert project["tool"]["setuptools"]["package-dir"] == {
        "neorl_torch.baselines": "baselines", "neorl_torch.configs": "configs"}


def test_shipped_configs_resolve_by_name(tmp_path, monkeypatch):
    from neorl_torch.config import ConfigError, config_path, shipped_configs

    monkeypatch.chdir(tmp_path)  # outside the clone: no configs/ folder here
    assert "quickstart" in shipped_configs()
    assert config_path("quickstart").read_text() == (ROOT / "configs/quickstart.yaml").read_text()
    with pytest.raises(ConfigError, match=r"neither a file nor a shipped config.*quickstart"):
        config_path("no-such-config")
    with pytest.raises(ConfigError, match="does not exist"):
        config_path("some/folder/quickstart.yaml")
    (tmp_path / "mine.yaml").write_text("name: mine\n")
    assert config_path("mine.yaml") == Path("mine.yaml")


def test_import_registers_the_env_without_torch():
    code = ("import sys, neorl_torch, gymnasium as gym\n"
            "assert 'torch' not in sys.modules and 'neorl_torch.envs' not in sys.modules\n"
            "env = gym.make('neorl_torch/WaterWorld-v0')\n"
            "print(env.unwrapped.__class__.__name__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "WaterWorldEnv"


def test_cli_version():
    out = subprocess.run([sys.executable, "-m", "neorl_torch.cli", "--version"],
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"neorl-torch {neorl_torch.__version__}"
