"""The math libraries' code paths: pinned on import unless the environment says otherwise."""

import json
import os
import subprocess
import sys

import numpy as np

from neorl_torch import code_paths
from neorl_torch.studies.runner import run_study
from neorl_torch.studies.spec import study_from_dict

REPORT = "import json, neorl_torch.code_paths as c; print(json.dumps(c.code_path()))"


def _report(**env):
    environment = {k: v for k, v in os.environ.items()
                   if k not in code_paths.PINS and k != code_paths.CHOICE_VARIABLE}
    child = subprocess.run([sys.executable, "-c", REPORT], env={**environment, **env},
                           capture_output=True, text=True)
    return child


def test_importing_the_package_pins_every_library_and_they_report_it():
    report = json.loads(_report().stdout)
    assert report["choice"] == "pinned"
    assert {k: report[k] for k in code_paths.PINS} == code_paths.PINS
    assert report["torch_cpu_capability"] == "DEFAULT"
    assert report["mkl_branch"] in ("COMPATIBLE", None)  # None: a torch without MKL
    assert report["loaded_before_pin"] == []


def test_a_variable_the_environment_sets_wins_and_native_pins_nothing():
    report = json.loads(_report(MKL_CBWR="AVX2").stdout)
    assert report["MKL_CBWR"] == "AVX2" and report["ATEN_CPU_CAPABILITY"] == "default"
    native = json.loads(_report(NEORL_TORCH_CODE_PATHS="native").stdout)
    assert native["choice"] == "native"
    assert all(native[k] is None for k in code_paths.PINS)
    assert native["mkl_branch"] != "COMPATIBLE"


def test_an_unknown_choice_is_refused_naming_the_variable():
    child = _report(NEORL_TORCH_CODE_PATHS="fast")
    assert child.returncode != 0
    assert "NEORL_TORCH_CODE_PATHS must be 'pinned' or 'native', got 'fast'" in child.stderr


def test_run_files_record_the_code_path_that_made_them(tmp_path):
    study = study_from_dict({"name": "s", "runs": 1, "minutes": 0.02, "seed": 1, "env": {},
                             "arms": [{"name": "rand", "kind": "random"}]})
    run_study(study, tmp_path, workers=1, progress=False)
    with np.load(tmp_path / "runs" / "rand" / "run_0000.npz") as data:
        meta = json.loads(str(data["meta"]))
    assert meta["code_path"] == code_paths.code_path()
    assert meta["code_path"]["choice"] in ("pinned", "native")
