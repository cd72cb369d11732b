"""TD3-SAC-GAIL with adaptive reward weighting (docs/algorithm.md §2-§6).

GAIL's discriminator D gives the imitation reward R^I, the policy's standardised entropy gives the
exploration signal R^E, and a TD3-SAC hybrid actor-critic learns from R^A = (1 - w_t) R^I + w_t R^E.
Here a controller moves w_t: up when learning stalls far from the expert, down when it runs ahead of
target or the actor's actions already sit close to the expert's (the imitation gap Γ, §6).
`diff td3_sac_gail_fixed.py td3_sac_gail_adaptive.py` shows what adaptation adds.

    python td3_sac_gail_adaptive.py --env-id Hopper-v5
    python td3_sac_gail_adaptive.py --env-id Hopper-v5 --controller paper                          # the paper's rule
    python td3_sac_gail_adaptive.py --env-id Hopper-v5 --controller paper --max-weight-change inf  # adaptive weighting only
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
from common.expert_data import default_expert_path, keep_expert_subset, load_experts_for
from common.experiment import NaNGuard, NonFiniteError, Progress, RunLogs  # noqa: F401 (NonFiniteError: for callers)
from common.files import InputError, save_torch, write_json_atomic

SCRIPT = os.path.basename(__file__)
CHECKPOINT_FORMAT = 4  # 4: train_time_s; 3: the GAIL scripts' indicator at 10 and R^E over real states; 2: SeedSequence reseeds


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
    """total environment steps"""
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
    # the method
    buffer_size: int = 1_000_000
    """the replay memory buffer size"""
    gamma: float = 0.99
    """the discount factor gamma"""
    tau: float = 0.005
    """target smoothing coefficient"""
    batch_size: int = 256
    """the batch size B, for the critic, the actor and each side of the discriminator"""
    learning_starts: int = 5000
    """steps of uniform random actions before learning starts"""
    policy_lr: float = 3e-4
    """the learning rate of the actor"""
    q_lr: float = 1e-3
    """the learning rate of the twin critics"""
    disc_lr: float = 3e-4
    """the learning rate of the discriminator"""
    policy_frequency: int = 2
    """the actor (and the targets) update once every this many critic updates (TD3's delay)"""
    disc_frequency: int = 1
    """the discriminator updates once every this many steps"""
    exploration_noise: float = 0.1
    """sigma_explore: std of the Gaussian noise added to sampled actions, times the action scale"""
    target_noise: float = 0.2
    """sigma_target: std of the target policy smoothing noise"""
    noise_clip: float = 0.5
    """c: the clip of the target policy smoothing noise"""
    alpha: float = 1e-3
    """the entropy coefficient alpha (the paper's best of 1e-4 .. 1e-2)"""
    hidden_dim: int = 256
    """width of the two hidden layers of the actor and the critics"""
    disc_hidden_dim: int = 100
    """width of the two hidden layers of the discriminator"""
    gradient_penalty: float = 10.0
    """lambda_gp, the weight of the gradient penalty on interpolates (0: off)"""
    gp_frequency: int = 1
    """lazy GP: the penalty joins every this many discriminator updates, weighted gp_frequency * lambda_gp"""
    reward_type: Optional[Literal["gail", "airl"]] = None
    """R^I: gail = -log(1 - D), airl = log D - log(1 - D); default: from the experts (defaults_from_experts)"""
    exploration_scale: Literal["imitation", "unit"] = "imitation"
    """R^E's scale: imitation = z(h) SD_batch(R^I), so that w is exploration's share of the spread; unit = z(h)"""
    absorbing_states: Optional[bool] = None
    """DAC's absorbing state after each termination, in the replay buffer, the expert data and D; default: from the experts"""
    reseed_every: int = 10
    """reset the environment with a new seed every this many episodes (paper section III-A)"""
    exploration_weight: float = 0.1
    """w_0, the initial weight of the exploration signal R^E"""
    # the controller
    controller: Literal["gap", "paper"] = "gap"
    """gap: a stall raises w only while the policy's actions are still far from the expert's [choice]; paper: a stall always does"""
    gap_threshold: float = 0.75
    """Gamma*: at an imitation gap Gamma >= Gamma* the paper's rule applies; below it, near the expert, w falls"""
    min_weight: float = 0.0
    """w_min, the lower bound of w"""
    max_weight: float = 0.5
    """w_max, the upper bound of w"""
    adaptation_rate: float = 0.05
    """eta_w, the step size of the controller"""
    max_weight_change: float = 0.01
    """delta_w, the bound on |w_{t+1} - w_t| per update (inf: no bound, the paper's ablation)"""
    target_progress: float = 0.1
    """p*, the normalised progress per window the controller aims for"""
    adapt_window: int = 1000
    """K: the controller compares the newest K transitions with the K before, every K steps"""
    # reliability
    checkpoint_every: int = 50_000
    """save a resumable checkpoint every this many steps (at the next episode end), and on SIGINT/SIGTERM"""
    resume: Optional[str] = None
    """continue the run in this folder (runs/<run_name>) with the settings it was started with"""


def make_env(env_id: str):
    env = make_checked_env(env_id)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    # the absorbing-state indicator (§4): one more input, 0 in every real state
    space = env.observation_space
    space = gym.spaces.Box(np.append(space.low, 0).astype(space.dtype), np.append(space.high, 1).astype(space.dtype), dtype=space.dtype)
    return gym.wrappers.TransformObservation(env, lambda obs: np.append(obs, 0).astype(space.dtype), space)


# Networks (§2)

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class Actor(nn.Module):
    """Squashed Gaussian pi(a|s): a = tanh(u) * scale + bias, u ~ N(mean, std)."""

    def __init__(self, env, hidden_dim: int):
        super().__init__()
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        self.trunk = nn.Sequential(nn.Linear(obs_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, hidden_dim), nn.ReLU())
        self.mean = nn.Linear(hidden_dim, act_dim)
        self.log_std = nn.Linear(hidden_dim, act_dim)
        high, low = env.action_space.high, env.action_space.low
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, obs):
        """A reparameterised sample a ~ pi(.|s) and log pi(a|s), tanh correction included."""
        hidden = self.trunk(obs)
        mean = self.mean(hidden)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(self.log_std(hidden)) + 1)
        noise = torch.randn_like(mean)
        pre_tanh = mean + log_std.exp() * noise
        # log N(u; mean, std) - log|d a / d u|, with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))
        log_prob = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        log_prob = log_prob - 2.0 * (math.log(2.0) - pre_tanh - F.softplus(-2.0 * pre_tanh)) - self.action_scale.log()
        return torch.tanh(pre_tanh) * self.action_scale + self.action_bias, log_prob.sum(-1)

    def deterministic(self, obs):
        return torch.tanh(self.mean(self.trunk(obs))) * self.action_scale + self.action_bias


class VectorizedLinear(nn.Module):
    """`ensemble_size` independent linear layers applied in one batched matmul (as in CORL)."""

    def __init__(self, in_features: int, out_features: int, ensemble_size: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(ensemble_size, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(ensemble_size, 1, out_features))
        bound = 1 / math.sqrt(in_features)  # nn.Linear's default init, per member
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x):  # (E, B, in) -> (E, B, out)
        return torch.baddbmm(self.bias, x, self.weight)


class TwinCritic(nn.Module):
    """Q_theta1 and Q_theta2 fused: both first layers are one Linear(in, 2 * hidden) on the shared input
    (s, a), and the later layers a two-member ensemble, one baddbmm each for both critics."""

    def __init__(self, env, hidden_dim: int):
        super().__init__()
        in_dim = env.observation_space.shape[0] + env.action_space.shape[0]
        self.hidden_dim = hidden_dim
        self.input_layer = nn.Linear(in_dim, 2 * hidden_dim)
        self.hidden_layer = VectorizedLinear(hidden_dim, hidden_dim, 2)
        self.output_layer = VectorizedLinear(hidden_dim, 1, 2)

    def forward(self, obs, action):  # -> (2, B): Q_1 and Q_2
        hidden = torch.relu(self.input_layer(torch.cat([obs, action], -1)))
        hidden = hidden.view(-1, 2, self.hidden_dim).transpose(0, 1)  # (B, 2H) -> (2, B, H)
        hidden = torch.relu(self.hidden_layer(hidden))
        return self.output_layer(hidden).squeeze(-1)


@torch.no_grad()
def soft_update(target_params, params, tau: float) -> None:
    """theta^- <- tau theta + (1 - tau) theta^-, outside autograd. Recorded by autograd, each update would
    chain onto the last one and the targets' history would grow by a few KB per step without end."""
    torch._foreach_lerp_(target_params, params, tau)


# [choice] §4: s_abs is at the expert's mean and the GP bounds D's slope, so at 1 D(s_abs) stayed near the expert's logit
INDICATOR_SCALE = 10.0


class Discriminator(nn.Module):
    """D_psi(s, a) as one logit, on inputs standardised with the expert data's statistics [choice].
    The absorbing-state indicator, the last input of s, enters as 0 or INDICATOR_SCALE (§4)."""

    def __init__(self, expert_obs, expert_actions, hidden_dim: int):
        super().__init__()
        expert_inputs = torch.cat([expert_obs, expert_actions], -1)
        self.obs_dim = expert_obs.shape[1]
        mean, std = expert_inputs.mean(0), expert_inputs.std(0).clamp(min=1e-2)  # [choice] floor for constant dims
        mean[self.obs_dim - 1], std[self.obs_dim - 1] = 0.0, 1.0 / INDICATOR_SCALE
        self.register_buffer("input_mean", mean)
        self.register_buffer("input_std", std)
        self.net = nn.Sequential(
            nn.Linear(expert_inputs.shape[1], hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, 1),
        )  # fmt: skip

    def normalize(self, obs, action):
        return (torch.cat([obs, action], -1) - self.input_mean) / self.input_std

    def forward(self, inputs):  # standardised (s, a) -> logit
        return self.net(inputs).squeeze(-1)

    def absorbing_state(self):
        """s_abs and a_abs [choice]: the expert's mean (zero in D's standardised inputs), indicator 1."""
        obs, action = self.input_mean[: self.obs_dim].clone(), self.input_mean[self.obs_dim :].clone()
        obs[-1] = 1.0
        return obs, action


class ReplayBuffer:
    """(s, a, s', terminated) in preallocated numpy arrays; sampled through torch views of them.
    No rewards: R^I is computed from the current discriminator each time a batch is sampled."""

    KEYS = ("obs", "actions", "next_obs", "terminations")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, device):
        self.capacity, self.size, self.pos, self.device = capacity, 0, 0, device
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, act_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.terminations = np.zeros(capacity, dtype=np.float32)
        self.views = {key: torch.from_numpy(getattr(self, key)) for key in self.KEYS}

    def add(self, obs, action, next_obs, terminated):
        i = self.pos
        self.obs[i], self.actions[i], self.next_obs[i], self.terminations[i] = obs, action, next_obs, terminated
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, keys: tuple[str, ...] = KEYS):
        idx = torch.randint(self.size, (batch_size,))
        if self.device.type == "cuda":  # through pinned memory, so that the copy does not block the CPU
            return [self.views[key][idx].pin_memory().to(self.device, non_blocking=True) for key in keys]
        return [self.views[key][idx].to(self.device) for key in keys]

    def state_dict(self):
        n = self.size  # the filled part only; pos tells where writing continues
        return {"size": n, "pos": self.pos, **{key: torch.from_numpy(getattr(self, key)[:n].copy()) for key in self.KEYS}}

    def load_state_dict(self, state):
        if state["size"] > self.capacity:
            raise InputError(f"checkpoint: its replay buffer holds {state['size']} transitions, more than --buffer-size {self.capacity}")
        self.size, self.pos = state["size"], state["pos"] % self.capacity
        for key in self.KEYS:
            getattr(self, key)[: self.size] = state[key].numpy()


# Rewards (§3, steps 3-5)


def defaults_from_experts(terminations, num_episodes: int) -> tuple[str, bool]:
    """[choice] §4, one rule for every task: R^I's form and the absorbing state, from how the expert's episodes end.
    Where most end in a termination (a goal reached), a positive R^I = -log(1 - D) would pay for putting off
    the end, and one s_abs after a success and after a failure alike would reward both: airl's signed
    log D - log(1 - D), no absorbing state. Where they run to the time limit, a termination is a failure:
    gail's -log(1 - D), with DAC's absorbing state to price it."""
    goal_reaching = float(np.sum(terminations)) > 0.5 * num_episodes
    return ("airl", False) if goal_reaching else ("gail", True)


def imitation_reward(logits, reward_type: str):
    """R^I from D's logit: gail = -log(1 - D) = softplus(logit); airl = log D - log(1 - D) = logit."""
    return F.softplus(logits) if reward_type == "gail" else logits


def exploration_reward(log_prob, imitation_rewards=None, real=None):
    """R^E: the entropy estimate h = -log pi(a~|s), standardised over the batch's real states [choice], and,
    given the batch's R^I, put on its scale: z(h) SD(R^I) over the same states [choice]; 0 at s_abs (real = 0).
    (Dividing h by |A| first, for a per-dimension estimate, changes nothing after standardising.)"""
    entropy, real = -log_prob, torch.ones_like(log_prob) if real is None else real

    def mean_and_std(x):  # over the real states, by masked sums: no device sync
        mean = (x * real).sum() / real.sum().clamp(min=2)
        return mean, (((x - mean) * real).pow(2).sum() / (real.sum().clamp(min=2) - 1)).sqrt()

    entropy_mean, entropy_std = mean_and_std(entropy)
    standardized = (entropy - entropy_mean) / (entropy_std + 1e-8) * real
    return standardized if imitation_rewards is None else standardized * mean_and_std(imitation_rewards)[1]


def gradient_penalty_of(disc, expert_inputs, policy_inputs):
    """[choice] DAC's (||grad_x D(x)|| - 1)^2 on x between expert and policy pairs (standardised)."""
    mix = torch.rand(expert_inputs.shape[0], 1, device=expert_inputs.device)
    interpolates = (mix * expert_inputs + (1 - mix) * policy_inputs).requires_grad_(True)
    grad = torch.autograd.grad(disc(interpolates).sum(), interpolates, create_graph=True)[0]
    return (grad.norm(dim=1) - 1).pow(2).mean()


# The adaptive controller (§6)


def learning_progress(recent, previous) -> float:
    """g^_t = (mean R^A over the newest K - mean over the K before) / (std over the 2K + 1e-8)."""
    recent, previous = (torch.as_tensor(x, dtype=torch.float64).reshape(-1) for x in (recent, previous))
    pooled = torch.cat([recent, previous])
    if not (recent.numel() and previous.numel() and torch.isfinite(pooled).all()):
        raise ValueError("learning_progress needs two non-empty windows of finite R^A")
    scale = float(pooled.abs().max()) or 1.0  # the same ratio, on R^A / scale, so that no square overflows
    return float(((recent / scale).mean() - (previous / scale).mean()) / ((pooled / scale).std(correction=0) + 1e-8 / scale))


def imitation_gap(policy_actions, expert_actions, action_scale) -> float:
    """Gamma, how far the deterministic policy acts from the expert at the expert's own states [choice]:
    the squared error summed over the action dimensions, over the expert's action variance summed the
    same way (each floored at (0.05 scale)^2, for a dimension the expert keeps constant), i.e. the share
    of the expert's action variance the policy does not reproduce. 0 is a copy of the expert; 1 is no
    closer than the expert's mean action."""
    policy, expert = (torch.as_tensor(x, dtype=torch.float64) for x in (policy_actions, expert_actions))
    if not (policy.ndim == 2 and policy.shape == expert.shape and policy.numel() and torch.isfinite(torch.cat([policy, expert])).all()):
        raise ValueError("imitation_gap needs finite (N, |A|) policy and expert actions of one shape, N >= 1")
    scale = torch.as_tensor(action_scale, dtype=torch.float64)
    if not (scale.numel() in (1, expert.shape[1]) and torch.isfinite(scale).all() and (scale > 0).all()):
        raise ValueError("imitation_gap needs a positive, finite action_scale: one value or one per action dimension")
    variance = expert.var(0, correction=0).clamp(min=1e-12).maximum((0.05 * scale.reshape(-1)) ** 2)
    return float(((policy - expert) ** 2).mean(0).sum() / variance.sum())


def learning_signal(progress: float, target_progress: float, gap: Optional[float] = None, gap_threshold: float = 0.75) -> float:
    """g_t = tanh((p* - g^_t) / p*): > 0 when progress stalls or regresses, < 0 above target (the paper).
    Given the imitation gap Gamma [choice]: the paper's g_t while the policy is far from the expert
    (Gamma >= Gamma*), so that a stall there still raises w, and -1 near the expert, so that a stable
    policy gets more imitation, however flat its progress."""
    if math.isnan(progress) or not 0 < target_progress < math.inf:
        raise ValueError("learning_signal needs a non-NaN progress and 0 < p* < inf")
    if gap is not None and not (math.isfinite(gap) and 0 < gap_threshold < math.inf):
        raise ValueError("learning_signal needs a finite gap and 0 < gap_threshold < inf")
    signal = math.tanh((target_progress - progress) / target_progress)
    return signal if gap is None or gap >= gap_threshold else -1.0


def next_exploration_weight(weight: float, progress: float, *, target_progress: float, adaptation_rate: float,
                            max_change: float, min_weight: float, max_weight: float, gap: Optional[float] = None,
                            gap_threshold: float = 0.75) -> float:  # fmt: skip
    """w_{t+1} = clip(w_t + clip(eta_w g_t, -delta_w, delta_w), w_min, w_max); gap=None is the paper's rule."""
    if math.isnan(progress) or not (math.isfinite(weight + adaptation_rate) and 0 < target_progress < math.inf and max_change >= 0
                                    and min_weight <= max_weight):  # fmt: skip
        raise ValueError("next_exploration_weight needs a non-NaN progress, finite w and eta_w, 0 < p* < inf, delta_w >= 0, w_min <= w_max")
    change = adaptation_rate * learning_signal(progress, target_progress, gap, gap_threshold)
    change = max(-max_change, min(max_change, change))
    return float(max(min_weight, min(max_weight, weight + change)))


@torch.no_grad()
def score_windows(rb, disc, actor, weight: float, window: int, reward_type: str, on_imitation_scale: bool):
    """R^A of the newest K env steps and of the K before, both scored now with the current D, actor
    and w_t [choice], so that their difference measures the policy's change, not D's drift or w's own
    effect. h is standardised over the 2K pooled, so both windows share one scale. s_abs's self-loops
    (indicator 1) are no env step: left out, each window spans K steps."""
    span = min(rb.size, 4 * window)  # a self-loop follows each terminal step: 4K entries hold >= 2K steps
    idx = torch.arange(rb.pos - span, rb.pos) % rb.capacity  # oldest first
    idx = idx[rb.views["obs"][idx, -1] == 0][-2 * window :]
    obs, actions = (rb.views[key][idx].to(rb.device) for key in ("obs", "actions"))
    rewards_imitation = imitation_reward(disc(disc.normalize(obs, actions)), reward_type)
    rewards_exploration = exploration_reward(actor(obs)[1], rewards_imitation if on_imitation_scale else None, 1.0 - obs[:, -1])
    rewards = (1 - weight) * rewards_imitation + weight * rewards_exploration
    return rewards[window:], rewards[:window]


def adapt(args, rb, disc, actor, weight: float, expert_obs, expert_actions, window_index: int):
    """One controller update: score the two windows (with the controller's own noise, §8), measure the
    imitation gap, step w. Returns w_{t+1} and (progress, signal, gap) for the log."""
    device = expert_obs.device
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(derived_seeds(args.seed, "controller", window_index)[-1])
        recent, previous = score_windows(rb, disc, actor, weight, args.adapt_window, args.reward_type, args.exploration_scale == "imitation")
    progress = learning_progress(recent, previous)
    with torch.no_grad():  # Gamma: the deterministic actor at the expert's states against the expert's actions
        measured_gap = imitation_gap(actor.deterministic(expert_obs), expert_actions, actor.action_scale)
    gap = measured_gap if args.controller == "gap" else None  # the paper's rule ignores it
    weight = next_exploration_weight(weight, progress, target_progress=args.target_progress, adaptation_rate=args.adaptation_rate,
                                     max_change=args.max_weight_change, min_weight=args.min_weight, max_weight=args.max_weight,
                                     gap=gap, gap_threshold=args.gap_threshold)  # fmt: skip
    return weight, (progress, learning_signal(progress, args.target_progress, gap, args.gap_threshold), measured_gap)


# The update (§3): step 1 here, steps 2-8 in the loop


def update_discriminator(disc, disc_optimizer, expert_inputs, policy_inputs, gp_weight: float):
    """Step 1: L_D = mean BCE(D(expert) -> 1) + mean BCE(D(policy) -> 0) + gp_weight GP, the sum of the
    two means; one Adam step. Returns the loss and the 2B logits (expert first)."""
    logits = disc(torch.cat([expert_inputs, policy_inputs]))
    half = expert_inputs.shape[0]
    loss = F.softplus(-logits[:half]).mean() + F.softplus(logits[half:]).mean()
    if gp_weight > 0:
        loss = loss + gp_weight * gradient_penalty_of(disc, expert_inputs, policy_inputs)
    disc_optimizer.zero_grad(set_to_none=True)
    loss.backward()
    disc_optimizer.step()
    return loss, logits


@torch.no_grad()
def explore(actor, obs, exploration_std, action_low, action_high):
    """The rollout's action: a ~ pi(.|s) plus TD3's exploration noise N(0, sigma_explore scale), clipped to the bounds."""
    action = actor(torch.as_tensor(obs, dtype=torch.float32, device=action_low.device))[0]
    return (action + torch.randn_like(action) * exploration_std).clamp(action_low, action_high).cpu().numpy()


def actor_samples(actor, obs, next_obs, with_gradient: bool):
    """a ~ pi(.|s) and a' ~ pi(.|s') with their log-probabilities. On actor steps the sample at s keeps its
    gradient, and the backward pass runs over s alone; otherwise one pass over s and s', without gradients."""
    if with_gradient:
        actions, log_prob = actor(obs)
        with torch.no_grad():
            next_actions, next_log_prob = actor(next_obs)
        return actions, log_prob, next_actions, next_log_prob
    with torch.no_grad():
        actions, log_prob = actor(torch.cat([obs, next_obs]))
    (actions, next_actions), (log_prob, next_log_prob) = actions.chunk(2), log_prob.chunk(2)
    return actions, log_prob, next_actions, next_log_prob


def main(args: Args) -> None:
    args, checkpoint = experiment.load_checkpoint(args, SCRIPT, CHECKPOINT_FORMAT, RESUME_OVERRIDES) if args.resume else (args, None)
    args.expert_path = args.expert_path or default_expert_path(args.env_id)
    check_args(args)
    video_folder = experiment.check_video(args.env_id, args.capture_video)  # before the env: MuJoCo picks its GL backend once
    env = make_env(args.env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    expert = load_experts_for(args.expert_path, args.env_id, obs_dim - 1, act_dim, env.action_space)  # s without the indicator
    expert = keep_expert_subset(expert, args.expert_episodes, args.expert_subsample, args.seed)
    reward_type, absorbing_states = defaults_from_experts(expert["terminations"], len(expert["episode_returns"]))
    args.reward_type = args.reward_type or reward_type
    args.absorbing_states = absorbing_states if args.absorbing_states is None else args.absorbing_states
    run_dir, run_name, writer = experiment.open_run(args, checkpoint)
    video_folder = video_folder and os.path.join(run_dir, "videos")
    checkpoint_path = os.path.join(run_dir, "checkpoint.pt")
    device = experiment.seed_and_pick_device(args.seed, args.torch_threads, args.cuda)
    env.action_space.seed(args.seed)
    action_low = torch.as_tensor(env.action_space.low, device=device)
    action_high = torch.as_tensor(env.action_space.high, device=device)

    # networks (§2), and the expert's standardised (s, a), with s_abs after each terminated episode (§4)
    actor = Actor(env, args.hidden_dim).to(device)
    qf = TwinCritic(env, args.hidden_dim).to(device)
    qf_target = TwinCritic(env, args.hidden_dim).to(device)
    qf_target.load_state_dict(qf.state_dict())
    qf_target.requires_grad_(False)
    expert_obs = torch.as_tensor(np.pad(expert["observations"], ((0, 0), (0, 1))), device=device)  # indicator 0
    expert_actions = torch.as_tensor(expert["actions"], device=device)
    expert_mean_return = float(expert["episode_returns"].mean())  # R_e, the threshold for P_E
    disc = Discriminator(expert_obs, expert_actions, args.disc_hidden_dim).to(device)
    expert_inputs_all = disc.normalize(expert_obs, expert_actions)  # the statistics are fixed: standardise once
    absorbing_obs, absorbing_action = disc.absorbing_state()
    if args.absorbing_states:
        absorbing_inputs = disc.normalize(absorbing_obs, absorbing_action).expand(int(expert["terminations"].sum()), -1)
        expert_inputs_all = torch.cat([expert_inputs_all, absorbing_inputs])
    absorbing_transition = [x.cpu().numpy() for x in (absorbing_obs, absorbing_action, absorbing_obs)]
    fused = device.type in ("cpu", "cuda")
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.policy_lr, fused=fused)
    q_optimizer = torch.optim.Adam(qf.parameters(), lr=args.q_lr, fused=fused)
    disc_optimizer = torch.optim.Adam(disc.parameters(), lr=args.disc_lr, fused=fused)
    try:
        rb = ReplayBuffer(obs_dim, act_dim, args.buffer_size, device)
    except MemoryError:
        raise InputError(f"--buffer-size {args.buffer_size}: the replay buffer does not fit in memory") from None

    # hot-loop constants, read once
    gamma, tau, batch_size, alpha = args.gamma, args.tau, args.batch_size, args.alpha
    policy_frequency, disc_frequency, learning_starts = args.policy_frequency, args.disc_frequency, args.learning_starts
    gradient_penalty, gp_frequency, reward_type = args.gradient_penalty, args.gp_frequency, args.reward_type
    num_expert, absorbing_states = expert_inputs_all.shape[0], args.absorbing_states
    exploration_std = args.exploration_noise * actor.action_scale
    target_std, noise_clip, action_scale = args.target_noise, args.noise_clip, actor.action_scale
    exploration_weight = args.exploration_weight  # w_t, starting at w_0
    adapt_window = args.adapt_window
    q_params, q_target_params = list(qf.parameters()), list(qf_target.parameters())
    on_imitation_scale, eval_every = args.exploration_scale == "imitation", args.eval_every

    networks = {"actor": actor, "qf": qf, "qf_target": qf_target, "discriminator": disc,
                "actor_optimizer": actor_optimizer, "q_optimizer": q_optimizer, "disc_optimizer": disc_optimizer}  # fmt: skip
    state = {"global_step": 0, "episode": 0, "reseeds": 0, "training_returns": [], "exploration_weight": exploration_weight, "train_time_s": 0.0}
    if checkpoint is not None:
        for key, module in networks.items():
            module.load_state_dict(checkpoint[key])
        rb.load_state_dict(checkpoint["replay_buffer"])
        state = {key: checkpoint[key] for key in state}
        experiment.restore_rng_state(checkpoint["rng"], env, args.seed)
    global_step, exploration_weight, training_returns, segment_start = state["global_step"], state["exploration_weight"], state["training_returns"], time.time()
    logs = RunLogs(run_dir, ["episode", "global_step", "return", "length", "exploration_weight"], checkpoint)
    guard = NaNGuard(device, checkpoint_path)
    tape = experiment.EpisodeTape(checkpoint and checkpoint.get("episode_tape"))
    zero = torch.zeros((), device=device)
    actor_loss, disc_loss, disc_logits = zero, zero, torch.zeros(2 * batch_size, device=device)

    def test_policy(obs):
        """a = tanh(mean(s)) for the test protocol, whose env gives s without the indicator: 0, a real state."""
        with torch.no_grad():
            return actor.deterministic(torch.as_tensor(np.append(obs, 0), dtype=torch.float32, device=device)).cpu().numpy()

    def save_checkpoint():
        guard.check(global_step, **{f"{key} weights": torch.cat([p.reshape(-1) for p in networks[key].parameters()]) for key in ("actor", "qf", "discriminator")})
        logs.flush()
        writer.flush()
        save_torch({"format": CHECKPOINT_FORMAT, "script": SCRIPT, "args": asdict(args), **{key: m.state_dict() for key, m in networks.items()},
                    "replay_buffer": rb.state_dict(), **state, "global_step": global_step, "exploration_weight": exploration_weight,
                    "train_time_s": state["train_time_s"] + time.time() - segment_start, "rng": experiment.rng_state(env),
                    "episode_tape": tape.state_dict(), "obs": obs}, checkpoint_path)  # fmt: skip
        guard.last_good_step = global_step

    def reset_env():
        """Reseed protocol: every reseed_every episodes the env restarts from the next seed of its reseed stream."""
        if state["episode"] == 0:
            return tape.reset(env, args.seed)
        if state["episode"] % args.reseed_every == 0:
            state["reseeds"] += 1
            return tape.reset(env, derived_seeds(args.seed, "reseed", state["reseeds"])[-1])
        return tape.reset(env)

    def done_training():
        return state["episode"] >= args.total_episodes if args.total_episodes > 0 else global_step >= args.total_timesteps

    experiment.catch_stop_signals()
    last_checkpoint_step = guard.last_good_step = global_step
    console = Progress(args.total_timesteps if args.total_episodes == 0 else 0, global_step)
    log_step, log_time = global_step, time.time()
    obs = tape.replay(env, checkpoint["obs"]) if tape.start is not None else reset_env()  # a mid-episode checkpoint goes on
    while not done_training():
        # rollout: uniform random actions first, then a ~ pi(.|s) plus TD3 exploration noise
        action = env.action_space.sample() if global_step < learning_starts else explore(actor, obs, exploration_std, action_low, action_high)
        next_obs, _, terminated, truncated, info = env.step(action)
        tape.record(action)
        global_step += 1
        # s' is the true last observation (we reset by hand, so nothing crosses an episode boundary), and only
        # a termination leads into s_abs (§4), or, without absorbing states, cuts the bootstrap
        if terminated and absorbing_states:
            rb.add(obs, action, absorbing_transition[0], False)
            rb.add(*absorbing_transition, False)  # s_abs loops on itself
        else:
            rb.add(obs, action, next_obs, terminated)
        obs = next_obs

        if global_step > learning_starts:
            # 1. discriminator, on B expert and B replay pairs; the GP lazily (as StyleGAN2's R1) when gp_frequency > 1
            if global_step % disc_frequency == 0:
                expert_inputs = expert_inputs_all[torch.randint(num_expert, (batch_size,), device=device)]
                policy_inputs = disc.normalize(*rb.sample(batch_size, keys=("obs", "actions")))
                gp_weight = gp_frequency * gradient_penalty if global_step % (disc_frequency * gp_frequency) == 0 else 0.0
                disc_loss, disc_logits = update_discriminator(disc, disc_optimizer, expert_inputs, policy_inputs, gp_weight)

            # 2. a replay batch, and the actor's samples at s and s'
            b_obs, b_actions, b_next_obs, b_terminations = rb.sample(batch_size)
            real, next_real = 1.0 - b_obs[:, -1], 1.0 - b_next_obs[:, -1:]  # 0 at s_abs, whose one action is a_abs
            actor_step = global_step % policy_frequency == 0
            pi_actions, log_prob, next_actions, next_log_prob = actor_samples(actor, b_obs, b_next_obs, actor_step)
            with torch.no_grad():
                # 3. R^I from the current D at sample time
                rewards_imitation = imitation_reward(disc(disc.normalize(b_obs, b_actions)), reward_type)
                # 4. R^E from the entropy estimate at s, with a fresh a~ ~ pi(.|s); none at s_abs
                rewards_exploration = exploration_reward(log_prob.detach(), rewards_imitation if on_imitation_scale else None, real)
                # 5. R^A = (1 - w) R^I + w R^E
                rewards = (1 - exploration_weight) * rewards_imitation + exploration_weight * rewards_exploration
                # 6. y = R^A + gamma (1 - terminated) (min_j Q_j^-(s', a~') - alpha log pi(a'|s')), a~' TD3-smoothed
                smoothing = (torch.randn_like(next_actions) * target_std).clamp(-noise_clip, noise_clip) * action_scale
                next_actions = (next_actions + smoothing).clamp(action_low, action_high)
                next_actions = next_real * next_actions + (1 - next_real) * absorbing_action  # no choice, no entropy at s_abs
                next_q = qf_target(b_next_obs, next_actions).min(0).values - alpha * next_real.squeeze(-1) * next_log_prob
                target_q = rewards + gamma * (1.0 - b_terminations) * next_q

            # 7. critic loss: sum_j MSE(Q_j(s, a), y)
            q_values = qf(b_obs, b_actions)
            qf_loss = (q_values - target_q).pow(2).mean(1).sum()
            q_optimizer.zero_grad(set_to_none=True)
            qf_loss.backward()
            q_optimizer.step()

            # 8. delayed actor: L_pi = E[alpha log pi(a|s) - min_j Q_j(s, a)] over real states; no critic parameter gradients
            if actor_step:
                qf.requires_grad_(False)
                actor_loss = ((alpha * log_prob - qf(b_obs, pi_actions).min(0).values) * real).sum() / real.sum().clamp(min=1)
                actor_optimizer.zero_grad(set_to_none=True)
                actor_loss.backward()
                actor_optimizer.step()
                qf.requires_grad_(True)
                soft_update(q_target_params, q_params, tau)  # theta^- <- tau theta + (1 - tau) theta^-
            guard.watch(global_step, **{"R^A": rewards, "losses/disc_loss": disc_loss, "losses/qf_loss": qf_loss, "losses/actor_loss": actor_loss})

            if global_step % 100 == 0:
                guard.check()
                sps, log_step, log_time = int((global_step - log_step) / (time.time() - log_time)), global_step, time.time()
                log_update(writer, global_step, sps, qf_loss, q_values, actor_loss, disc_loss, disc_logits, batch_size, rewards_imitation,
                           rewards_exploration, rewards, exploration_weight)  # fmt: skip

        # adaptive controller: every K steps, once 2K transitions exist after learning_starts
        if global_step - learning_starts >= 2 * adapt_window and (global_step - learning_starts) % adapt_window == 0:
            window_index = (global_step - learning_starts) // adapt_window
            guard.check()  # a NaN is named (and its step) before the controller meets it
            exploration_weight, controller_log = adapt(args, rb, disc, actor, exploration_weight, expert_obs, expert_actions, window_index)
            log_controller(writer, global_step, *controller_log, exploration_weight)

        if eval_every and global_step % eval_every == 0:  # periodic test; the training RNG is not touched
            test = evaluate.test_report(evaluate.run_test_episodes(test_policy, args.env_id, args.seed, args.eval_every_episodes,
                                                                 video_folder=video_folder, video_prefix=f"step{global_step}", stream=args.test_stream), expert_mean_return)
            log_test(writer, logs, global_step, test, exploration_weight)

        if terminated or truncated:
            tape.end()
            state["episode"] += 1
            episode_return, episode_length = log_episode(writer, info, global_step, training_returns)
            logs.episode([state["episode"], global_step, episode_return, episode_length, exploration_weight])
            if global_step - last_checkpoint_step >= args.checkpoint_every:
                save_checkpoint()
                last_checkpoint_step = global_step
            obs = reset_env()
        if experiment.stop_requested():  # at once: the episode in flight is on the tape, so any step resumes exactly
            save_checkpoint()
            raise experiment.stopped(global_step, run_dir)

        if console.due():
            last = f"{training_returns[-1]:.1f}" if training_returns else "-"
            console(global_step, f"{state['episode']} episodes | last return {last} | w {exploration_weight:.3f}")

    if global_step != last_checkpoint_step or checkpoint is None:
        save_checkpoint()  # the final state: a larger --total-timesteps continues it, a stop during evaluation resumes to it
    if experiment.stop_requested():  # asked for as the budget ran out: never dropped
        raise experiment.stopped(global_step, run_dir)
    train_time_s = state["train_time_s"] + time.time() - segment_start
    experiment.catch_stop_signals(False)
    console.close()
    logs.close()
    env.close()
    save_torch({"actor": actor.state_dict(), "qf": qf.state_dict(), "discriminator": disc.state_dict(),
                "disc_input_mean": disc.input_mean, "disc_input_std": disc.input_std,
                "exploration_weight": exploration_weight, "args": asdict(args)}, os.path.join(run_dir, "model.pt"), "the model")  # fmt: skip

    # evaluation: the shared test protocol of evaluate.py
    if args.eval_episodes > 0:
        returns = evaluate.run_test_episodes(test_policy, args.env_id, args.seed, args.eval_episodes, stream=args.test_stream, video_folder=video_folder, video_prefix="final")
        report = {"env_id": args.env_id, "seed": args.seed, "run_name": run_name, **evaluate.test_report(returns, expert_mean_return)}
        report["convergence_episode"] = evaluate.convergence_episode(training_returns)
        report["train_time_s"] = train_time_s
        report["expert_policy"] = evaluate.expert_policy_report(args.expert_path, expert_mean_return)  # the yardstick
        write_json_atomic(os.path.join(run_dir, "eval.json"), report)
        writer.add_scalar("final/expert_surpassing_rate", report["expert_surpassing_rate"], global_step)
        writer.add_scalar("final/mean_return", report["mean_return"], global_step)  # the final test: keys of its own
        print(f"test: {evaluate.format_report(report)}", flush=True)
    writer.close()
    print(f"run folder: {run_dir}", flush=True)


# ---------------------------------------------------------------------------------------------------
# Logging and input checks: not the method
# ---------------------------------------------------------------------------------------------------


def log_episode(writer, info, step, training_returns) -> tuple[float, int]:
    """A finished episode's environment return (monitoring only) and length, into the scalars and the list."""
    episode_return, episode_length = float(info["episode"]["r"]), int(info["episode"]["l"])
    training_returns.append(episode_return)
    writer.add_scalar("charts/episodic_return", episode_return, step)
    writer.add_scalar("charts/episodic_length", episode_length, step)
    return episode_return, episode_length


def log_update(writer, step, sps, qf_loss, q_values, actor_loss, disc_loss, disc_logits, batch_size, rewards_imitation,
               rewards_exploration, rewards, exploration_weight) -> None:  # fmt: skip
    writer.add_scalar("charts/SPS", sps, step)
    writer.add_scalar("losses/qf_loss", qf_loss.item(), step)
    writer.add_scalar("losses/qf_values", q_values.mean().item(), step)
    writer.add_scalar("losses/actor_loss", actor_loss.item(), step)
    writer.add_scalar("losses/disc_loss", disc_loss.item(), step)
    writer.add_scalar("disc/expert_accuracy", (disc_logits[:batch_size] > 0).float().mean().item(), step)
    writer.add_scalar("disc/policy_accuracy", (disc_logits[batch_size:] < 0).float().mean().item(), step)
    writer.add_scalar("rewards/imitation", rewards_imitation.mean().item(), step)
    writer.add_scalar("rewards/exploration", rewards_exploration.mean().item(), step)
    writer.add_scalar("rewards/learning_signal", rewards.mean().item(), step)
    writer.add_scalar("charts/exploration_weight", exploration_weight, step)


def log_test(writer, logs, step, test, exploration_weight) -> None:
    """A periodic test into evals.csv, the eval/* scalars and the console."""
    keys = experiment.EVALS_HEADER[1:-1]
    logs.test([step, *(test[key] for key in keys), exploration_weight])
    for key in keys:
        writer.add_scalar(f"eval/{key}", test[key], step)
    print(f"test at step {step}: {evaluate.format_report(test)}", flush=True)


def log_controller(writer, step, progress, signal, gap, exploration_weight) -> None:
    writer.add_scalar("adapt/progress", progress, step)
    writer.add_scalar("adapt/signal", signal, step)
    writer.add_scalar("adapt/gap", gap, step)
    writer.add_scalar("adapt/exploration_weight", exploration_weight, step)


RESUME_OVERRIDES = ("total_timesteps", "total_episodes", "eval_episodes", "eval_every", "eval_every_episodes", "checkpoint_every",
                    "torch_threads", "cuda", "track", "wandb_project_name", "wandb_entity", "capture_video")  # fmt: skip


def check_args(args: Args) -> None:
    """One-line errors for invalid settings, before anything is built."""
    experiment.check([
        (0 <= args.alpha < math.inf, "--alpha must be finite and >= 0"),
        (args.seed >= 0, "--seed must be >= 0"),
        (all(0 < lr < math.inf for lr in (args.policy_lr, args.q_lr, args.disc_lr)), "--policy-lr, --q-lr and --disc-lr must be finite and > 0"),
        (args.hidden_dim >= 1 and args.disc_hidden_dim >= 1, "--hidden-dim and --disc-hidden-dim must be >= 1"),
        (all(0 <= x < math.inf for x in (args.exploration_noise, args.target_noise, args.noise_clip)),
         "--exploration-noise, --target-noise and --noise-clip must be finite and >= 0"),
        (0 <= args.exploration_weight <= 1, "--exploration-weight must be in [0, 1]"),
        (0 <= args.min_weight <= args.max_weight <= 1, "--min-weight and --max-weight must satisfy 0 <= min <= max <= 1"),
        (args.min_weight <= args.exploration_weight <= args.max_weight, "--exploration-weight (w_0) must lie in [--min-weight, --max-weight]"),
        (args.max_weight_change > 0, "--max-weight-change must be > 0"),
        (args.adapt_window >= 1, "--adapt-window must be >= 1"),
        (0 < args.target_progress < math.inf, "--target-progress must be finite and > 0"),
        (0 < args.gap_threshold < math.inf, "--gap-threshold must be finite and > 0"),
        (0 <= args.adaptation_rate < math.inf, "--adaptation-rate must be finite and >= 0"),
        (4 * args.adapt_window <= args.buffer_size, "--adapt-window must be at most a quarter of --buffer-size"),
        (args.total_timesteps >= 1, "--total-timesteps must be >= 1"),
        (args.total_episodes >= 0, "--total-episodes must be >= 0"),
        (args.batch_size >= 2, "--batch-size must be >= 2"),
        (args.buffer_size >= 1, "--buffer-size must be >= 1"),
        (args.learning_starts >= 0, "--learning-starts must be >= 0"),
        (args.policy_frequency >= 1, "--policy-frequency must be >= 1"),
        (args.disc_frequency >= 1, "--disc-frequency must be >= 1"),
        (0 <= args.gradient_penalty < math.inf, "--gradient-penalty must be finite and >= 0"),
        (args.gp_frequency >= 1, "--gp-frequency must be >= 1"),
        (args.reseed_every >= 1, "--reseed-every must be >= 1"),
        (args.eval_episodes >= 0, "--eval-episodes must be >= 0"),
        (args.eval_every >= 0, "--eval-every must be >= 0"),
        (args.eval_every_episodes >= 1, "--eval-every-episodes must be >= 1"),
        (args.checkpoint_every >= 1, "--checkpoint-every must be >= 1"),
        (0 < args.tau <= 1, "--tau must be in (0, 1]"),
        (0 <= args.gamma <= 1, "--gamma must be in [0, 1]"),
    ])  # fmt: skip


if __name__ == "__main__":
    experiment.run_main(main, tyro.cli(Args))
