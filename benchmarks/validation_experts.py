"""Validation experts from another learner family: TD3 (Fujimoto et al., 2018) with a deterministic actor.

The shipped experts are TD3-SAC actors, the imitator's own network family, so the imitator can copy their
actions closely. Defaults that hold only on such experts would not hold on a user's. This learner differs
in kind: a deterministic tanh actor, no entropy term, Gaussian exploration noise only.
It trains on the environment reward, rolls out `--rollout-episodes` deterministic episodes from the
rollout seed stream, and writes experts/validation/<env-id>.npz + .json in the experts contract
(docs/algorithm.md §1). These sets choose defaults (docs/algorithm.md, choices); no reported table uses
them. A stopped run continues from its checkpoint with the same command.

    python benchmarks/validation_experts.py --env-id Hopper-v5 --total-timesteps 300000
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import evaluate  # noqa: E402
import generate_experts  # noqa: E402
from common import experiment  # noqa: E402
from common.envs import make_checked_env  # noqa: E402
from common.expert_data import save_experts  # noqa: E402
from common.files import save_torch  # noqa: E402


@dataclass
class Args:
    env_id: str = "Hopper-v5"
    """the id of the environment"""
    seed: int = 201
    """seed of the learner (apart from the imitators' seeds 1-6 and 101-103)"""
    total_timesteps: int = 300_000
    """environment steps"""
    learning_starts: int = 25_000
    """steps of uniform random actions first (TD3's default)"""
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 3e-4
    """the learning rate of the actor and the critics"""
    exploration_noise: float = 0.1
    target_noise: float = 0.2
    noise_clip: float = 0.5
    policy_frequency: int = 2
    rollout_episodes: int = 10
    """deterministic episodes in the set"""
    checkpoint_every: int = 25_000
    torch_threads: int = 1
    run_dir: str = "runs/validation_experts"
    """where the checkpoint lives (one sub-folder per env)"""
    output_dir: str = "experts/validation"


class Actor(nn.Module):
    def __init__(self, obs_dim, act_dim, low, high):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, act_dim))
        self.register_buffer("scale", torch.tensor((high - low) / 2, dtype=torch.float32))
        self.register_buffer("bias", torch.tensor((high + low) / 2, dtype=torch.float32))

    def forward(self, obs):
        return torch.tanh(self.net(obs)) * self.scale + self.bias

    deterministic = forward  # the name generate_experts.rollout acts through


class Critic(nn.Module):
    def __init__(self, obs_dim, act_dim):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim + act_dim, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 1))

    def forward(self, obs, action):
        return self.net(torch.cat([obs, action], -1)).squeeze(-1)


def main(args: Args) -> None:
    run_dir = os.path.join(args.run_dir, args.env_id)
    os.makedirs(run_dir, exist_ok=True)
    checkpoint_path = os.path.join(run_dir, "checkpoint.pt")
    experiment.seed_and_pick_device(args.seed, args.torch_threads, cuda=False)
    env = make_checked_env(args.env_id)
    env.action_space.seed(args.seed)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    actor, actor_target = Actor(obs_dim, act_dim, low, high), Actor(obs_dim, act_dim, low, high)
    critics = nn.ModuleList([Critic(obs_dim, act_dim) for _ in range(2)])
    actor_target.load_state_dict(actor.state_dict())
    critic_targets = nn.ModuleList([Critic(obs_dim, act_dim) for _ in range(2)])
    critic_targets.load_state_dict(critics.state_dict())
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.lr, fused=True)
    critic_optimizer = torch.optim.Adam(critics.parameters(), lr=args.lr, fused=True)
    modules = {"actor": actor, "actor_target": actor_target, "critics": critics, "critic_targets": critic_targets,
               "actor_optimizer": actor_optimizer, "critic_optimizer": critic_optimizer}
    n = args.total_timesteps  # a larger budget continues a finished run from its checkpoint
    buffer = {"obs": np.zeros((n, obs_dim), np.float32), "actions": np.zeros((n, act_dim), np.float32),
              "next_obs": np.zeros((n, obs_dim), np.float32), "rewards": np.zeros(n, np.float32), "terminations": np.zeros(n, np.float32)}
    step, episodes, returns, train_time = 0, 0, [], 0.0
    if os.path.exists(checkpoint_path):
        saved = torch.load(checkpoint_path, weights_only=False)
        if {**saved["args"], "total_timesteps": 0} != {**asdict(args), "total_timesteps": 0} or saved["step"] > n:
            sys.exit(f"error: {checkpoint_path} was trained with other settings; delete it or pass those")
        for key, module in modules.items():
            module.load_state_dict(saved[key])
        step, episodes, returns, train_time = saved["step"], saved["episodes"], saved["returns"], saved["train_time_s"]
        for key in buffer:
            buffer[key][:step] = saved["buffer"][key]
        experiment.restore_rng_state(saved["rng"], env, args.seed)
        print(f"resumed at step {step}", flush=True)
    scale = torch.as_tensor((high - low) / 2, dtype=torch.float32)
    experiment.catch_stop_signals(when="at the end of this episode")
    segment_start, console = time.time(), experiment.Progress(n, step, f"{args.env_id} ")
    obs = env.reset(seed=args.seed)[0] if step == 0 else env.reset()[0]  # a checkpoint is taken at an episode end
    episode_return, last_checkpoint = 0.0, step
    while step < n:
        if step < args.learning_starts:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                action = actor(torch.as_tensor(obs, dtype=torch.float32))
                action = (action + torch.randn(act_dim) * args.exploration_noise * scale).numpy().clip(low, high)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        for key, value in zip(buffer, (obs, action, next_obs, reward, terminated)):
            buffer[key][step] = value
        step, episode_return, obs = step + 1, episode_return + float(reward), next_obs

        if step > args.learning_starts:
            idx = torch.randint(step, (args.batch_size,))
            b_obs, b_actions, b_next, b_rewards, b_terms = (torch.from_numpy(buffer[key][idx.numpy()]) for key in buffer)
            with torch.no_grad():  # y = r + gamma (1 - d) min_j Q_j^-(s', mu^-(s') + clipped noise)
                smoothing = (torch.randn_like(b_actions) * args.target_noise).clamp(-args.noise_clip, args.noise_clip) * scale
                next_actions = (actor_target(b_next) + smoothing).clamp(torch.as_tensor(low), torch.as_tensor(high))
                next_q = torch.min(*(q(b_next, next_actions) for q in critic_targets))
                target = b_rewards + args.gamma * (1 - b_terms) * next_q
            critic_loss = sum(F.mse_loss(q(b_obs, b_actions), target) for q in critics)
            critic_optimizer.zero_grad()
            critic_loss.backward()
            critic_optimizer.step()
            if step % args.policy_frequency == 0:  # delayed actor: max Q_1(s, mu(s)); then the targets
                actor_loss = -critics[0](b_obs, actor(b_obs)).mean()
                actor_optimizer.zero_grad()
                actor_loss.backward()
                actor_optimizer.step()
                with torch.no_grad():
                    for net, target_net in ((actor, actor_target), (critics, critic_targets)):
                        for p, tp in zip(net.parameters(), target_net.parameters()):
                            tp.lerp_(p, args.tau)

        if terminated or truncated:
            episodes += 1
            returns.append(episode_return)
            episode_return, obs = 0.0, env.reset()[0]
            stop = experiment.stop_requested()
            if stop or step - last_checkpoint >= args.checkpoint_every:
                last_checkpoint = step
                save_torch({"args": asdict(args), **{k: m.state_dict() for k, m in modules.items()}, "step": step, "episodes": episodes,
                            "returns": returns, "train_time_s": train_time + time.time() - segment_start, "rng": experiment.rng_state(env),
                            "buffer": {key: value[:step].copy() for key, value in buffer.items()}}, checkpoint_path)
                if stop:
                    sys.exit(130)
        if console.due():
            console(step, f"{episodes} episodes | last return {returns[-1] if returns else float('nan'):.1f}")
    console.close()
    train_time += time.time() - segment_start
    data = generate_experts.rollout(actor, args.env_id, args.seed, args.rollout_episodes)
    mean = float(data["episode_returns"].mean())
    meta = {"env_id": args.env_id, "expert_mean_return": mean, "learner": "TD3 (deterministic tanh actor, 256-256, no entropy)",
            "settings": asdict(args), "train_time_s": train_time, "rollout_returns": data["episode_returns"].tolist(),
            "episode_lengths": data["episode_lengths"].tolist(), "use": "validation only: chooses defaults, never reported",
            "random_return": evaluate.random_policy_return(args.env_id, args.seed)}  # R_random, D4RL's floor
    os.makedirs(args.output_dir, exist_ok=True)
    paths = save_experts(args.output_dir, args.env_id, data, meta)
    print(f"{args.env_id}: R_e = {mean:.1f} over {args.rollout_episodes} episodes -> {paths[0]}", flush=True)


if __name__ == "__main__":
    main(tyro.cli(Args))
