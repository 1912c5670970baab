"""An anticipated desire (the water maze's) is the learned reward per tile times the green desire.

The maze agent's desire for the platform comes from the reward it learned per tile, scaled by
the first desire component (green: the desire for reward); the second (red, aversion) plays no
part. Tested with other desires per run, so a mix-up of the two components shows.
"""

import torch
from tensordict import TensorDict

from neorl_torch.agent.policy import NeoRLAgent
from neorl_torch.nres.modalities import PlaceCells


def test_anticipated_desire_weights_the_learned_reward_by_the_green_desire_only():
    pc = PlaceCells(250.0, [2], desire_source="anticipated")  # K = 4 tiles
    agent = NeoRLAgent([pc], num_runs=2, desire=[[2.0, -3.0], [0.5, 7.0]], backend="torch")
    agent.reward_sum_pc.copy_(torch.tensor([[1.0, 0.0, 3.0, -2.0], [4.0, 1.0, 0.0, 0.0]]))
    agent.reward_count_pc.copy_(torch.tensor([[1.0, 0.0, 2.0, 4.0], [2.0, 1.0, 0.0, 0.0]]))
    tiles, value = agent.desire(pc, TensorDict({}, batch_size=[2]))
    # learned reward per tile (sum / count, 0 where unseen) times each run's green desire
    expected = torch.tensor([[1.0 * 2.0, 0.0, 1.5 * 2.0, -0.5 * 2.0],
                             [2.0 * 0.5, 1.0 * 0.5, 0.0, 0.0]])
    S = pc.num_streams
    assert tiles.shape == value.shape == (2, S, 4)
    torch.testing.assert_close(value, expected.unsqueeze(1).expand(2, S, 4))
    torch.testing.assert_close(tiles[0, 0], torch.arange(4))
    agent.set_desire([0.0, -1.0])  # no desire for reward: no purposive pull anywhere
    assert not agent.desire(pc, TensorDict({}, batch_size=[2]))[1].any()
