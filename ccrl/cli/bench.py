"""``ccrl-bench``: speed measurements, each printing one JSON object as its last line.

``ccrl-bench sim`` steps the batched env (state transforms included unless
``--no-transforms``) with uniformly random actions, resets included, and times the same
workload on a baseline backend in the same process, so the speed-up is a ratio of two
numbers taken side by side rather than of absolute times on a shared machine. It also
times TorchRL's masked-reset protocol against the native auto-reset route, in
alternating rounds on the same backend (``speedup_vs_masked_reset``). ``ccrl-bench
learner`` times the PPO update (:mod:`ccrl.cli.learner_bench`), ``ccrl-bench train`` whole
training runs per thread setting (:mod:`ccrl.cli.train_bench`).

``ccrl-bench sim --num-robots R`` steps a team of R robots per copy and, in the same
alternating rounds, the one-robot env of the same map, copies and backend: its
``robot_steps_vs_one_robot`` is the team's robot-steps per second (copies x robots per
second) over the one-robot env's env-steps per second.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from ccrl.threads import ThreadPlan


def _random_action(env, key) -> torch.Tensor:
    """Uniformly random actions for ``env`` under its action ``key``: one per copy, or per
    robot of a team (whose ``action_spec`` is the composite of its ``("agents", "action")``).
    ``key`` is looked up once per env: a ``TransformedEnv`` rebuilds it at every call."""
    if key == "action":
        return env.action_spec.rand()
    return env.full_action_spec[key].rand()


def _time_env(env, steps: int, warmup: int = 10) -> float:
    """Seconds per batch step of ``env`` under random actions (auto-resetting)."""
    return _time_envs([env], steps, warmup)[0]


def _time_envs(envs: list, steps: int, warmup: int = 10, rounds: int = 1) -> list[float]:
    """Seconds per batch step of each env under random actions (auto-resetting), timed in
    ``rounds`` alternating rounds so that a drifting machine load hits them alike."""
    tds = [env.reset() for env in envs]
    keys = [env.action_key for env in envs]
    seconds = [0.0] * len(envs)
    for round_ in range(rounds + 1):  # round 0 warms up
        for i, env in enumerate(envs):
            todo = warmup if round_ == 0 else steps // rounds
            start = time.perf_counter()
            for _ in range(todo):
                tds[i][keys[i]] = _random_action(env, keys[i])
                _, tds[i] = env.step_and_maybe_reset(tds[i])
            if round_:
                seconds[i] += time.perf_counter() - start
    return [total / (steps // rounds * rounds) for total in seconds]


def _time_core(env, steps: int) -> float:
    """Seconds per batch step of the simulator's own ``_step`` plus the state transform,
    called directly: the work of this package without TorchRL's step/reset protocol."""
    simulator = getattr(env, "base_env", env)
    state = env.transform[0] if hasattr(env, "transform") else None
    td, key = simulator.reset(), simulator.action_key
    start = time.perf_counter()
    for _ in range(steps):
        td[key] = _random_action(simulator, key)
        out = simulator._step(td)
        if state is not None:
            state.build(out)
    return (time.perf_counter() - start) / steps


def _make(args, backend: str, native_autoreset: bool = True, num_robots: int | None = None):
    num_robots = args.num_robots if num_robots is None else num_robots
    if args.no_transforms:
        from ccrl.env.simulator import ExplorationEnv

        return ExplorationEnv(args.map, args.num_envs, backend=backend, seed=args.seed,
                              native_autoreset=native_autoreset, num_robots=num_robots)
    from ccrl.env.builders import make_env

    return make_env(args.map, args.num_envs, backend=backend, seed=args.seed,
                    native_autoreset=native_autoreset, num_robots=num_robots)


def bench_sim(args) -> dict:
    torch.manual_seed(args.seed)
    env = _make(args, args.backend)
    masked = _make(args, args.backend, native_autoreset=False)
    team = args.num_robots > 1
    envs = [env, masked, *([_make(args, args.backend, num_robots=1)] if team else [])]
    seconds, masked_seconds, *one_robot = _time_envs(envs, args.steps, rounds=args.rounds)
    core = _time_core(env, args.steps)
    result = {
        "map": args.map,
        "num_envs": args.num_envs,
        "num_robots": args.num_robots,
        "steps": args.steps,
        "backend": args.backend,
        "transforms": not args.no_transforms,
        "torch_threads": torch.get_num_threads(),
        "env_steps_per_s": args.num_envs / seconds,
        "ms_per_batch_step": seconds * 1e3,
        # The same env under TorchRL's masked reset (native_autoreset=False), same rounds.
        "masked_reset_env_steps_per_s": args.num_envs / masked_seconds,
        "speedup_vs_masked_reset": masked_seconds / seconds,
        # Without episode ends (resets) and TorchRL's protocol: where the time goes.
        "core_ms_per_batch_step": core * 1e3,
    }
    if team:
        # The one-robot env of the same map, copies and backend, timed in the same rounds.
        result.update(
            robot_steps_per_s=args.num_envs * args.num_robots / seconds,
            one_robot_env_steps_per_s=args.num_envs / one_robot[0],
            robot_steps_vs_one_robot=args.num_robots * one_robot[0] / seconds,
        )
    if args.baseline != "none":
        baseline_steps = max(args.steps // 10, 5)
        baseline = _time_env(_make(args, args.baseline), baseline_steps, warmup=2)
        result.update(
            baseline_backend=args.baseline,
            baseline_env_steps_per_s=args.num_envs / baseline,
            speedup_vs_baseline=baseline / seconds,
        )
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ccrl-bench", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    sim = commands.add_parser("sim", help="simulator (+ state transforms) throughput")
    sim.add_argument("--map", default="train/l5_combination", help="bundled name or path")
    sim.add_argument("--num-envs", type=int, default=256)
    sim.add_argument("--steps", type=int, default=1000)
    sim.add_argument("--backend", default="auto", choices=["auto", "numba", "torch"])
    sim.add_argument("--baseline", default="torch", choices=["torch", "numba", "none"],
                     help="backend timed in the same process for the speed-up ratio")
    sim.add_argument("--no-transforms", action="store_true", help="raw simulator only")
    sim.add_argument("--num-robots", type=int, default=1,
                     help="robots per copy; above 1 the one-robot env is timed beside it")
    sim.add_argument("--rounds", type=int, default=5,
                     help="alternating rounds of the native and masked-reset protocols")
    sim.add_argument("--threads", type=int, default=ThreadPlan.automatic().stepping,
                     help="torch intra-op threads (default: what ccrl-train steps with)")
    sim.add_argument("--seed", type=int, default=0)

    learner = commands.add_parser("learner", help="PPO + DrAC update throughput")
    try:
        from ccrl.cli.learner_bench import add_learner_args, run_learner_bench
    except ImportError:  # training extras not built yet
        run_learner_bench = None
    else:
        add_learner_args(learner)

    from ccrl.cli.generator_bench import add_generator_args, run_generator_bench
    from ccrl.cli.train_bench import add_train_args, run_train_bench

    add_train_args(commands.add_parser(
        "train", help="end-to-end ccrl-train throughput per thread setting, idle or loaded"))
    add_generator_args(commands.add_parser(
        "generator", help="checked buildings per second, and the frontier check's routes"))

    args = parser.parse_args(argv)
    if getattr(args, "threads", None):
        torch.set_num_threads(args.threads)
    if args.command == "sim":
        for name in ("num_envs", "steps", "rounds", "num_robots"):
            if getattr(args, name) < 1:
                parser.error(f"--{name.replace('_', '-')} must be >= 1")
        if args.rounds > args.steps:
            parser.error("--rounds must not exceed --steps")
        result = bench_sim(args)
    elif args.command == "train":
        result = run_train_bench(args)
    elif args.command == "generator":
        for name in ("count", "rounds"):
            if getattr(args, name) < 1:
                parser.error(f"--{name} must be >= 1")
        result = run_generator_bench(args)
    else:
        if run_learner_bench is None:
            parser.error("the learner benchmark is not available in this installation")
        result = run_learner_bench(args)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
