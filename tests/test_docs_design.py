"""docs/design.md keeps up with the repository: every config in its table, every twin's files.

The table of compiled twins names, per component, the reference, the twin and the tests that
hold them equal; each file it names must exist, and each kernel module of the package must be in
it, so a new twin cannot arrive without its row.
"""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = (ROOT / "docs" / "design.md").read_text()


def _section(title: str) -> str:
    start = DESIGN.index(f"## {title}\n")
    end = DESIGN.find("\n## ", start + 1)
    return DESIGN[start:end]


def test_every_config_is_in_the_studies_table():
    listed = set(re.findall(r"^\| `([\w-]+)` \|", _section("Studies"), flags=re.M))
    shipped = {p.stem for p in (ROOT / "configs").glob("*.yaml")}
    assert shipped == listed, f"missing {sorted(shipped - listed)}, gone {sorted(listed - shipped)}"


def test_the_twins_table_names_files_that_exist_and_every_kernel_module():
    rows = [line for line in _section("Reference code and compiled twins").splitlines()
            if line.startswith("| ") and not line.startswith("| component")]
    assert len(rows) >= 6
    named = set()
    for row in rows:
        for path in re.findall(r"`((?:envs|agent|train|baselines|tests)/[\w/]+\.py)", row):
            full = ROOT / ("neorl_torch/" + path if path.split("/")[0] in
                           ("envs", "agent", "train") else path)
            assert full.exists(), f"docs/design.md names {path}, which does not exist"
            named.add(full.name)
        assert "tests/" in row, f"a twin without the test that holds it: {row}"
    kernels = {p.name for folder in ("neorl_torch", "baselines")
               for p in (ROOT / folder).rglob("*.py") if "@njit" in p.read_text()}
    assert kernels <= named, f"kernel modules without a row: {sorted(kernels - named)}"
