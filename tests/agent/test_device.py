"""Devices: DQN and neoRL's torch backend on a CUDA GPU where there is one, checked choices here."""

import pytest
import torch

from neorl_torch.agent.config import AgentConfig
from neorl_torch.agent.ovf import check_device
from neorl_torch.config import ConfigError

CUDA = torch.cuda.is_available()
NO_GPU = "no CUDA GPU here: the GPU path of DQN and of neoRL's torch backend runs only with one"


def test_device_choices_are_checked():
    assert check_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="device must be 'cpu' or a CUDA device"):
        check_device("tpu")
    if not CUDA:
        with pytest.raises(ValueError, match="torch sees no CUDA GPU"):
            check_device("cuda")
    with pytest.raises(ConfigError, match=r"agent.device must be 'cpu' or a CUDA device"):
        AgentConfig(device="gpu").validate()
    with pytest.raises(ConfigError, match=r"backend='numba' runs on the CPU"):
        AgentConfig(device="cuda", backend="numba").validate()


@pytest.mark.skipif(not CUDA, reason=NO_GPU)
def test_neorl_torch_backend_on_cuda_matches_the_cpu():
    from neorl_torch.train.config import TrainConfig
    from neorl_torch.train.trainer import NeoRLTrainer

    results = {}
    for device in ("cpu", "cuda"):
        agent = AgentConfig(resolutions=[1, 3, 7], backend="torch", device=device)
        config = TrainConfig(name="gpu", runs=2, minutes=0.05, seed=2, agent=agent)
        trainer = NeoRLTrainer(config, None, tensorboard=False, progress=False, lean=False)
        result = trainer.train()
        assert trainer.agent.layers["pc"].weights.device.type == device
        results[device] = (result.rewards, {k: v.cpu() for k, v in
                                            trainer.agent.state_dict().items()})
    (r_cpu, w_cpu), (r_gpu, w_gpu) = results["cpu"], results["cuda"]
    assert (r_cpu == r_gpu).all()
    for name, value in w_cpu.items():
        torch.testing.assert_close(w_gpu[name], value, rtol=1e-4, atol=1e-5)


@pytest.mark.skipif(not CUDA, reason=NO_GPU)
def test_dqn_chunk_runs_on_cuda():
    from neorl_torch.studies.arms import run_chunk
    from neorl_torch.train.chunks import ChunkRequest

    request = ChunkRequest(arm="dqn", kind="dqn", run_ids=[0, 1], seed=1, minutes=0.5,
                           params={"observation": "nres", "hidden": 16, "learning_starts": 100},
                           device="cuda", save_agents=True)
    result = run_chunk(request)
    assert result.rewards.shape == (2, 150) and len(result.agents) == 2
