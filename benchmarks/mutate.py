"""Mutation testing of core modules with mutmut, each against its own tests (``make mutate``).

    python benchmarks/mutate.py metrics tile_map     # or no names: every module of TARGETS

mutmut (installed on demand by ``make mutate``, not a dependency: it is not run in CI) plants
small bugs in a module one at a time (an operator, a constant, a dropped argument) and runs the
module's tests against each; a mutant no test fails on "survived". Each module is mutated in a
copy of the tracked files under ``--work`` (mutmut writes a ``mutants/`` folder beside its
config), so the work tree is left alone. Prints, per module, the counts and the survivors'
diffs (also written to ``WORK/<module>/survivors.txt``). docs/reliability.md, "Mutation
testing", lists the last run's results.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: module name -> (source file, its tests)
TARGETS = {
    "metrics": ("neorl_torch/train/metrics.py",
                ["tests/train/test_metrics.py", "tests/train/test_metrics_ends.py",
                 "tests/train/test_metrics_exact.py"]),
    "tile_map": ("neorl_torch/nres/tile_map.py",
                 ["tests/nres/test_tile_map.py", "tests/nres/test_tile_map_exact.py"]),
    "ovf": ("neorl_torch/agent/ovf.py", ["tests/agent/test_ovf.py"]),
    "policy": ("neorl_torch/agent/policy.py",
               ["tests/agent/test_policy.py", "tests/agent/test_anticipated_desire.py"]),
    # Not tests/baselines/test_baselines.py: its game-minute runs take 10 minutes per mutant.
    "linear_q": ("baselines/linear_q.py", ["tests/baselines/test_linear_q_exact.py"]),
}
CONFIG = """
[tool.mutmut]
source_paths = ["{source}"]
also_copy = ["neorl_torch/", "baselines/", "tests/"]
pytest_add_cli_args_test_selection = {tests}
timeout_multiplier = 40.0
"""


#: Writes survivors.txt: the diff of every mutant that survived or that no test ran.
SURVIVORS = """
from pathlib import Path
from mutmut.__main__ import status_by_exit_code, walk_mutatable_files
from mutmut.mutation.data import SourceFileMutationData
from mutmut.mutation.diff_apply import get_diff_for_mutant
out = []
for path in walk_mutatable_files():
    data = SourceFileMutationData(path=path)
    data.load()
    for mutant, code in data.exit_code_by_key.items():
        state = status_by_exit_code[code]
        if state in ("survived", "no tests"):
            out.append(f"## {mutant} ({state})\\n{get_diff_for_mutant(mutant, path=data.path)}\\n")
Path("survivors.txt").write_text("\\n".join(out))
"""


def mutate(name: str, work: Path, children: int) -> None:
    source, tests = TARGETS[name]
    folder = work / name
    shutil.rmtree(folder, ignore_errors=True)
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                           check=True).stdout.split()
    for file in files:
        (folder / file).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / file, folder / file)
    if source.startswith("baselines/"):
        # baselines/ installs as neorl_torch.baselines through the editable install's finder,
        # which would import the work tree's file, not mutmut's mutant: put the copy where
        # the import system looks first (mutants/neorl_torch/baselines).
        shutil.copytree(folder / "baselines", folder / "neorl_torch" / "baselines")
        source = f"neorl_torch/{source}"
    pyproject = folder / "pyproject.toml"
    pyproject.write_text(pyproject.read_text()
                         + CONFIG.format(source=source, tests=str(tests).replace("'", '"')))
    mutmut = [sys.executable, "-m", "mutmut"]
    # One math thread per mutant: mutmut's timeout is in CPU seconds, which idle-spinning
    # OpenMP / OpenBLAS threads fill on a loaded machine (every mutant of the smoothing "timed
    # out" at load 30 without this, equivalent ones included).
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    subprocess.run([*mutmut, "run", "--max-children", str(children)], cwd=folder,
                   stdout=subprocess.DEVNULL, check=True, env=env)
    results = subprocess.run([*mutmut, "results", "--all", "true"], cwd=folder,
                             capture_output=True, text=True).stdout.splitlines()
    status = [line.rsplit(":", 1) for line in results if ":" in line]
    counts: dict[str, int] = {}
    for _, state in status:
        counts[state.strip()] = counts.get(state.strip(), 0) + 1
    total = sum(counts.values())
    killed = counts.get("killed", 0)
    print(f"{name} ({source}): {total} mutants, {killed} killed ({100 * killed / total:.1f} %); "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    # One process for every diff (``mutmut show`` per mutant starts Python each time).
    subprocess.run([sys.executable, "-c", SURVIVORS], cwd=folder, check=True)
    print(f"  survivors' diffs: {folder / 'survivors.txt'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*",
                        help=f"modules to mutate (default: all of {', '.join(TARGETS)})")
    parser.add_argument("--work", type=Path, default=Path("/tmp/neorl-torch-mutate"))
    parser.add_argument("--children", type=int, default=2, help="mutants run at once")
    args = parser.parse_args()
    unknown = [m for m in args.modules if m not in TARGETS]
    if unknown:
        parser.error(f"unknown module {unknown[0]!r}; allowed: {', '.join(TARGETS)}")
    for name in args.modules or list(TARGETS):
        mutate(name, args.work, args.children)


if __name__ == "__main__":
    main()
