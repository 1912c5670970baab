"""Which of the project's float results change with each math library's code path.

    python benchmarks/code_paths_probe.py

Each variable of ``VARIANTS`` is set, one at a time, in a child process with the pinning off
(``NEORL_TORCH_CODE_PATHS=native``) and, last, with it on; each child computes, on fixed inputs of
the project's shapes, the DQN step's products (``baselines/_sgemm.py``), torch's batched products
(DQN acting), the pixel network's grouped convolutions forward and backward, ``Adam`` and
``randn``, and prints their digests. The table says which changed against the libraries' own
choice for this CPU.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

VARIANTS = ({}, {"MKL_CBWR": "COMPATIBLE"}, {"MKL_CBWR": "AVX2"},
            {"OPENBLAS_CORETYPE": "Prescott"}, {"NEORL_TORCH_SGEMM": "scipy"},
            {"ONEDNN_MAX_CPU_ISA": "SSE41"}, {"ATEN_CPU_CAPABILITY": "default"},
            {"NUMBA_CPU_NAME": "generic"})

CHILD = r"""
import hashlib, json
from neorl_torch.threads import single_thread_libraries
single_thread_libraries()
import numpy as np
import torch
from numba import njit
from neorl_torch.baselines import _sgemm
torch.set_num_threads(1)

def digest(x):
    x = x.detach().numpy() if isinstance(x, torch.Tensor) else x
    return hashlib.sha256(np.ascontiguousarray(x).tobytes()).hexdigest()[:12]

@njit
def product(a, b, out, ta, tb):
    _sgemm.sgemm(a, b, out, ta, tb)

rng = np.random.default_rng(0)
def T(*shape):
    return torch.from_numpy(rng.standard_normal(shape, dtype=np.float32))

out = {}
for name, M, K, N, ta, tb in (("step 128x128->128", 128, 128, 128, False, True),
                              ("step 128x128->4", 128, 128, 4, False, True),
                              ("step weight gradient", 128, 64, 128, True, False)):
    a = rng.standard_normal((K, M) if ta else (M, K), dtype=np.float32)
    b = rng.standard_normal((N, K) if tb else (K, N), dtype=np.float32)
    c = np.empty((M, N), np.float32)
    product(a, b, c, ta, tb)
    out[name] = digest(c)
out["torch baddbmm (acting)"] = digest(torch.baddbmm(T(4, 1, 128), T(4, 1, 128),
                                                    T(4, 128, 128).transpose(1, 2)))
R = 4
image = T(64, R, 32, 32).contiguous(memory_format=torch.channels_last)
w1, w2 = T(R * 8, 1, 4, 4).requires_grad_(), T(R * 16, 8, 4, 4).requires_grad_()
h = torch.relu(torch.nn.functional.conv2d(image, w1, stride=2, padding=1, groups=R))
h = torch.relu(torch.nn.functional.conv2d(h, w2, stride=2, padding=1, groups=R))
out["grouped conv forward"] = digest(h)
h.sum().backward()
out["grouped conv backward"] = digest(w1.grad) + digest(w2.grad)
p = T(10_000).requires_grad_()
adam = torch.optim.Adam([p], lr=1e-3)
for _ in range(3):
    p.grad = T(10_000)
    adam.step()
out["torch Adam"] = digest(p)
out["torch randn"] = digest(torch.randn(1000, generator=torch.Generator().manual_seed(0)))
print(json.dumps(out))
"""


def _child(env: dict[str, str]) -> dict[str, str]:
    environment = {k: v for k, v in os.environ.items() if k not in {
        "MKL_CBWR", "OPENBLAS_CORETYPE", "ONEDNN_MAX_CPU_ISA", "ATEN_CPU_CAPABILITY",
        "NEORL_TORCH_CODE_PATHS", "NEORL_TORCH_SGEMM", "NUMBA_CPU_NAME"}}
    result = subprocess.run([sys.executable, "-c", CHILD], env={**environment, **env},
                            capture_output=True, text=True, check=True)
    return json.loads(result.stdout.splitlines()[-1])


def main() -> None:
    rows = [(env, _child({"NEORL_TORCH_CODE_PATHS": "native", **env})) for env in VARIANTS]
    rows.append(({"NEORL_TORCH_CODE_PATHS": "pinned"}, _child({})))
    base = rows[0][1]
    print("changed against the libraries' own choice on this CPU (NEORL_TORCH_CODE_PATHS=native):")
    for env, got in rows[1:]:
        changed = [name for name in base if got[name] != base[name]]
        label = " ".join(f"{k}={v}" for k, v in env.items())
        print(f"  {label:34s} {', '.join(changed) or 'nothing'}")


if __name__ == "__main__":
    main()
