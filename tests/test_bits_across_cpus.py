"""The same bits whatever code path the math libraries pick (neorl_torch.code_paths).

Each case runs in a subprocess of its own, as the libraries read their code path when they load:
a tiny DQN NRES study, a tiny pixel DQN study on the water maze (torch's convolutions, Adam) and
a few steps of the maze encoder's training, with their agents saved, and digests every run
file's rewards and catches, every agent's state and the encoder's weights. With the code paths
pinned (the default), the digests must not change when the compiled kernels are built for the
baseline x86-64 CPU instead of this one (``NUMBA_CPU_NAME=generic``: no AVX, no FMA), glibc's
maths picks its non-FMA variants and numpy its non-AVX loops: what is not pinned does not depend
on the CPU. (What is pinned cannot be tried on another CPU here; docs/reliability.md says what
holds it.)
The DQN NRES study must change when MKL runs its own choice of branch for this CPU
(``MKL_CBWR=AUTO``, what another CPU's MKL might pick, every other pin kept), which shows the
digests see such a change. The pinned subprocess serves both tests: three subprocesses in all.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from neorl_torch import code_paths

CHILD = r"""
import hashlib, json, sys
from pathlib import Path
import neorl_torch  # pins the code paths (unless NEORL_TORCH_CODE_PATHS=native)
from neorl_torch.threads import single_thread_libraries
single_thread_libraries()
import numpy as np
import torch
torch.set_num_threads(1)
from neorl_torch.code_paths import code_path
from neorl_torch.studies.runner import run_study
from neorl_torch.studies.spec import study_from_dict

out = Path(sys.argv[1])
cases = sys.argv[2].split(",")
digests = {}
def digest(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a)).tobytes())
    return h.hexdigest()[:16]

STUDIES = {
    "dqn-nres": {"task": "waterworld", "params": {"observation": "nres", "hidden": 32,
                                                  "learning_starts": 100, "batch_size": 16}},
    "dqn-pixels": {"task": "watermaze", "params": {"observation": "pixels", "conv_channels": 2,
                                                   "conv_hidden": 16, "learning_starts": 50,
                                                   "batch_size": 8, "train_every": 8}},
}
for case in cases:
    if case in STUDIES:
        spec = STUDIES[case]
        study = study_from_dict({"name": case, "task": spec["task"], "runs": 2,
                                 "minutes": 0.1, "seed": 5, "save_agents": True, "env": {},
                                 "arms": [{"name": "dqn", "kind": "dqn",
                                           "params": spec["params"]}]})
        folder = out / case
        run_study(study, folder, workers=1, progress=False)
        for f in sorted((folder / "runs").glob("*/*.npz")):
            with np.load(f) as d:
                digests[f"{case}/runs/{f.name}"] = digest(
                    *(d[k].astype(np.float64) for k in ("rewards", "green", "red") if k in d))
        for f in sorted((folder / "agents").glob("*/*.pt")):
            digests[f"{case}/agents/{f.name}"] = torch.load(f, weights_only=True)["state_sha256"]
    elif case == "encoder":
        from neorl_torch.envs.maze_encoder import EncoderConfig, train_encoder
        config = EncoderConfig(num_worlds=2, steps_per_world=64, eval_worlds=1, epochs=2,
                               batch_size=16, channels=(4, 4), decoder_hidden=8)
        model, _ = train_encoder(config)
        digests["encoder"] = digest(*(p.detach().numpy() for p in model.state_dict().values()))
print(json.dumps({"digests": digests, "code_path": code_path()}))
"""

#: Every case, in one subprocess per code path.
CASES = ("dqn-nres", "dqn-pixels", "encoder")
#: This CPU made to look like an older one to what is not pinned: numba's kernels compiled for
#: the baseline x86-64 CPU (no AVX, no FMA), glibc's maths without its AVX2 and FMA variants,
#: numpy's loops without their AVX ones.
OLDER_CPU = {"NUMBA_CPU_NAME": "generic", "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX",
             "NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512_SKX AVX2 FMA3 F16C AVX"}


def _run(tmp_path: Path, name: str, env: dict[str, str], cases=CASES) -> dict:
    environment = {k: v for k, v in os.environ.items()
                   if k not in code_paths.PINS and k != code_paths.CHOICE_VARIABLE}
    environment.update(env)
    out = tmp_path / name
    child = subprocess.run([sys.executable, "-c", CHILD, str(out), ",".join(cases)],
                           env=environment, capture_output=True, text=True, timeout=900)
    assert child.returncode == 0, child.stderr[-3000:]
    return json.loads(child.stdout.splitlines()[-1])


@pytest.fixture(scope="module")
def pinned(tmp_path_factory) -> dict:
    """Every case with the code paths pinned (the default): the digests both tests hold to."""
    return _run(tmp_path_factory.mktemp("bits"), "pinned", {})


def test_run_files_agents_and_encoder_do_not_depend_on_the_code_path(pinned, tmp_path):
    assert pinned["code_path"]["mkl_branch"] in ("COMPATIBLE", None)
    assert pinned["code_path"]["torch_cpu_capability"] == "DEFAULT"
    expected = pinned["digests"]
    assert len(expected) == 2 * 2 * 2 + 1  # 2 studies x 2 runs x (run file, agent), encoder
    got = _run(tmp_path, "older-cpu", OLDER_CPU)["digests"]
    changed = sorted(k for k in expected if got.get(k) != expected[k])
    assert not changed, f"{OLDER_CPU} changed {changed}"


def test_the_digests_see_a_code_path_change(pinned, tmp_path):
    # MKL's own choice on this CPU (AUTO, what the native code paths use) against the pinned
    # COMPATIBLE branch, every other pin kept: one variable apart, as another CPU's MKL might be.
    auto = _run(tmp_path, "mkl-auto", {"MKL_CBWR": "AUTO"}, ("dqn-nres",))
    assert auto["code_path"]["MKL_CBWR"] == "AUTO" and auto["code_path"]["choice"] == "pinned"
    assert pinned["code_path"]["MKL_CBWR"] == "COMPATIBLE"
    agents = [k for k in auto["digests"] if "/agents/" in k]
    assert len(agents) == 2
    assert any(auto["digests"][k] != pinned["digests"][k] for k in agents), (
        "MKL's AUTO and COMPATIBLE branches gave the same agents: the test cannot see a "
        "code path change on this CPU")
