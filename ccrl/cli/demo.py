"""``ccrl-demo``: a random walker explores a map; prints progress, saves the final picture.

The walker draws turn-left / forward / turn-right at random but never drives into the cell
its forward lidar beam reports blocked, so each copy runs one whole episode to the step
limit (or to full exploration) instead of ending at its first collision.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from PIL import Image

from ccrl.env.actions import FORWARD, TURN_RIGHT
from ccrl.env.builders import make_env
from ccrl.env.maps import MapError


def safe_random_actions(lidar: torch.Tensor, max_range: float, generator: torch.Generator
                        ) -> torch.Tensor:
    """Random actions, forward replaced by a right turn where the next cell is blocked
    (``lidar`` the readings, divided by ``max_range``)."""
    actions = torch.multinomial(torch.tensor([0.2, 0.6, 0.2]), len(lidar), True,
                                generator=generator)
    ahead = lidar[:, lidar.shape[1] // 2]  # the middle beam points along the heading
    blocked = ahead * max_range < 1.5  # the first blocked cell is the adjacent one
    return torch.where((actions == FORWARD) & blocked, TURN_RIGHT, actions)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ccrl-demo", description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="train/l1_loop", help="bundled name or map file")
    parser.add_argument("--num-envs", type=int, default=4)
    parser.add_argument("--steps", type=int, default=300, help="step limit of the episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/demo.png", help="PNG of copy 0 at the end")
    args = parser.parse_args(argv)
    try:
        env = make_env(args.map, args.num_envs, seed=args.seed, keep_raw=True,
                       max_steps=args.steps, success_threshold=1.0)
    except (MapError, ValueError) as error:
        parser.exit(1, f"ccrl-demo: {error}\n")
    simulator = env.base_env

    generator = torch.Generator().manual_seed(args.seed)
    td = env.reset()
    print(f"map {simulator.grid_map.name} ({simulator.num_cells} cells), {args.num_envs} copies")
    for step in range(1, args.steps + 1):
        td["action"] = safe_random_actions(td["lidar"], simulator.lidar.config.max_range,
                                           generator)
        td = env.step(td)["next"]
        done = td["done"].all()
        if step % 50 == 0 or done:
            rates = " ".join(f"{rate:.3f}" for rate in td["explore_rate"].tolist())
            print(f"step {step:4d}  exploration rate per copy: {rates}")
        if done:
            break
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(simulator.render(0)).save(out)
    print(f"final exploration rates: {td['explore_rate'].tolist()}; picture: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
