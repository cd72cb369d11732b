"""What a GAIL run's D and critics make of the absorbing state, and how far its actor acts from the
expert, from one of its checkpoints.

    python benchmarks/absorbing_check.py --checkpoint runs/<run>/checkpoint.pt

prints D's mean logit on the expert's pairs, on the newest policy pairs of the replay buffer and at
(s_abs, a_abs), and min_j Q_j on the same. If s_abs rates near the expert while the policy's states rate
low, ending an episode pays more than living, and the policy learns to fall (docs/algorithm.md §4).
Then the imitation gap Gamma of the deterministic actor at the expert's states (the adaptive controller's
measure, docs/algorithm.md §6), over all action dimensions and for each one alone: which part of the
expert's action the actor does not copy.
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass

import numpy as np
import torch
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from common.expert_data import load_experts_for  # noqa: E402
from common.files import InputError, fail  # noqa: E402
from evaluate import deterministic_policy  # noqa: E402
from td3_sac_gail_adaptive import imitation_gap  # noqa: E402


@dataclass
class Args:
    checkpoint: str
    """a checkpoint.pt of td3_sac_gail_fixed.py or td3_sac_gail_adaptive.py"""
    newest: int = 20000
    """policy pairs: the newest this many transitions of the replay buffer"""


def absorbing_check(args: Args) -> dict:
    try:
        checkpoint = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
        script, run_args = checkpoint["script"], checkpoint["args"]
    except Exception as error:
        raise InputError(f"--checkpoint {args.checkpoint}: not a run's checkpoint ({type(error).__name__})") from None
    if script not in ("td3_sac_gail_fixed.py", "td3_sac_gail_adaptive.py"):
        raise InputError(f"--checkpoint {args.checkpoint}: made by {script}, which has no absorbing state")
    module = importlib.import_module(script[: -len(".py")])
    env = module.make_env(run_args["env_id"])
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    expert = load_experts_for(run_args["expert_path"], run_args["env_id"], obs_dim - 1, act_dim, env.action_space)
    expert_obs = torch.as_tensor(np.pad(expert["observations"], ((0, 0), (0, 1))))
    expert_actions = torch.as_tensor(expert["actions"])
    disc = module.Discriminator(expert_obs, expert_actions, run_args["disc_hidden_dim"])
    disc.load_state_dict(checkpoint["discriminator"])
    qf = module.TwinCritic(env, run_args["hidden_dim"])
    qf.load_state_dict(checkpoint["qf"])
    buffer = checkpoint["replay_buffer"]
    obs, actions = buffer["obs"][-args.newest :], buffer["actions"][-args.newest :]
    real = obs[:, -1] == 0
    absorbing_obs, absorbing_action = disc.absorbing_state()
    pairs = {"expert": (expert_obs, expert_actions), "policy": (obs[real], actions[real]), "s_abs": (absorbing_obs[None], absorbing_action[None])}
    with torch.no_grad():
        found = {name: {"logit": float(disc(disc.normalize(o, a)).mean()), "Q": float(qf(o, a).min(0).values.mean())} for name, (o, a) in pairs.items()}
    found["step"], found["absorbing_share"] = int(checkpoint["global_step"]), float(1 - real.float().mean())
    policy_actions = torch.as_tensor(deterministic_policy(checkpoint["actor"])(expert_obs.numpy()))
    scale = checkpoint["actor"]["action_scale"].reshape(-1)
    found["gap"] = imitation_gap(policy_actions, expert_actions, scale)
    found["gap_per_dimension"] = [imitation_gap(policy_actions[:, [j]], expert_actions[:, [j]], scale[[j]]) for j in range(act_dim)]
    return found


def main() -> None:
    try:
        found = absorbing_check(tyro.cli(Args))
    except InputError as error:
        fail(str(error))
    print(f"step {found['step']}; s_abs is {100 * found['absorbing_share']:.1f} % of the newest transitions")
    for name in ("expert", "policy", "s_abs"):
        print(f"{name:>7}: D logit {found[name]['logit']:+.2f} | min Q {found[name]['Q']:+.2f}")
    per_dimension = ", ".join(f"{gap:.2f}" for gap in found["gap_per_dimension"])
    print(f"    gap: Gamma {found['gap']:.2f} at the expert's states; each action dimension alone: {per_dimension}")


if __name__ == "__main__":
    main()
