"""TD3-SAC-GAIL with a fixed exploration weight (docs/algorithm.md §2-§5).

Twin critics with TD3's clipped double-Q target, target policy smoothing and delayed actor updates,
and SAC's squashed-Gaussian actor with its entropy term (alpha fixed, or tuned as in SAC with --autotune).
They learn from R^A = (1 - w) R^I + w R^E: GAIL's discriminator D gives the imitation reward R^I, and the
policy's standardised entropy the exploration signal R^E.
Here w is a constant.

    python td3_sac_gail_fixed.py --env-id Hopper-v5
    python td3_sac_gail_fixed.py --env-id Hopper-v5 --alpha 0 --exploration-weight 0    # TD3-GAIL
    python td3_sac_gail_fixed.py --env-id Hopper-v5 --exploration-weight 0 --target-noise 0 \
        --exploration-noise 0 --policy-frequency 1                                         # SAC-GAIL
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Literal, Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

from common import experiment
from common.envs import make_checked_env, with_absorbing_indicator
from common.expert_data import ExpertArgs, defaults_from_experts, load_expert_data
from common.experiment import NonFiniteError  # noqa: F401 (for callers)
from common.replay import ReplayMemory

SCRIPT = os.path.basename(__file__)
CHECKPOINT_FORMAT = 4


@dataclass
class Args(ExpertArgs, experiment.RunArgs):
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    # the method
    buffer_size: int = 1_000_000
    """the replay memory buffer size"""
    gamma: float = 0.99
    """the discount factor gamma"""
    tau: float = 0.005
    """target smoothing coefficient"""
    batch_size: int = 256
    """the batch size B of every minibatch"""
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
    """the entropy coefficient alpha (the paper's best of 1e-4 .. 1e-2); the initial value with --autotune"""
    autotune: bool = False
    """tune alpha to a target entropy of -|A|, as SAC does (generate_experts.py does)"""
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
    """DAC's absorbing state after each termination, in the buffer, the expert data and D; default: from the experts"""
    exploration_weight: float = 0.1
    """w, the constant weight of the exploration signal R^E"""


def make_env(env_id: str):
    env = make_checked_env(env_id)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    return with_absorbing_indicator(env)  # s_abs's indicator (§4): one more input, 0 in every real state


# Networks (§2)

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class Actor(nn.Module):
    """Squashed Gaussian pi(a|s): a = tanh(u) * scale + bias, u ~ N(mean, std)."""

    def __init__(self, env, hidden_dim: int):
        super().__init__()
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        self.trunk = nn.Sequential(nn.Linear(obs_dim, hidden_dim), nn.ReLU(),
                                   nn.Linear(hidden_dim, hidden_dim), nn.ReLU())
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
    """theta^- <- tau theta + (1 - tau) theta^-, outside autograd."""
    torch._foreach_lerp_(target_params, params, tau)


class Discriminator(nn.Module):
    """D_psi(s, a) as one logit, on inputs standardised with the expert data's statistics [choice].
    The absorbing-state indicator, the last input of s, enters as 0 or INDICATOR_SCALE (§4)."""

    INDICATOR_SCALE = 10.0  # §4 [choice]

    def __init__(self, expert_obs, expert_actions, hidden_dim: int):
        super().__init__()
        expert_inputs = torch.cat([expert_obs, expert_actions], -1)
        self.obs_dim = expert_obs.shape[1]
        mean, std = expert_inputs.mean(0), expert_inputs.std(0).clamp(min=1e-2)  # [choice] floor for constant dims
        mean[self.obs_dim - 1], std[self.obs_dim - 1] = 0.0, 1.0 / self.INDICATOR_SCALE
        self.register_buffer("input_mean", mean)
        self.register_buffer("input_std", std)
        self.net = nn.Sequential(nn.Linear(expert_inputs.shape[1], hidden_dim), nn.ReLU(),
                                 nn.Linear(hidden_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, 1))

    def normalize(self, obs, action):
        return (torch.cat([obs, action], -1) - self.input_mean) / self.input_std

    def forward(self, inputs):  # standardised (s, a) -> logit
        return self.net(inputs).squeeze(-1)

    def absorbing_state(self):
        """s_abs and a_abs [choice]: the expert's mean (zero in D's standardised inputs), indicator 1."""
        obs, action = self.input_mean[: self.obs_dim].clone(), self.input_mean[self.obs_dim :].clone()
        obs[-1] = 1.0
        return obs, action


class ReplayBuffer(ReplayMemory):
    """Transitions, sampled uniformly (common/replay.py)."""

    KEYS = ("obs", "actions", "next_obs", "terminations")


# The update (§3)


def imitation_reward(logits, reward_type: str):
    """R^I from D's logit: gail = -log(1 - D) = softplus(logit); airl = log D - log(1 - D) = logit."""
    return F.softplus(logits) if reward_type == "gail" else logits


def exploration_reward(log_prob, imitation_rewards=None, real=None):
    """R^E: the entropy estimate h = -log pi(a~|s), standardised over the batch's real states [choice], and,
    given the batch's R^I, put on its scale: z(h) SD(R^I) over the same states [choice]; 0 at s_abs (real = 0)."""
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


def update_discriminator(disc, disc_optimizer, expert_inputs, policy_inputs, gp_weight: float):
    """Step 1: L_D = mean BCE(D(expert) -> 1) + mean BCE(D(policy) -> 0) + gp_weight GP, the sum of the
    two means; one Adam step. Returns the values to log."""
    logits = disc(torch.cat([expert_inputs, policy_inputs]))
    half = expert_inputs.shape[0]
    loss = F.softplus(-logits[:half]).mean() + F.softplus(logits[half:]).mean()
    if gp_weight > 0:
        loss = loss + gp_weight * gradient_penalty_of(disc, expert_inputs, policy_inputs)
    disc_optimizer.zero_grad(set_to_none=True)
    loss.backward()
    disc_optimizer.step()
    return {"losses/disc_loss": loss, "disc/expert_accuracy": (logits[:half] > 0).float().mean(),
            "disc/policy_accuracy": (logits[half:] < 0).float().mean()}


@torch.no_grad()
def explore(actor, obs, exploration_std, action_low, action_high):
    """The rollout's action: a ~ pi(.|s) plus TD3's exploration noise N(0, sigma_explore scale), clipped."""
    action = actor(torch.as_tensor(obs, dtype=torch.float32, device=action_low.device))[0]
    return (action + torch.randn_like(action) * exploration_std).clamp(action_low, action_high).cpu().numpy()


def smoothed(next_actions, args, action_scale, action_low, action_high):
    """a~' = clip(a' + clip(N(0, sigma_target), -c, c) scale): TD3's target policy smoothing."""
    noise = (torch.randn_like(next_actions) * args.target_noise).clamp(-args.noise_clip, args.noise_clip)
    return (next_actions + noise * action_scale).clamp(action_low, action_high)


def critic_loss(q_values, target_q):
    """sum_j MSE(Q_j(s, a), y) over the twin critics' (2, B) values."""
    return (q_values - target_q).pow(2).mean(1).sum()


def critic_target(qf_target, next_obs, next_actions, next_log_prob, rewards, terminations, alpha, gamma,
                  absorbing_action):
    """6. y = r + gamma (1 - terminated) (min_j Q_j^-(s', a~') - alpha log pi(a~'|s'))."""
    next_real = 1.0 - next_obs[:, -1:]  # 0 at s' = s_abs: there the one action a_abs, and no entropy term (§4)
    next_actions = next_real * next_actions + (1 - next_real) * absorbing_action
    next_q = qf_target(next_obs, next_actions).min(0).values - alpha * next_real.squeeze(-1) * next_log_prob
    return rewards + gamma * (1.0 - terminations) * next_q


def masked_mean(values, real):
    """The mean over the real states (real = 1), s_abs (real = 0) left out."""
    return (values * real).sum() / real.sum().clamp(min=1)


def update(batch, actor, qf, qf_target, disc, optimizers, alpha, log_alpha, exploration_weight, args, actor_step: bool,
           action_low, action_high, absorbing_action):
    """The update (§3) on one replay batch: the critics' TD step, and on actor steps the actor, alpha and the
    targets. Returns the values to log."""
    actor_optimizer, q_optimizer = optimizers
    obs, actions, next_obs, terminations = batch
    real = 1.0 - obs[:, -1]  # 0 at s_abs, whose one action is a_abs
    with torch.set_grad_enabled(actor_step):  # a~ ~ pi(.|s) for R^E, and on actor steps for the actor's loss
        pi_actions, log_prob = actor(obs)
    with torch.no_grad():
        next_actions, next_log_prob = actor(next_obs)
        # 3-5. R^I from the current D; R^E from the entropy estimate at s (none at s_abs); R^A = (1 - w) R^I + w R^E
        rewards_imitation = imitation_reward(disc(disc.normalize(obs, actions)), args.reward_type)
        scale = rewards_imitation if args.exploration_scale == "imitation" else None
        rewards_exploration = exploration_reward(log_prob.detach(), scale, real)
        rewards = (1 - exploration_weight) * rewards_imitation + exploration_weight * rewards_exploration
        next_actions = smoothed(next_actions, args, actor.action_scale, action_low, action_high)
        target_q = critic_target(qf_target, next_obs, next_actions, next_log_prob, rewards, terminations, alpha,
                                 args.gamma, absorbing_action)

    # 7. critic loss
    q_values = qf(obs, actions)
    qf_loss = critic_loss(q_values, target_q)
    q_optimizer.zero_grad(set_to_none=True)
    qf_loss.backward()
    q_optimizer.step()
    logs = {"rewards/imitation": rewards_imitation.mean(), "rewards/exploration": rewards_exploration.mean(),
            "rewards/learning_signal": rewards.mean(), "losses/qf_loss": qf_loss, "losses/qf_values": q_values.mean()}

    # 8. delayed actor: L_pi = E[alpha log pi(a|s) - min_j Q_j(s, a)]; no critic parameter gradients
    if actor_step:
        qf.requires_grad_(False)
        actor_loss = masked_mean(alpha * log_prob - qf(obs, pi_actions).min(0).values, real)
        loss = actor_loss
        if args.autotune:  # SAC's alpha loss: -log alpha (log pi + target entropy -|A|)
            loss = loss - log_alpha * (masked_mean(log_prob.detach(), real) - actions.shape[1])
        actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        actor_optimizer.step()
        qf.requires_grad_(True)
        soft_update(list(qf_target.parameters()), list(qf.parameters()), args.tau)
        logs["losses/actor_loss"] = actor_loss
    return logs


def main(args: Args):
    """Train; returns the actor and the training wall time in seconds, summed over resumed segments."""
    args, checkpoint = experiment.prepare(args, SCRIPT, CHECKPOINT_FORMAT, check_args)
    env = make_env(args.env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    expert = load_expert_data(args, obs_dim - 1, act_dim, env.action_space)  # no indicator
    args.reward_type, args.absorbing_states = defaults_from_experts(expert, args.reward_type, args.absorbing_states)
    run = experiment.Run(args, SCRIPT, CHECKPOINT_FORMAT, checkpoint, env, expert,
                         exploration_weight=lambda: exploration_weight)
    device = run.device
    action_low = torch.as_tensor(env.action_space.low, device=device)
    action_high = torch.as_tensor(env.action_space.high, device=device)

    # networks (§2), and alpha: fixed, or with --autotune a second parameter group of the actor's optimizer
    actor = Actor(env, args.hidden_dim).to(device)
    qf = TwinCritic(env, args.hidden_dim).to(device)
    qf_target = TwinCritic(env, args.hidden_dim).to(device)
    qf_target.load_state_dict(qf.state_dict())
    qf_target.requires_grad_(False)
    expert_obs = torch.as_tensor(np.pad(expert["observations"], ((0, 0), (0, 1))), device=device)  # indicator 0
    expert_actions = torch.as_tensor(expert["actions"], device=device)
    disc = Discriminator(expert_obs, expert_actions, args.disc_hidden_dim).to(device)
    expert_inputs_all = disc.normalize(expert_obs, expert_actions)  # D's inputs, standardised once; s_abs's below (§4)
    absorbing_obs, absorbing_action = disc.absorbing_state()
    if args.absorbing_states:
        absorbing_inputs = disc.normalize(absorbing_obs, absorbing_action).expand(int(expert["terminations"].sum()), -1)
        expert_inputs_all = torch.cat([expert_inputs_all, absorbing_inputs])
    absorbing_transition = [x.cpu().numpy() for x in (absorbing_obs, absorbing_action, absorbing_obs)]
    log_alpha = torch.tensor(math.log(args.alpha) if args.alpha > 0 else 0.0, device=device,
                             requires_grad=args.autotune)
    fused = device.type in ("cpu", "cuda")
    alpha_group = [{"params": [log_alpha], "lr": args.q_lr}] if args.autotune else []
    actor_optimizer = torch.optim.Adam([{"params": actor.parameters()}, *alpha_group], lr=args.policy_lr, fused=fused)
    q_optimizer = torch.optim.Adam(qf.parameters(), lr=args.q_lr, fused=fused)
    optimizers = (actor_optimizer, q_optimizer)
    disc_optimizer = torch.optim.Adam(disc.parameters(), lr=args.disc_lr, fused=fused)
    rb = ReplayBuffer(obs_dim, act_dim, args.buffer_size, device)
    networks = {"actor": actor, "qf": qf, "qf_target": qf_target,
                "actor_optimizer": actor_optimizer, "q_optimizer": q_optimizer,
                "discriminator": disc, "disc_optimizer": disc_optimizer}
    saved = run.restore(networks, rb, tensors={"log_alpha": log_alpha})
    alpha = log_alpha.detach().exp() if args.autotune else args.alpha
    exploration_weight = saved.get("exploration_weight", args.exploration_weight)  # w
    exploration_std = args.exploration_noise * actor.action_scale

    def test_policy(obs):
        """a = tanh(mean(s)) for the test protocol."""
        with torch.no_grad():
            obs = torch.as_tensor(np.append(obs, 0), dtype=torch.float32, device=device)  # indicator 0: a real state
            return actor.deterministic(obs).cpu().numpy()

    obs = run.start()
    for global_step in run.steps():
        # rollout: uniform random actions first, then a ~ pi(.|s) plus TD3 exploration noise
        if global_step <= args.learning_starts:
            action = env.action_space.sample()
        else:
            action = explore(actor, obs, exploration_std, action_low, action_high)
        next_obs, _, terminated, truncated, info = env.step(action)
        run.record(action)
        # s' is the true last observation (we reset by hand, so nothing crosses an episode boundary), and only
        # a termination leads into s_abs (§4), or, without absorbing states, cuts the bootstrap
        if terminated and args.absorbing_states:
            rb.add(obs, action, absorbing_transition[0], False)
            rb.add(*absorbing_transition, False)  # s_abs loops on itself
        else:
            rb.add(obs, action, next_obs, terminated)
        obs = next_obs

        if global_step > args.learning_starts:
            # 1. discriminator, on B expert and B replay pairs; the GP lazily (as StyleGAN2's R1) when gp_frequency > 1
            losses = {}
            if global_step % args.disc_frequency == 0:
                batch = torch.randint(len(expert_inputs_all), (args.batch_size,), device=device)
                expert_inputs = expert_inputs_all[batch]
                policy_inputs = disc.normalize(*rb.sample(args.batch_size, keys=("obs", "actions")))
                with_gp = global_step % (args.disc_frequency * args.gp_frequency) == 0
                gp_weight = args.gp_frequency * args.gradient_penalty if with_gp else 0.0
                losses = update_discriminator(disc, disc_optimizer, expert_inputs, policy_inputs, gp_weight)
            # 2. a replay batch, and the update
            actor_step = global_step % args.policy_frequency == 0
            losses |= update(rb.sample(args.batch_size), actor, qf, qf_target, disc, optimizers, alpha, log_alpha,
                             exploration_weight, args, actor_step, action_low, action_high, absorbing_action)
            if actor_step and args.autotune:
                alpha = log_alpha.detach().exp()
            run.watch(losses, **{"losses/alpha": alpha})

        run.periodic_test(test_policy)
        if terminated or truncated:
            obs = run.end_episode(info)
        run.after_step(obs)

    model = {"actor": actor.state_dict(), "qf": qf.state_dict(), "discriminator": disc.state_dict(),
             "disc_input_mean": disc.input_mean, "disc_input_std": disc.input_std,
             "exploration_weight": exploration_weight}
    train_time_s = run.finish(obs, model, test_policy)
    return actor, train_time_s


def check_args(args: Args) -> list[tuple[bool, str]]:
    """The checks that flag_checks' ranges leave out, before anything is built: (ok, message) pairs."""
    return [
        (args.alpha > 0 or not args.autotune, "--alpha must be > 0 with --autotune"),
        (args.batch_size >= 2, "--batch-size must be >= 2"),
    ]


if __name__ == "__main__":
    experiment.run_main(main, tyro.cli(Args))
