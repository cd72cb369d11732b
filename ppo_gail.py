"""PPO-GAIL: the on-policy baseline of the paper's Table II (docs/algorithm.md §10).

GAIL's discriminator D gives the imitation reward R^I, and PPO learns from it: vectorised envs, GAE,
the clipped surrogate and observation normalisation, with CleanRL's `ppo_continuous_action.py`
defaults (the PPO paper's MuJoCo settings). D is the TD3-SAC scripts' discriminator: the same
expert-statistics input standardisation, loss and `--reward-type` choices; their gradient penalty is
a flag (`--gradient-penalty 10`), off by default, as in the `imitation` library's GAIL.

    python ppo_gail.py --env-id Hopper-v5
    python ppo_gail.py --env-id Hopper-v5 --total-timesteps 2000000 --num-envs 4
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass
from typing import Literal, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

import evaluate
from common import experiment
from common.envs import derived_seeds, make_checked_env
from common.expert_data import default_expert_path, load_expert_data, load_random_return
from common.experiment import NaNGuard, NonFiniteError, Progress, RunLogs  # noqa: F401 (NonFiniteError: for callers)
from common.files import InputError, save_torch, write_json_atomic

SCRIPT = os.path.basename(__file__)
CHECKPOINT_FORMAT = 2  # 2: reward_rms, for either reward normalisation


@dataclass
class Args:
    # the run
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    env_id: str = "Hopper-v5"
    """the id of the environment"""
    seed: int = 1
    """seed of the experiment"""
    expert_path: Optional[str] = None
    """the experts .npz; unset: experts/<env-id>.npz in this folder, else the one shipped beside the scripts"""
    expert_episodes: int = 0
    """keep the first N expert episodes (0: all); R_e is theirs"""
    expert_subsample: int = 1
    """keep every K-th transition of each expert episode, from a random offset per episode, as GAIL does (1: all)"""
    total_timesteps: int = 1_000_000
    """total environment steps (a last rollout cut short by the budget is not learned from)"""
    total_episodes: int = 0
    """stop after this many episodes instead (0: unused; the paper trains 2000)"""
    eval_episodes: int = 100
    """deterministic test episodes at the end (0: skip)"""
    eval_every: int = 50_000
    """also test the deterministic actor every this many steps (0: never), into evals.csv and eval/* scalars"""
    eval_every_episodes: int = 20
    """episodes of each periodic test: the first of the test protocol's seeds"""
    test_stream: Literal["test", "validation"] = "test"
    """the seed stream of the test episodes: test (reported results), or validation (choosing defaults)"""
    torch_threads: int = 0
    """torch threads (0: torch's own; sweeps use 1 per worker)"""
    cuda: bool = True
    """use a GPU when one is present"""
    track: bool = False
    """send the run to Weights & Biases (the tensorboard scalars, synced, and the config), as CleanRL does"""
    wandb_project_name: str = "adaptive-td3-sac-gail"
    """the W&B project"""
    wandb_entity: Optional[str] = None
    """the W&B entity (team); unset: your default"""
    capture_video: bool = False
    """record the first episode of each test into runs/<run_name>/videos/ (headless: MUJOCO_GL=egl unless set)"""
    # PPO (CleanRL's ppo_continuous_action.py defaults, which are the PPO paper's and RL Zoo's MuJoCo settings)
    num_envs: int = 1
    """the number of parallel environments (one gym.vector.SyncVectorEnv)"""
    num_steps: int = 2048
    """steps per environment in each rollout"""
    learning_rate: float = 3e-4
    """the learning rate of the actor and the critic"""
    anneal_lr: bool = True
    """anneal the learning rate linearly to 0 over --total-timesteps (not with --total-episodes)"""
    gamma: float = 0.99
    """the discount factor gamma"""
    gae_lambda: float = 0.95
    """lambda of generalised advantage estimation"""
    num_minibatches: int = 32
    """minibatches per epoch over the rollout"""
    update_epochs: int = 10
    """epochs of PPO updates over each rollout"""
    norm_adv: bool = True
    """standardise the advantages within each minibatch"""
    clip_coef: float = 0.2
    """epsilon, the surrogate's clip"""
    clip_vloss: bool = True
    """clip the value loss as well, as in the PPO paper's code"""
    ent_coef: float = 0.0
    """the entropy bonus's coefficient"""
    vf_coef: float = 0.5
    """the value loss's coefficient"""
    max_grad_norm: float = 0.5
    """the gradient norm clip"""
    target_kl: Optional[float] = None
    """stop an update's epochs once the approximate KL exceeds this (unset: never)"""
    hidden_dim: int = 64
    """width of the two tanh hidden layers of the actor and the critic"""
    normalize_reward: Optional[Literal["return", "running", "none"]] = None
    """R^I's normalisation: return = divide by the running SD of its discounted return, clipped to +-10 (CleanRL's
    NormalizeReward); running = (R^I - running mean) / running SD (imitation's RunningNorm on the reward); none;
    default: running where most expert episodes terminate (LunarLander), return elsewhere"""
    # GAIL
    disc_lr: float = 3e-4
    """the learning rate of the discriminator (as in the TD3-SAC scripts)"""
    disc_hidden_dim: int = 100
    """width of the two hidden layers of the discriminator (as in the TD3-SAC scripts)"""
    disc_epochs: int = 1
    """passes of the discriminator over each rollout, before R^I is computed"""
    disc_batch_size: int = 256
    """rollout pairs per discriminator update, with as many expert pairs"""
    gradient_penalty: float = 0.0
    """lambda_gp, the weight of the TD3-SAC scripts' gradient penalty on interpolates (0: off, the default: with
    8 D updates per 2048 steps, against one per step there, lambda_gp 10 slowed learning; docs/algorithm.md §10)"""
    reward_type: Literal["gail", "airl"] = "gail"
    """R^I: gail = -log(1 - D) (GAIL's, and imitation's), airl = log D - log(1 - D)"""
    reseed_every: int = 10
    """reset an environment with a new seed every this many episodes (paper section III-A)"""
    # reliability
    checkpoint_every: int = 50_000
    """save a resumable checkpoint every this many steps (at the next rollout's end), and on SIGINT/SIGTERM"""
    resume: Optional[str] = None
    """continue the run in this folder (runs/<run_name>) with the settings it was started with"""


def make_env(env_id: str):
    return lambda: make_checked_env(env_id)


# Networks (CleanRL's agent: orthogonal init, tanh layers, a state-independent log-std)


def layer_init(layer, std=math.sqrt(2), bias_const=0.0):
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias_const)
    return layer


OBS_CLIP = 10.0  # normalised observations are clipped to +-10, as in gymnasium's NormalizeObservation users


class Actor(nn.Module):
    """pi(a|s) = N(mean(s), exp(log_std)) on normalised s; the env gets the action clipped to its bounds.
    It carries the observation statistics as buffers, so that its state_dict alone acts: evaluate.py's
    contract for a clipped Gaussian actor (activation tanh, action output clip)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_dim: int, low, high):
        super().__init__()
        self.trunk = nn.Sequential(layer_init(nn.Linear(obs_dim, hidden_dim)), nn.Tanh(), layer_init(nn.Linear(hidden_dim, hidden_dim)), nn.Tanh())
        self.mean = layer_init(nn.Linear(hidden_dim, act_dim), std=0.01)
        self.log_std = nn.Parameter(torch.zeros(act_dim))
        low, high = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
        self.register_buffer("action_scale", (high - low) / 2.0)
        self.register_buffer("action_bias", (high + low) / 2.0)
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self.register_buffer("obs_clip", torch.tensor(OBS_CLIP))

    def forward(self, norm_obs):  # -> the Gaussian over actions
        mean = self.mean(self.trunk(norm_obs))
        return torch.distributions.Normal(mean, self.log_std.expand_as(mean).exp())

    def deterministic(self, obs):
        """a = clip(mean(normalise(s))), the test protocol's action."""
        norm_obs = ((obs - self.obs_mean) / self.obs_std).clamp(-self.obs_clip, self.obs_clip)
        action = self.mean(self.trunk(norm_obs))
        return torch.maximum(torch.minimum(action, self.action_bias + self.action_scale), self.action_bias - self.action_scale)


def make_critic(obs_dim: int, hidden_dim: int):
    return nn.Sequential(layer_init(nn.Linear(obs_dim, hidden_dim)), nn.Tanh(), layer_init(nn.Linear(hidden_dim, hidden_dim)), nn.Tanh(),
                         layer_init(nn.Linear(hidden_dim, 1), std=1.0))  # fmt: skip


class RunningMeanStd:
    """A running mean and variance over batches (Chan et al.'s parallel update), as gymnasium's and SB3's."""

    def __init__(self, shape=()):
        self.mean, self.var, self.count = np.zeros(shape), np.ones(shape), 1e-4

    def update(self, batch) -> None:
        batch = np.asarray(batch, dtype=np.float64)
        batch_mean, batch_var, batch_count = batch.mean(0), batch.var(0), batch.shape[0]
        delta, total = batch_mean - self.mean, self.count + batch_count
        self.mean = self.mean + delta * batch_count / total
        self.var = (self.var * self.count + batch_var * batch_count + delta**2 * self.count * batch_count / total) / total
        self.count = total

    def std(self):
        return np.sqrt(self.var + 1e-8)

    def normalize(self, obs):
        """s^ = clip((s - mean) / std, -10, 10), the policy's and the critic's input."""
        return np.clip((obs - self.mean) / self.std(), -OBS_CLIP, OBS_CLIP).astype(np.float32)

    def state_dict(self):
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state) -> None:
        self.mean, self.var, self.count = state["mean"], state["var"], state["count"]


class Discriminator(nn.Module):
    """D_psi(s, a) as one logit, on inputs standardised with the expert data's statistics [choice], as
    in the TD3-SAC scripts (which add the absorbing-state indicator; PPO-GAIL has none)."""

    def __init__(self, expert_obs, expert_actions, hidden_dim: int):
        super().__init__()
        expert_inputs = torch.cat([expert_obs, expert_actions], -1)
        self.register_buffer("input_mean", expert_inputs.mean(0))
        self.register_buffer("input_std", expert_inputs.std(0).clamp(min=1e-2))  # [choice] floor for constant dims
        self.net = nn.Sequential(
            nn.Linear(expert_inputs.shape[1], hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, 1),
        )  # fmt: skip

    def normalize(self, obs, action):
        return (torch.cat([obs, action], -1) - self.input_mean) / self.input_std

    def forward(self, inputs):  # standardised (s, a) -> logit
        return self.net(inputs).squeeze(-1)


# Rewards and the discriminator (as in the TD3-SAC scripts)


def imitation_reward(logits, reward_type: str):
    """R^I from D's logit: gail = -log(1 - D) = softplus(logit); airl = log D - log(1 - D) = logit."""
    return F.softplus(logits) if reward_type == "gail" else logits


def gradient_penalty_of(disc, expert_inputs, policy_inputs):
    """[choice] DAC's (||grad_x D(x)|| - 1)^2 on x between expert and policy pairs (standardised)."""
    mix = torch.rand(expert_inputs.shape[0], 1, device=expert_inputs.device)
    interpolates = (mix * expert_inputs + (1 - mix) * policy_inputs).requires_grad_(True)
    grad = torch.autograd.grad(disc(interpolates).sum(), interpolates, create_graph=True)[0]
    return (grad.norm(dim=1) - 1).pow(2).mean()


def update_discriminator(disc, disc_optimizer, expert_inputs, policy_inputs, gp_weight: float):
    """L_D = mean BCE(D(expert) -> 1) + mean BCE(D(policy) -> 0) + gp_weight GP; one Adam step.
    Returns the loss and the logits (expert first)."""
    logits = disc(torch.cat([expert_inputs, policy_inputs]))
    half = expert_inputs.shape[0]
    loss = F.softplus(-logits[:half]).mean() + F.softplus(logits[half:]).mean()
    if gp_weight > 0:
        loss = loss + gp_weight * gradient_penalty_of(disc, expert_inputs, policy_inputs)
    disc_optimizer.zero_grad(set_to_none=True)
    loss.backward()
    disc_optimizer.step()
    return loss, logits


def scale_rewards(rewards, terminations, discounted, return_rms: RunningMeanStd, gamma: float):
    """Gymnasium's NormalizeReward on R^I, step by step through the rollout, clipped to +-10 as in CleanRL:
    G <- gamma (1 - terminated) G + r, then r / SD(G). `discounted` (G, one per env) carries over between
    rollouts and episodes; as in Gymnasium, only a termination restarts it, not a time limit."""
    scaled = np.empty_like(rewards)
    for t in range(rewards.shape[0]):
        discounted[:] = discounted * gamma * (1.0 - terminations[t]) + rewards[t]
        return_rms.update(discounted[:, None])
        scaled[t] = np.clip(rewards[t] / return_rms.std()[0], -10.0, 10.0)
    return scaled


def center_rewards(rewards, reward_rms: RunningMeanStd):
    """imitation's RunningNorm on the reward: the rollout updates the running mean and variance of R^I,
    then R^I - mean, over the running SD. Centred, R^I pays neither for surviving nor for ending."""
    reward_rms.update(rewards.reshape(-1, 1))
    return ((rewards - reward_rms.mean[0]) / reward_rms.std()[0]).astype(np.float32)


def advantages_and_returns(rewards, values, next_values, terminations, dones, gamma: float, gae_lambda: float):
    """GAE over a (T, N) rollout. next_values[t] = V(s_{t+1}), the true next state: at a truncation it is
    V of the episode's final observation, so a time limit bootstraps and a termination does not;
    no advantage flows across the end of an episode (dones = terminated or truncated)."""
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in reversed(range(rewards.shape[0])):
        delta = rewards[t] + gamma * (1.0 - terminations[t]) * next_values[t] - values[t]
        last = delta + gamma * gae_lambda * (1.0 - dones[t]) * last
        advantages[t] = last
    return advantages, advantages + values


def main(args: Args) -> None:
    args, checkpoint = experiment.load_checkpoint(args, SCRIPT, CHECKPOINT_FORMAT, RESUME_OVERRIDES) if args.resume else (args, None)
    args.expert_path = args.expert_path or default_expert_path(args.env_id)
    check_args(args)
    video_folder = experiment.check_video(args.env_id, args.capture_video)
    # we reset by hand (autoreset off): a step's observation is then always its episode's, reseeds follow the protocol
    envs = gym.vector.SyncVectorEnv([make_env(args.env_id) for _ in range(args.num_envs)], autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    obs_dim, act_dim = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]
    action_low, action_high = envs.single_action_space.low, envs.single_action_space.high
    expert = load_expert_data(args, obs_dim, act_dim, envs.single_action_space)
    if args.normalize_reward is None:  # [choice] §10: a positive R^I pays for surviving, a centred one does not
        args.normalize_reward = "running" if expert["terminations"].sum() > 0.5 * len(expert["episode_returns"]) else "return"
    run_dir, run_name, writer = experiment.open_run(args, checkpoint)
    video_folder = video_folder and os.path.join(run_dir, "videos")
    checkpoint_path = os.path.join(run_dir, "checkpoint.pt")
    device = experiment.seed_and_pick_device(args.seed, args.torch_threads, args.cuda)

    actor = Actor(obs_dim, act_dim, args.hidden_dim, action_low, action_high).to(device)
    critic = make_critic(obs_dim, args.hidden_dim).to(device)
    optimizer = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=args.learning_rate, eps=1e-5)
    expert_obs = torch.as_tensor(expert["observations"], device=device)
    expert_actions = torch.as_tensor(expert["actions"], device=device)
    expert_mean_return = float(expert["episode_returns"].mean())  # R_e, the threshold for P_E
    random_return = load_random_return(args.expert_path)  # R_random, the normalised return's floor, where recorded
    disc = Discriminator(expert_obs, expert_actions, args.disc_hidden_dim).to(device)
    expert_inputs_all = disc.normalize(expert_obs, expert_actions)
    disc_optimizer = torch.optim.Adam(disc.parameters(), lr=args.disc_lr)
    obs_rms, reward_rms = RunningMeanStd((obs_dim,)), RunningMeanStd((1,))  # reward_rms: of the discounted return, or of R^I

    num_envs, num_steps, gamma, reward_type = args.num_envs, args.num_steps, args.gamma, args.reward_type
    batch_size = num_envs * num_steps
    minibatch_size = batch_size // args.num_minibatches
    num_iterations = math.ceil(args.total_timesteps / batch_size)  # the schedule of the annealed learning rate
    num_expert, disc_batch_size = expert_inputs_all.shape[0], args.disc_batch_size

    networks = {"actor": actor, "critic": critic, "discriminator": disc, "optimizer": optimizer, "disc_optimizer": disc_optimizer}
    state = {"global_step": 0, "episode": 0, "reseeds": 0, "iteration": 0, "training_returns": [], "train_time_s": 0.0,
             "episode_returns": [0.0] * num_envs, "episode_lengths": [0] * num_envs, "discounted": np.zeros(num_envs),
             "starts": [None] * num_envs, "actions": [[] for _ in range(num_envs)]}  # fmt: skip
    if checkpoint is not None:
        for key, module in networks.items():
            module.load_state_dict(checkpoint[key])
        obs_rms.load_state_dict(checkpoint["obs_rms"])
        reward_rms.load_state_dict(checkpoint["reward_rms"])
        state = {key: checkpoint[key] for key in state}
        experiment.restore_rng_state(checkpoint["rng"])
        next_obs = replay_episodes(envs, state["starts"], state["actions"])
    else:
        next_obs = start_episodes(envs, np.ones(num_envs, dtype=bool), state, args)
    global_step = state["global_step"]
    logs = RunLogs(run_dir, ["episode", "global_step", "return", "length", "exploration_weight"], checkpoint)
    guard = NaNGuard(device, checkpoint_path)

    def sync_obs_stats():
        """The running statistics into the actor's buffers, for the test policy and the saved model."""
        actor.obs_mean.copy_(torch.as_tensor(obs_rms.mean, dtype=torch.float32))
        actor.obs_std.copy_(torch.as_tensor(obs_rms.std(), dtype=torch.float32))

    def test_policy(obs):
        with torch.no_grad():
            return actor.deterministic(torch.as_tensor(obs, dtype=torch.float32, device=device)).cpu().numpy()

    def save_checkpoint():
        guard.check(global_step, **{f"{key} weights": torch.cat([p.reshape(-1) for p in networks[key].parameters()]) for key in ("actor", "critic", "discriminator")})
        logs.flush()
        writer.flush()
        save_torch({"format": CHECKPOINT_FORMAT, "script": SCRIPT, "args": asdict(args), **{key: m.state_dict() for key, m in networks.items()},
                    "obs_rms": obs_rms.state_dict(), "reward_rms": reward_rms.state_dict(), **state, "global_step": global_step,
                    "train_time_s": state["train_time_s"] + time.time() - segment_start, "rng": experiment.rng_state()}, checkpoint_path)  # fmt: skip
        guard.last_good_step = global_step

    def done_training():
        return state["episode"] >= args.total_episodes if args.total_episodes > 0 else global_step >= args.total_timesteps

    # the rollout's storage: raw s for D, normalised s for PPO
    raw_obs = np.zeros((num_steps, num_envs, obs_dim), dtype=np.float32)
    norm_obs = torch.zeros((num_steps, num_envs, obs_dim), device=device)
    actions = torch.zeros((num_steps, num_envs, act_dim), device=device)
    env_actions = np.zeros((num_steps, num_envs, act_dim), dtype=np.float32)
    logprobs = torch.zeros((num_steps, num_envs), device=device)
    values = torch.zeros((num_steps, num_envs), device=device)
    final_values = torch.zeros((num_steps, num_envs), device=device)  # V(final s) where a truncation ends an episode
    terminations = np.zeros((num_steps, num_envs), dtype=bool)
    dones = np.zeros((num_steps, num_envs), dtype=bool)

    experiment.catch_stop_signals(when=f"at the end of this iteration ({args.num_steps} steps and an update)")
    segment_start = time.time()
    last_checkpoint_step = guard.last_good_step = global_step
    console = Progress(args.total_timesteps if args.total_episodes == 0 else 0, global_step)
    log_step, log_time = global_step, time.time()
    while not done_training():
        state["iteration"] += 1
        if args.anneal_lr and args.total_episodes == 0:
            optimizer.param_groups[0]["lr"] = max(1.0 - (state["iteration"] - 1.0) / num_iterations, 0.0) * args.learning_rate

        # rollout: num_steps steps of each env with a ~ pi(.|s), the env getting a clipped to its bounds
        steps_done = 0
        for step in range(num_steps):
            obs_rms.update(next_obs)
            raw_obs[step] = next_obs
            norm_obs[step] = torch.as_tensor(obs_rms.normalize(next_obs), device=device)
            with torch.no_grad():
                dist = actor(norm_obs[step])
                action = dist.sample()
                logprobs[step] = dist.log_prob(action).sum(1)
                values[step] = critic(norm_obs[step]).squeeze(-1)
            actions[step] = action
            env_actions[step] = np.clip(action.cpu().numpy(), action_low, action_high)
            next_obs, env_rewards, terminated, truncated, _ = envs.step(env_actions[step])
            global_step += num_envs
            steps_done += 1
            terminations[step], dones[step] = terminated, terminated | truncated
            for i in range(num_envs):
                state["actions"][i].append(env_actions[step, i].copy())
                state["episode_returns"][i] += float(env_rewards[i])  # the env's reward: monitoring only
                state["episode_lengths"][i] += 1
            if truncated.any():  # a time limit: bootstrap from the true final state
                with torch.no_grad():
                    final_values[step, torch.as_tensor(truncated, device=device)] = critic(torch.as_tensor(obs_rms.normalize(next_obs[truncated]), device=device)).squeeze(-1)
            if dones[step].any():
                reseed = np.zeros(num_envs, dtype=bool)
                for i in np.flatnonzero(dones[step]):
                    state["episode"] += 1
                    reseed[i] = state["episode"] % args.reseed_every == 0  # per env, as its episode is counted
                    episode_return, episode_length = state["episode_returns"][i], state["episode_lengths"][i]
                    state["training_returns"].append(episode_return)
                    writer.add_scalar("charts/episodic_return", episode_return, global_step)
                    writer.add_scalar("charts/episodic_length", episode_length, global_step)
                    logs.episode([state["episode"], global_step, episode_return, episode_length, 0.0])  # w = 0: imitation only
                next_obs = start_episodes(envs, dones[step], state, args, next_obs, reseed)
            if console.due():
                last = f"{state['training_returns'][-1]:.1f}" if state["training_returns"] else "-"
                console(global_step, f"{state['episode']} episodes | last return {last}")
            if done_training():
                break
        if steps_done < num_steps:
            break  # the budget ended inside this rollout: it is not learned from

        # 1. the discriminator, on the rollout's (s, a) against as many expert pairs, before R^I is computed
        policy_inputs_all = disc.normalize(torch.as_tensor(raw_obs.reshape(batch_size, obs_dim), device=device),
                                           torch.as_tensor(env_actions.reshape(batch_size, act_dim), device=device))  # fmt: skip
        for _ in range(args.disc_epochs):
            for index in torch.randperm(batch_size, device=device).split(disc_batch_size):
                expert_inputs = expert_inputs_all[torch.randint(num_expert, (index.shape[0],), device=device)]
                disc_loss, disc_logits = update_discriminator(disc, disc_optimizer, expert_inputs, policy_inputs_all[index], args.gradient_penalty)

        # 2. R^I from the updated D, scaled by the SD of its discounted return; 3. GAE with the true next states
        with torch.no_grad():
            rewards_imitation = imitation_reward(disc(policy_inputs_all), reward_type).view(num_steps, num_envs)
            next_value = critic(torch.as_tensor(obs_rms.normalize(next_obs), device=device)).squeeze(-1)
        rewards = rewards_imitation.cpu().numpy()
        if args.normalize_reward == "return":
            rewards = scale_rewards(rewards, terminations, state["discounted"], reward_rms, gamma)
        elif args.normalize_reward == "running":
            rewards = center_rewards(rewards, reward_rms)
        next_values = torch.cat([values[1:], next_value[None]])
        done_mask = torch.as_tensor(dones, device=device)
        next_values = torch.where(done_mask, final_values, next_values)  # at a termination it is unused
        final_values.zero_()
        advantages, returns = advantages_and_returns(torch.as_tensor(rewards, device=device), values, next_values,
                                                     torch.as_tensor(terminations, dtype=torch.float32, device=device),
                                                     done_mask.float(), gamma, args.gae_lambda)  # fmt: skip

        # 4. PPO: epochs of minibatches of the clipped surrogate, the (clipped) value loss and the entropy bonus
        b_obs, b_actions, b_logprobs = norm_obs.reshape(batch_size, obs_dim), actions.reshape(batch_size, act_dim), logprobs.reshape(-1)
        b_advantages, b_returns, b_values = advantages.reshape(-1), returns.reshape(-1), values.reshape(-1)
        clipfracs = []
        for _ in range(args.update_epochs):
            for index in torch.randperm(batch_size, device=device).split(minibatch_size):
                dist = actor(b_obs[index])
                new_logprob, entropy = dist.log_prob(b_actions[index]).sum(1), dist.entropy().sum(1)
                new_value = critic(b_obs[index]).squeeze(-1)
                log_ratio = new_logprob - b_logprobs[index]
                ratio = log_ratio.exp()
                with torch.no_grad():
                    old_approx_kl, approx_kl = (-log_ratio).mean(), ((ratio - 1) - log_ratio).mean()
                    clipfracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean())
                mb_advantages = b_advantages[index]
                if args.norm_adv:
                    mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)
                pg_loss = torch.max(-mb_advantages * ratio, -mb_advantages * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                if args.clip_vloss:
                    clipped_value = b_values[index] + (new_value - b_values[index]).clamp(-args.clip_coef, args.clip_coef)
                    v_loss = 0.5 * torch.max((new_value - b_returns[index]).pow(2), (clipped_value - b_returns[index]).pow(2)).mean()
                else:
                    v_loss = 0.5 * (new_value - b_returns[index]).pow(2).mean()
                entropy_loss = entropy.mean()
                loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_([*actor.parameters(), *critic.parameters()], args.max_grad_norm)
                optimizer.step()
                guard.watch(global_step, **{"losses/policy_loss": pg_loss, "losses/value_loss": v_loss, "losses/disc_loss": disc_loss})
            if args.target_kl is not None and approx_kl > args.target_kl:
                break
        guard.check()

        sps, log_step, log_time = int((global_step - log_step) / (time.time() - log_time)), global_step, time.time()
        log_update(writer, global_step, sps, optimizer, v_loss, pg_loss, entropy_loss, old_approx_kl, approx_kl, clipfracs, b_values, b_returns,
                   disc_loss, disc_logits, rewards_imitation, rewards)  # fmt: skip

        if args.eval_every and global_step // args.eval_every > (global_step - batch_size) // args.eval_every:  # a multiple was crossed
            sync_obs_stats()
            test = evaluate.test_report(evaluate.run_test_episodes(test_policy, args.env_id, args.seed, args.eval_every_episodes,
                                                                 video_folder=video_folder, video_prefix=f"step{global_step}", stream=args.test_stream), expert_mean_return, random_return)
            log_test(writer, logs, global_step, test)

        if experiment.stop_requested() or global_step - last_checkpoint_step >= args.checkpoint_every:
            save_checkpoint()
            last_checkpoint_step = global_step
            if experiment.stop_requested():
                raise experiment.stopped(global_step, run_dir)

    if global_step != last_checkpoint_step or checkpoint is None:
        save_checkpoint()
    if experiment.stop_requested():  # asked for as the budget ran out: never dropped
        raise experiment.stopped(global_step, run_dir)
    state["train_time_s"] += time.time() - segment_start
    experiment.catch_stop_signals(False)
    console.close()
    logs.close()
    envs.close()
    sync_obs_stats()
    save_torch({"actor": actor.state_dict(), "critic": critic.state_dict(), "discriminator": disc.state_dict(), "activation": "tanh",
                "action_output": "clip", "args": asdict(args)}, os.path.join(run_dir, "model.pt"), "the model")  # fmt: skip

    # evaluation: the shared test protocol of evaluate.py
    if args.eval_episodes > 0:
        returns = evaluate.run_test_episodes(test_policy, args.env_id, args.seed, args.eval_episodes, stream=args.test_stream, video_folder=video_folder, video_prefix="final")
        report = {"env_id": args.env_id, "seed": args.seed, "run_name": run_name, **evaluate.test_report(returns, expert_mean_return, random_return)}
        report["convergence_episode"] = evaluate.convergence_episode(state["training_returns"])
        report["train_time_s"] = state["train_time_s"]
        report["expert_policy"] = evaluate.expert_policy_report(args.expert_path, expert_mean_return)  # the yardstick
        write_json_atomic(os.path.join(run_dir, "eval.json"), report)
        writer.add_scalar("final/expert_surpassing_rate", report["expert_surpassing_rate"], global_step)
        writer.add_scalar("final/mean_return", report["mean_return"], global_step)  # the final test: keys of its own
        print(f"test: {evaluate.format_report(report)}", flush=True)
    writer.close()
    print(f"run folder: {run_dir}", flush=True)


# ---------------------------------------------------------------------------------------------------
# Episode starts, exact resume, logging and input checks: not the method
# ---------------------------------------------------------------------------------------------------


def start_episodes(envs, mask, state, args, obs=None, reseed=None):
    """Reset the envs in `mask` under the reseed protocol: env 0's first episode from the run's seed, the
    other envs' first episodes and then the env whose finished episode was a reseed_every-th one (counted
    over all envs; `reseed`) from the next seeds of the reseed stream, which no other run shares. Each start (its seed, or the env's generator state before a seedless reset)
    and the actions after it are kept, so that a resumed run replays the episodes in flight to the same state."""
    seeds = []
    for i in range(envs.num_envs):
        seed = None
        if mask[i]:
            if state["starts"][i] is None and i == 0:
                seed = args.seed
            elif state["starts"][i] is None or reseed is not None and reseed[i]:
                state["reseeds"] += 1
                seed = derived_seeds(args.seed, "reseed", state["reseeds"])[-1]
            rng = None if seed is not None else envs.envs[i].unwrapped.np_random.bit_generator.state
            state["starts"][i], state["actions"][i] = {"seed": seed, "rng": rng}, []
            state["episode_returns"][i], state["episode_lengths"][i] = 0.0, 0
        seeds.append(seed)
    new_obs, _ = envs.reset(seed=seeds, options={"reset_mask": np.asarray(mask, dtype=bool)})
    return new_obs if obs is None else np.where(np.asarray(mask)[:, None], new_obs, obs)


def replay_episodes(envs, starts, actions):
    """Bring each env back to where the checkpoint left it: its episode's start again, then the same actions."""
    observations = []
    for env, start, env_actions in zip(envs.envs, starts, actions):
        if start["rng"] is not None:
            env.unwrapped.np_random.bit_generator.state = start["rng"]
        obs, _ = env.reset(seed=start["seed"])
        for action in env_actions:
            obs = env.step(action)[0]
        observations.append(obs)
    return np.stack(observations).astype(envs.single_observation_space.dtype)


def log_update(writer, step, sps, optimizer, v_loss, pg_loss, entropy_loss, old_approx_kl, approx_kl, clipfracs, values, returns,
               disc_loss, disc_logits, rewards_imitation, rewards) -> None:  # fmt: skip
    values, returns = values.cpu().numpy(), returns.cpu().numpy()
    explained_variance = np.nan if np.var(returns) == 0 else 1 - np.var(returns - values) / np.var(returns)
    half = disc_logits.shape[0] // 2
    writer.add_scalar("charts/SPS", sps, step)
    writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], step)
    writer.add_scalar("losses/value_loss", v_loss.item(), step)
    writer.add_scalar("losses/policy_loss", pg_loss.item(), step)
    writer.add_scalar("losses/entropy", entropy_loss.item(), step)
    writer.add_scalar("losses/old_approx_kl", old_approx_kl.item(), step)
    writer.add_scalar("losses/approx_kl", approx_kl.item(), step)
    writer.add_scalar("losses/clipfrac", torch.stack(clipfracs).mean().item(), step)
    writer.add_scalar("losses/explained_variance", explained_variance, step)
    writer.add_scalar("losses/disc_loss", disc_loss.item(), step)
    writer.add_scalar("disc/expert_accuracy", (disc_logits[:half] > 0).float().mean().item(), step)
    writer.add_scalar("disc/policy_accuracy", (disc_logits[half:] < 0).float().mean().item(), step)
    writer.add_scalar("rewards/imitation", rewards_imitation.mean().item(), step)
    writer.add_scalar("rewards/learning_signal", float(np.mean(rewards)), step)
    writer.add_scalar("charts/exploration_weight", 0.0, step)


def log_test(writer, logs, step, test) -> None:
    """A periodic test into evals.csv, the eval/* scalars and the console."""
    keys = experiment.EVALS_HEADER[1:-1]
    logs.test([step, *(test[key] for key in keys), 0.0])
    for key in keys:
        writer.add_scalar(f"eval/{key}", test[key], step)
    print(f"test at step {step}: {evaluate.format_report(test)}", flush=True)


RESUME_OVERRIDES = ("total_timesteps", "total_episodes", "eval_episodes", "eval_every", "eval_every_episodes", "checkpoint_every",
                    "torch_threads", "cuda", "track", "wandb_project_name", "wandb_entity", "capture_video")  # fmt: skip


def check_args(args: Args) -> None:
    """One-line errors for invalid settings, before anything is built."""
    experiment.check([
        (args.seed >= 0, "--seed must be >= 0"),
        (args.num_envs >= 1, "--num-envs must be >= 1"),
        (args.num_steps >= 1, "--num-steps must be >= 1"),
        (args.num_minibatches >= 1 and (args.num_envs * args.num_steps) % args.num_minibatches == 0,
         "--num-minibatches must divide num_envs * num_steps (a leftover minibatch of one would make a NaN)"),
        (args.update_epochs >= 1 and args.disc_epochs >= 1, "--update-epochs and --disc-epochs must be >= 1"),
        (args.disc_batch_size >= 1, "--disc-batch-size must be >= 1"),
        (all(0 < lr < math.inf for lr in (args.learning_rate, args.disc_lr)), "--learning-rate and --disc-lr must be finite and > 0"),
        (args.hidden_dim >= 1 and args.disc_hidden_dim >= 1, "--hidden-dim and --disc-hidden-dim must be >= 1"),
        (all(0 <= x < math.inf for x in (args.clip_coef, args.ent_coef, args.vf_coef, args.gradient_penalty)),
         "--clip-coef, --ent-coef, --vf-coef and --gradient-penalty must be finite and >= 0"),
        (0 < args.max_grad_norm < math.inf, "--max-grad-norm must be finite and > 0"),
        (args.target_kl is None or 0 < args.target_kl < math.inf, "--target-kl must be finite and > 0"),
        (0 <= args.gamma <= 1 and 0 <= args.gae_lambda <= 1, "--gamma and --gae-lambda must be in [0, 1]"),
        (args.total_timesteps >= 1, "--total-timesteps must be >= 1"),
        (args.total_episodes >= 0, "--total-episodes must be >= 0"),
        (args.reseed_every >= 1, "--reseed-every must be >= 1"),
        (args.eval_episodes >= 0, "--eval-episodes must be >= 0"),
        (args.eval_every >= 0, "--eval-every must be >= 0"),
        (args.eval_every_episodes >= 1, "--eval-every-episodes must be >= 1"),
        (args.checkpoint_every >= 1, "--checkpoint-every must be >= 1"),
    ])  # fmt: skip


if __name__ == "__main__":
    experiment.run_main(main, tyro.cli(Args))
