"""Stable-Baselines3's PPO on the published Sailing problem, for a few thousand steps.

``ilfas/HarbourSailingRoute-v0`` is the problem ``ilfas-cosim train`` solves (the Mission
layer's route goal, the stall limit, the route-heading shaping; ``envs/wrappers.py``), so
any Gymnasium learner trains on it as it is::

    pip install -e ".[examples]"
    python examples/sb3_ppo.py --steps 4096 --case route_only

It trains, then sails ``--episodes`` greedy episodes with the trained model and with random
actions on held-out seeds and prints both. A few thousand steps teach little; the project's
own trainer needs about 250 k steps for ``route_only``'s stage (docs/training.md).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import ilfas_cosim  # noqa: F401 - registers ilfas/HarbourSailing-v0 and -Route-v0

ENV_ID = "ilfas/HarbourSailingRoute-v0"


def sail(policy, case: str, episodes: int, seed: int) -> dict:
    """Mean return, arrivals and decisions of ``policy(obs) -> action`` over episodes."""
    env = gym.make(ENV_ID, case=case)
    returns, arrivals, lengths = [], 0, []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        ret, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            ret, steps, done = ret + reward, steps + 1, terminated or truncated
        returns.append(ret)
        lengths.append(steps)
        arrivals += info["outcome"] == "arrival"
    env.close()
    return {"return": float(np.mean(returns)), "arrival": arrivals / episodes,
            "decisions": float(np.mean(lengths))}


def main(argv: list[str] | None = None) -> dict:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=4096, help="env steps to train")
    p.add_argument("--case", default="route_only", help="case to train and sail on")
    p.add_argument("--envs", type=int, default=4, help="episodes side by side")
    p.add_argument("--episodes", type=int, default=5, help="greedy episodes to sail after")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    env = make_vec_env(ENV_ID, n_envs=args.envs, seed=args.seed,
                       env_kwargs={"case": args.case})
    model = PPO("MlpPolicy", env, n_steps=max(64, min(512, args.steps // args.envs)),
                batch_size=64, seed=args.seed, device="cpu", verbose=0)
    model.learn(total_timesteps=args.steps)
    env.close()
    held_out = 10_000 + args.seed
    trained = sail(lambda o: model.predict(o, deterministic=True)[0], args.case,
                   args.episodes, held_out)
    rng = np.random.default_rng(args.seed)
    random = sail(lambda o: rng.integers(0, 3, 2), args.case, args.episodes, held_out)
    print(f"{ENV_ID} on {args.case}, PPO (Stable-Baselines3) after {model.num_timesteps} "
          "steps, greedy:")
    for name, r in (("trained", trained), ("random", random)):
        print(f"  {name:8s} return {r['return']:8.2f}, arrivals {r['arrival']:.0%}, "
              f"{r['decisions']:.0f} decisions per episode")
    return {"steps": int(model.num_timesteps), "trained": trained, "random": random}


if __name__ == "__main__":
    main()
