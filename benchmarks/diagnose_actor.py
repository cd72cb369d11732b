"""What the test protocol's deterministic actor, a = tanh(mean), does against the stochastic policy it comes
from, for a saved run: both tested on the same starts, and the policy's spread at the states visited.

A policy can act well through its samples while tanh of its mean does not, when its pre-tanh Gaussian is
wide: the samples then pile up at the action bounds and their average differs from tanh(mean). This reads
a checkpoint.pt or model.pt of the TD3-SAC scripts and prints, per policy, the test return, and over the
deterministic episodes' states the mean log-std, the share of saturated samples (|a| > 0.99 of the bound)
and the mean distance between the samples' average action and tanh(mean).

    python benchmarks/diagnose_actor.py runs/<run_name>/checkpoint.pt --episodes 5
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import torch
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from common.envs import derived_seeds, make_checked_env  # noqa: E402


@dataclass
class Args:
    checkpoint: Annotated[str, tyro.conf.Positional]
    """a run's checkpoint.pt or model.pt (td3_sac.py, td3_sac_gail_fixed.py or td3_sac_gail_adaptive.py)"""
    episodes: int = 5
    """test episodes per policy, from the run's validation stream (no reported test uses it)"""
    samples: int = 32
    """policy samples per visited state for the spread statistics"""


def main(args: Args) -> dict:
    saved = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    run_args = saved["args"]
    script = saved.get("script") or ("td3_sac_gail_adaptive.py" if "controller" in run_args else
                                     "td3_sac_gail_fixed.py" if "exploration_weight" in run_args else "td3_sac.py")
    module = importlib.import_module(script[: -len(".py")])
    env = module.make_env(run_args["env_id"])
    actor = module.Actor(env, run_args["hidden_dim"])
    actor.load_state_dict(saved["actor"])
    actor.eval()
    indicator = env.observation_space.shape[0] - make_checked_env(run_args["env_id"]).observation_space.shape[0]
    torch.manual_seed(0)

    def act(obs, stochastic):
        with torch.no_grad():
            x = torch.as_tensor(np.append(obs, [0.0] * indicator), dtype=torch.float32)
            return (actor(x)[0] if stochastic else actor.deterministic(x)).numpy()

    report, visited = {"checkpoint": args.checkpoint, "step": saved.get("global_step")}, []
    test_env = make_checked_env(run_args["env_id"])
    for name, stochastic in (("deterministic", False), ("stochastic", True)):
        returns = []
        for seed in derived_seeds(run_args["seed"], "validation", args.episodes):
            obs, done, total = test_env.reset(seed=seed)[0], False, 0.0
            while not done:
                if not stochastic:
                    visited.append(np.append(obs, [0.0] * indicator))
                obs, reward, terminated, truncated, _ = test_env.step(act(obs, stochastic))
                total, done = total + float(reward), terminated or truncated
            returns.append(total)
        report[f"{name}_return"] = float(np.mean(returns))
    states = torch.as_tensor(np.asarray(visited), dtype=torch.float32)
    with torch.no_grad():
        hidden = actor.trunk(states)
        log_std = module.LOG_STD_MIN + 0.5 * (module.LOG_STD_MAX - module.LOG_STD_MIN) * (torch.tanh(actor.log_std(hidden)) + 1)
        samples = torch.stack([actor(states)[0] for _ in range(args.samples)])  # (samples, states, |A|)
        scaled = (samples - actor.action_bias) / actor.action_scale
        mean_action = actor.deterministic(states)
    report["mean_log_std"] = float(log_std.mean())
    report["saturated_share"] = float((scaled.abs() > 0.99).float().mean())
    report["sample_mean_vs_tanh_mean"] = float(((samples.mean(0) - mean_action) / actor.action_scale).abs().mean())
    print(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main(tyro.cli(Args))
