"""``neorl-torch watch``: a video of one saved agent in a fresh world, with its value map.

Each frame shows, side by side:

- the world as a person sees it (walls drawn; WaterWorld's creeps, or the water maze's cues and
  its hidden platform), with the catches of the last half second ringed in their colour (the
  maze: the platform reaches);
- the agent's value map of the moment: ``max_a Q(x, a)`` with the agent placed at each cell of a
  grid over the arena and everything else as it is (for neoRL the desire-weighted sum of OVFs,
  for DQN and linear Q their Q-values), with a colour bar;
- on the water maze also the pixels the agent's encoder sees and, for a latent neoRL agent, its
  latent point (with a trail) inside the tile bounds.

Between frames the agent acts (and, unless ``learning`` is off, learns) as in training.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from neorl_torch import keys
from neorl_torch.train import draw
from neorl_torch.train.saved_agent import SavedAgent

#: Side of each panel (pixels).
PANEL = 240
#: Game seconds a catch stays ringed.
MARK_SECONDS = 0.5


def grid_points(world_size: float, grid: int) -> torch.Tensor:
    """Cell centres of a grid x grid cover of [0, W]^2, [grid^2, 2] (rows y, columns x)."""
    centres = (torch.arange(grid, dtype=torch.float32) + 0.5) * (world_size / grid)
    gy, gx = torch.meshgrid(centres, centres, indexing="ij")
    return torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1)


def placed_states(env: Any, state: TensorDictBase, world: int, points: torch.Tensor
                  ) -> TensorDictBase:
    """World ``world``'s state N times, with the agent at each of ``points`` [N, 2].

    What the agent reads of its own position moves with it: the flat observation's first two
    entries (WaterWorld) or the rendered pixels (the water maze).
    """
    N = points.shape[0]
    snapshot = state[world].exclude(keys.NEXT, keys.PRE_RESET)
    placed = snapshot.expand(N).clone()
    placed.set(keys.AGENT_POSITION, points.clone())
    if keys.OBSERVATION in placed.keys():
        obs = placed.get(keys.OBSERVATION)
        obs[:, 0:2] = points
    if keys.PIXELS in placed.keys():
        pixels = env.maze.pixels(points.numpy().astype(np.float64))
        placed.set(keys.PIXELS, torch.from_numpy(pixels))
    return placed


def value_grid(agent: SavedAgent, env: Any, state: TensorDictBase, world: int, grid: int
               ) -> np.ndarray:
    """The agent's ``max_a Q`` over a grid of agent positions, [grid, grid] (rows y)."""
    points = grid_points(env.config.world_size, grid)
    q = agent.values_at(world, placed_states(env, state, world, points))
    return q.amax(dim=-1).view(grid, grid).numpy()


class _Marks:
    """Catches to ring: (position, colour, game step when caught)."""

    def __init__(self) -> None:
        self.items: list[tuple[np.ndarray, tuple[int, int, int], int]] = []

    def add(self, next_state: TensorDictBase, world: int, step: int) -> tuple[int, int]:
        """Take one step's catches; returns (green, red) caught in it."""
        if keys.REACHED in next_state.keys():
            if bool(next_state.get(keys.REACHED)[world]):
                where = next_state.get((keys.PRE_RESET, keys.AGENT_POSITION))[world].numpy()
                self.items.append((where, (40, 160, 40), step))
                return 1, 0
            return 0, 0
        caught = next_state.get(keys.CAUGHT)[world]
        kinds = next_state.get(keys.CONTACT_KIND)[world]
        where = next_state.get(keys.CONTACT_POSITION)[world]
        green = red = 0
        for c in torch.nonzero(caught).flatten().tolist():
            is_green = int(kinds[c]) == 0
            green, red = green + is_green, red + (not is_green)
            self.items.append((where[c].numpy(), (0, 200, 0) if is_green else (220, 0, 0), step))
        return green, red

    def draw(self, image: np.ndarray, scale: float, radius: float, step: int, keep: int) -> None:
        self.items = [m for m in self.items if step - m[2] < keep]
        for where, colour, _ in self.items:
            draw.ring(image, where * scale, radius * scale, colour, width=3.0)


def _latent_panel(modality: Any, trail: list[np.ndarray], size: int) -> np.ndarray:
    """The latent plane inside the tile bounds: the trail (grey) and the current point (blue)."""
    image = np.full((size, size, 3), 255, dtype=np.uint8)
    lo = modality.navigation_map.lo.numpy()
    hi = modality.navigation_map.hi.numpy()
    finest = max(modality.resolutions)
    for i in range(1, finest):
        at = int(i * size / finest)
        image[at, :], image[:, at] = (225, 225, 225), (225, 225, 225)
    image[[0, -1], :], image[:, [0, -1]] = (90, 90, 90), (90, 90, 90)
    for k, point in enumerate(trail):
        unit = np.clip((point - lo) / (hi - lo), 0, 1) * (size - 1)
        last = k == len(trail) - 1
        draw.disc(image, unit, 5.0 if last else 1.5, (60, 60, 200) if last else (150, 150, 150),
                  edge=None)
    return image


def watch(
    agent: SavedAgent,
    out: str | Path,
    seconds: float = 10.0,
    fps: float = 25.0,
    seed: int | None = None,
    learning: bool = True,
    desire: Sequence[float] | None = None,
    grid: int = 40,
) -> int:
    """Write a video of run 0 of ``agent`` (load one run) acting in a fresh world.

    Args:
        agent: saved agents (the first run in the batch is shown; all of them act).
        out: ``.mp4`` or ``.gif`` file.
        seconds (float): game seconds to show; the video has ``round(seconds * fps)`` frames
            and plays in game time.
        fps (float): frames per second.
        seed (int, optional): the world's seed (default: the eval seed of the arm's).
        learning (bool): keep learning while watched (kinds that can).
        desire (pair of float, optional): neoRL only: desire (green, red) to watch with.
        grid (int): cells per side of the value map.

    Returns:
        int: frames written.
    """
    from neorl_torch.playback.evaluate import playback_env
    from neorl_torch.playback.video import VideoWriter

    if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a number > 0, got seconds={seconds!r}")
    frames = max(1, round(seconds * fps))
    env, seed, learning = playback_env(agent, seed, desire, learning)
    sps = env.config.steps_per_second
    W = env.config.world_size
    scale = PANEL / W
    maze = agent.task == "watermaze"
    radius = env.config.platform_radius * 1.6 if maze else env.config.radius * 1.6
    latent = [m for m in getattr(agent.policy, "modalities", ()) if hasattr(m, "encode")]
    marks, trail = _Marks(), []
    caught = np.zeros(2, dtype=np.int64)
    td = env.reset()
    step = 0
    writer = VideoWriter(out, fps)
    try:
        for i in range(frames):
            target = round((i + 1) * sps / fps)
            transitions = []
            while step < target:
                td = agent(td)
                td = env.step(td)
                transitions.append(td.clone())
                caught += marks.add(td.get(keys.NEXT), 0, step)
                td = td.get(keys.NEXT).clone()
                step += 1
            if learning and transitions:
                common = set(transitions[0].keys(True, True))
                for t in transitions[1:]:
                    common &= set(t.keys(True, True))
                agent.learn(torch.stack([t.select(*common) for t in transitions], dim=1))
            world = draw.scaled(env.render(0), PANEL)  # the env draws the walls
            marks.draw(world, scale, radius, step, max(1, round(MARK_SECONDS * sps)))
            values = value_grid(agent, env, td, 0, grid)
            creeps = (None, None) if maze else (td.get(keys.CREEP_POSITION)[0].numpy(),
                                                td.get(keys.CREEP_KIND)[0].numpy())
            vmap = draw.value_map_image(values, *creeps, td.get(keys.AGENT_POSITION)[0].numpy(),
                                        W, size=PANEL)
            panels = [draw.labelled(world, f"world (run {agent.run_ids[0]})"),
                      draw.labelled(vmap, "value map: max_a Q at each agent position")]
            if maze:
                pixels = td.get(keys.PIXELS)[0, 0].numpy()
                grey = (np.clip(pixels, 0, 1) * 255).astype(np.uint8)
                panels.append(draw.labelled(
                    draw.scaled(np.repeat(grey[..., None], 3, axis=-1), PANEL),
                    f"pixels the agent sees ({grey.shape[0]}x{grey.shape[1]})"))
                if latent:
                    m = latent[0]
                    point = m.encode(td.get(m.observation_key)[:1], 1)[0, list(m.dims)].numpy()
                    trail = [*trail[-99:], point]
                    panels.append(draw.labelled(_latent_panel(m, trail, PANEL),
                                                f"latent point ({m.name})"))
            frame = draw.side_by_side(panels)
            what = ("reaches" if maze else "green") + f" {caught[0]}" + (
                "" if maze else f"  red {caught[1]}")
            head = np.full((18, frame.shape[1], 3), 255, dtype=np.uint8)
            draw.text(head, f"{agent.config.get('arm', agent.kind)} ({agent.kind})   "
                      f"t = {step / sps:6.2f} s   {what}", (4, 3))
            writer.append(np.concatenate([head, frame], axis=0))
    finally:
        writer.close()
    return writer.frames
