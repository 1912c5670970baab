"""Why does neoRL decline in WaterWorld? Train R runs and measure the mechanism per time window.

Per window of game minutes it prints, averaged over runs:

- ``R/s``, ``green/s``, ``red/s``, board resets per minute, red share of the creeps on the board;
- ``wall``: share of steps with the agent touching a wall (within 1 px of its bound), ``slow``:
  share of steps with speed below 50 px/s (a trapped agent sits still against a wall);
- the desire-weighted action value split by who pulls: the green creeps' part and the red creeps'
  part, per modality and resolution. ``spread`` is max over actions minus min over actions of a
  part (how strongly it prefers one action); ``veto`` is the share of steps where the greedy
  action of the whole sum differs from the greedy action of the green part alone (the reds
  overrode the pursuit of green).

    python benchmarks/decline_probe.py --runs 8 --minutes 30 --seed 100 \
        --agent '{"modalities": ["pc", "ovc"]}'
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from neorl_torch import keys
from neorl_torch.agent.config import AgentConfig
from neorl_torch.train.config import TrainConfig
from neorl_torch.train.trainer import NeoRLTrainer


def parts(agent, state, kind_mask):
    """Desire-weighted action values [R, A] of the elements of one kind, per (modality, res)."""
    out = {}
    for m in agent.modalities:
        tiles, desire = agent.desire(m, state)
        phi = m.features(state)
        kinds = state.get(keys.CREEP_KIND)  # [R, C]
        res = m.navigation_map.resolution_of_feature()[tiles]  # [R, S, D]
        R, S, D = tiles.shape
        if m.name == "pc":
            # PC: one stream, the creeps' tiles concatenated per creep (D = C * M or C * 4M).
            C = kinds.shape[1]
            element_kind = kinds.repeat_interleave(D // C, dim=1).view(R, 1, D)
        else:
            element_kind = kinds.view(R, S, 1).expand(R, S, D)
        for i, n in enumerate(m.navigation_map.resolutions):
            keep = (res == i) & (element_kind == kind_mask)
            out[(m.name, n)] = agent.layers[m.name].action_values(
                phi, tiles, desire * keep.to(desire.dtype)
            )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--window", type=float, default=5.0, help="game minutes per window")
    parser.add_argument("--agent", default="{}", help="AgentConfig fields as JSON")
    parser.add_argument("--every", type=int, default=5, help="probe every n-th step")
    parser.add_argument("--out", help="append the windows as JSON lines to this file")
    parser.add_argument("--flip-after", type=float, default=None,
                        help="swap the desire of green and red after these game minutes")
    args = parser.parse_args()
    agent_config = AgentConfig(**json.loads(args.agent))
    config = TrainConfig(
        name="probe", runs=args.runs, minutes=args.minutes, seed=args.seed, agent=agent_config,
        value_map_every_minutes=0, checkpoint_every_seconds=1e9,
    )
    windows: dict[int, dict[str, list]] = {}
    world = config.world_config()
    lo, hi = world.radius, world.world_size - world.radius

    def on_batch(trainer: NeoRLTrainer, batch) -> None:
        w = int(trainer.step / trainer.steps_per_second / 60 / args.window)
        acc = windows.setdefault(w, {})
        nxt = batch.get(keys.NEXT)
        acc.setdefault("steps", []).append(batch.batch_size[1])
        acc.setdefault("resets", []).append(nxt.get(keys.BOARD_RESET).sum(1).numpy())
        kinds = batch.get(keys.CREEP_KIND).float()
        acc.setdefault("red_share", []).append(kinds.mean(dim=(1, 2)).numpy())
        pos = batch.get(keys.AGENT_POSITION)
        vel = batch.get(keys.AGENT_VELOCITY)
        at_wall = ((pos <= lo + 1) | (pos >= hi - 1)).any(-1).float().mean(1)
        slow = (vel.norm(dim=-1) < 50).float().mean(1)
        # Board composition: reds on the board in the state the step starts from, and the
        # reward of the step, so the rate can be split by how many reds the agent faces.
        reds = batch.get(keys.CREEP_KIND).sum(-1)  # [R, T]
        reward = nxt.get(keys.REWARD).reshape(reds.shape)
        green_caught = (nxt.get(keys.CAUGHT) & (nxt.get(keys.CONTACT_KIND) == 0)).sum(-1)
        for k in range(4):
            on = reds == k
            acc.setdefault(f"time{k}", []).append(on.float().sum(1).numpy())
            acc.setdefault(f"reward{k}", []).append((reward * on).sum(1).numpy())
            acc.setdefault(f"green{k}", []).append((green_caught * on).sum(1).float().numpy())
        acc.setdefault("wall", []).append(at_wall.numpy())
        acc.setdefault("slow", []).append(slow.numpy())
        for t in range(0, batch.batch_size[1], args.every):
            state = batch[:, t]
            green = parts(trainer.agent, state, 0)
            red = parts(trainer.agent, state, 1)
            g_total = sum(green.values())
            r_total = sum(red.values())
            total = g_total + r_total
            has_green = (state.get(keys.CREEP_KIND) == 0).any(1)
            veto = (total.argmax(1) != g_total.argmax(1)) & has_green
            acc.setdefault("veto", []).append(veto.float().numpy())
            for name, part in (("g", green), ("r", red)):
                for key, q in part.items():
                    spread = (q.amax(1) - q.amin(1)).numpy()
                    acc.setdefault(f"{name}{key[0]}{key[1]}", []).append(spread)
            acc.setdefault("gsum", []).append((g_total.amax(1) - g_total.amin(1)).numpy())
            acc.setdefault("rsum", []).append((r_total.amax(1) - r_total.amin(1)).numpy())

    distances = (24.0, 48.0, 96.0, 144.0, 200.0)
    fields: dict[int, dict[str, float]] = {}

    def field(trainer: NeoRLTrainer) -> dict[str, float]:
        """OVC: one creep's value field max_a sum_k share_k Q_k(x, a), per resolution, by |x|."""
        agent = trainer.agent
        if "ovc" not in agent.layers:
            return {}
        m = next(m for m in agent.modalities if m.name == "ovc")
        angles = torch.arange(16) * (2 * torch.pi / 16)
        unit = torch.stack([angles.cos(), angles.sin()], dim=-1)
        points = torch.cat([d * unit for d in distances]).double()  # [5 * 16, 2]
        phi = m.navigation_map.indices(points).expand(agent.num_runs, -1, -1)
        q = agent.layers["ovc"].values(phi)  # [R, Q, A, K]
        res = m.navigation_map.resolution_of_feature()[m._origin_tiles]
        out = {}
        for i, n in enumerate(m.navigation_map.resolutions):
            keep = res == i
            v = (q[..., m._origin_tiles[keep]] * m._origin_shares[keep]).sum(-1)  # [R, Q, A]
            best = v.amax(-1).view(agent.num_runs, len(distances), 16).mean(dim=(0, 2))
            spread = (v.amax(-1) - v.amin(-1)).view(agent.num_runs, len(distances), 16)
            spread = spread.mean(dim=(0, 2))
            for d, b, s in zip(distances, best.tolist(), spread.tolist(), strict=True):
                out[f"N{n}@{d:g}"] = (b, s)
        return out

    def on_batch_and_field(trainer: NeoRLTrainer, batch) -> None:
        on_batch(trainer, batch)
        steps_per_window = round(args.window * 60 * trainer.steps_per_second)
        if (trainer.step + batch.batch_size[1]) % steps_per_window == 0:
            fields[int(trainer.step / steps_per_window)] = field(trainer)

    flipped = list(reversed(agent_config.desire))

    def on_phase(trainer: NeoRLTrainer, step: int) -> None:
        if args.flip_after is not None and step == round(
            args.flip_after * 60 * trainer.steps_per_second
        ):
            trainer.agent.set_desire(flipped)

    trainer = NeoRLTrainer(config, None, progress=False, tensorboard=False,
                           on_batch=on_batch_and_field, on_phase=on_phase)
    result = trainer.train()
    rate = result.rewards / 0.2
    bins_per_window = int(args.window * 60 / 0.2)
    batches_per_window = int(args.window * 60 / config.batch_seconds)
    lines = []
    for w in sorted(windows):
        acc = windows[w]
        seconds = np.sum(acc["steps"]) / trainer.steps_per_second
        sl = slice(w * batches_per_window, (w + 1) * batches_per_window)
        line = {
            "window": f"{w * args.window:g}-{(w + 1) * args.window:g}",
            "R/s": float(rate[:, w * bins_per_window : (w + 1) * bins_per_window].mean()),
            "green/s": float(result.green[:, sl].sum(1).mean() / seconds),
            "red/s": float(result.red[:, sl].sum(1).mean() / seconds),
            "resets/min": float(np.sum(acc["resets"], axis=0).mean() / seconds * 60),
        }
        for k in range(4):
            steps_k = np.sum(acc[f"time{k}"])
            line[f"share{k}"] = float(steps_k / (np.sum(acc["steps"]) * args.runs))
            per_s = trainer.steps_per_second / max(steps_k, 1)
            line[f"R/s|{k}red"] = float(np.sum(acc[f"reward{k}"]) * per_s)
            line[f"g/s|{k}red"] = float(np.sum(acc[f"green{k}"]) * per_s)
        for key, values in acc.items():
            if key in ("steps", "resets") or key[:4] in ("time", "rewa", "gree"):
                continue
            line[key] = float(np.mean(values))
        lines.append(line)
    short = ["window", "R/s", "green/s", "red/s", "resets/min", "red_share", "wall", "slow",
             "veto", "gsum", "rsum"]
    print(" ".join(f"{k:>10}" for k in short))
    for line in lines:
        print(" ".join(f"{line[k]:>10.3f}" if k != "window" else f"{line[k]:>10}" for k in short))
    board = [f"{p}{k}" for k in range(3) for p in ("share", "R/s|", "g/s|")]
    board = [b if b.startswith("share") else b + "red" for b in board]
    print("by reds on the board: share of time, R/s and green/s in those states")
    print(" ".join(f"{k:>9}" for k in ["window", *board]))
    for line in lines:
        print(" ".join([f"{line['window']:>9}", *(f"{line[k]:>9.3f}" for k in board)]))
    keys_sorted = sorted(k for k in lines[0] if k[0] in "gr" and k[1:3] in ("pc", "ov"))
    print("spread by part (g/r), modality, resolution:")
    print(" ".join(f"{k:>8}" for k in ["window", *keys_sorted]))
    for line in lines:
        print(" ".join([f"{line['window']:>8}", *(f"{line[k]:>8.3f}" for k in keys_sorted)]))
    if fields and fields.get(0):
        print("OVC value field of one creep at the end of each window: max_a value / spread over"
              " actions, per resolution, by distance from the creep (px)")
        names = list(fields[0])
        for w in sorted(fields):
            print(f"window {w}: " + " ".join(
                f"{k}={fields[w][k][0]:.2f}/{fields[w][k][1]:.3f}" for k in names))
    if args.out:
        with open(args.out, "a") as handle:
            for line in lines:
                handle.write(json.dumps({"agent": args.agent, "seed": args.seed, **line}) + "\n")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
