"""The TD3-SAC hybrid on the environment's reward (docs/algorithm.md §1-§3): the RL learner of the ladder.

Twin critics with TD3's clipped double-Q target, target policy smoothing and delayed actor updates,
and SAC's squashed-Gaussian actor with its entropy term (alpha fixed, or tuned as in SAC with --autotune).
`generate_experts.py` trains it per seed for the expert data. What GAIL adds: `diff td3_sac.py td3_sac_gail_fixed.py`.

    python td3_sac.py --env-id Hopper-v5
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import gymnasium as gym
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

from common import experiment
from common.envs import make_checked_env
from common.experiment import NonFiniteError  # noqa: F401 (for callers)
from common.replay import ReplayMemory

SCRIPT = os.path.basename(__file__)
CHECKPOINT_FORMAT = 4


@dataclass
class Args(experiment.RunArgs):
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
    policy_frequency: int = 2
    """the actor (and the targets) update once every this many critic updates (TD3's delay)"""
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


def make_env(env_id: str):
    env = make_checked_env(env_id)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    return env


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


class ReplayBuffer(ReplayMemory):
    """Transitions, sampled uniformly (common/replay.py)."""

    KEYS = ("obs", "actions", "next_obs", "rewards", "terminations")


# The update (§3)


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


def critic_target(qf_target, next_obs, next_actions, next_log_prob, rewards, terminations, alpha, gamma):
    """6. y = r + gamma (1 - terminated) (min_j Q_j^-(s', a~') - alpha log pi(a~'|s'))."""
    next_q = qf_target(next_obs, next_actions).min(0).values - alpha * next_log_prob
    return rewards + gamma * (1.0 - terminations) * next_q


def update(batch, actor, qf, qf_target, optimizers, alpha, log_alpha, args, actor_step: bool, action_low, action_high):
    """The update (§3) on one replay batch: the critics' TD step, and on actor steps the actor, alpha and the
    targets. Returns the values to log."""
    actor_optimizer, q_optimizer = optimizers
    obs, actions, next_obs, rewards, terminations = batch
    with torch.no_grad():
        next_actions, next_log_prob = actor(next_obs)
        next_actions = smoothed(next_actions, args, actor.action_scale, action_low, action_high)
        target_q = critic_target(qf_target, next_obs, next_actions, next_log_prob, rewards, terminations, alpha,
                                 args.gamma)

    # 7. critic loss
    q_values = qf(obs, actions)
    qf_loss = critic_loss(q_values, target_q)
    q_optimizer.zero_grad(set_to_none=True)
    qf_loss.backward()
    q_optimizer.step()
    logs = {"losses/qf_loss": qf_loss, "losses/qf_values": q_values.mean()}

    # 8. delayed actor: L_pi = E[alpha log pi(a|s) - min_j Q_j(s, a)]; no critic parameter gradients
    if actor_step:
        qf.requires_grad_(False)
        pi_actions, log_prob = actor(obs)
        actor_loss = (alpha * log_prob - qf(obs, pi_actions).min(0).values).mean()
        loss = actor_loss
        if args.autotune:  # SAC's alpha loss: -log alpha (log pi + target entropy -|A|)
            loss = loss - log_alpha * (log_prob.detach().mean() - actions.shape[1])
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
    run = experiment.Run(args, SCRIPT, CHECKPOINT_FORMAT, checkpoint, env, status=lambda: f"alpha {float(alpha):.4f}")
    device = run.device
    action_low = torch.as_tensor(env.action_space.low, device=device)
    action_high = torch.as_tensor(env.action_space.high, device=device)

    # networks (§2), and alpha: fixed, or with --autotune a second parameter group of the actor's optimizer
    actor = Actor(env, args.hidden_dim).to(device)
    qf = TwinCritic(env, args.hidden_dim).to(device)
    qf_target = TwinCritic(env, args.hidden_dim).to(device)
    qf_target.load_state_dict(qf.state_dict())
    qf_target.requires_grad_(False)
    log_alpha = torch.tensor(math.log(args.alpha) if args.alpha > 0 else 0.0, device=device,
                             requires_grad=args.autotune)
    fused = device.type in ("cpu", "cuda")
    alpha_group = [{"params": [log_alpha], "lr": args.q_lr}] if args.autotune else []
    actor_optimizer = torch.optim.Adam([{"params": actor.parameters()}, *alpha_group], lr=args.policy_lr, fused=fused)
    q_optimizer = torch.optim.Adam(qf.parameters(), lr=args.q_lr, fused=fused)
    optimizers = (actor_optimizer, q_optimizer)
    rb = ReplayBuffer(obs_dim, act_dim, args.buffer_size, device)
    networks = {"actor": actor, "qf": qf, "qf_target": qf_target,
                "actor_optimizer": actor_optimizer, "q_optimizer": q_optimizer}
    run.restore(networks, rb, tensors={"log_alpha": log_alpha})
    alpha = log_alpha.detach().exp() if args.autotune else args.alpha
    exploration_std = args.exploration_noise * actor.action_scale

    def test_policy(obs):
        """a = tanh(mean(s)) for the test protocol."""
        with torch.no_grad():
            obs = torch.as_tensor(obs, dtype=torch.float32, device=device)
            return actor.deterministic(obs).cpu().numpy()

    obs = run.start()
    for global_step in run.steps():
        # rollout: uniform random actions first, then a ~ pi(.|s) plus TD3 exploration noise
        if global_step <= args.learning_starts:
            action = env.action_space.sample()
        else:
            action = explore(actor, obs, exploration_std, action_low, action_high)
        next_obs, reward, terminated, truncated, info = env.step(action)
        run.record(action)
        # s' is the true last observation (we reset by hand, so nothing crosses an episode boundary), and only
        # a termination (not a truncation) cuts the bootstrap
        rb.add(obs, action, next_obs, reward, terminated)
        obs = next_obs

        if global_step > args.learning_starts:
            # 2. a replay batch, and the update
            actor_step = global_step % args.policy_frequency == 0
            losses = update(rb.sample(args.batch_size), actor, qf, qf_target, optimizers, alpha, log_alpha, args,
                            actor_step, action_low, action_high)
            if actor_step and args.autotune:
                alpha = log_alpha.detach().exp()
            run.watch(losses, **{"losses/alpha": alpha})

        run.periodic_test(test_policy)
        if terminated or truncated:
            obs = run.end_episode(info)
        run.after_step(obs)

    model = {"actor": actor.state_dict(), "qf": qf.state_dict()}
    train_time_s = run.finish(obs, model, test_policy)
    return actor, train_time_s


def check_args(args: Args) -> list[tuple[bool, str]]:
    """The checks that flag_checks' ranges leave out, before anything is built: (ok, message) pairs."""
    return [
        (args.alpha > 0 or not args.autotune, "--alpha must be > 0 with --autotune"),
    ]


if __name__ == "__main__":
    experiment.run_main(main, tyro.cli(Args))
