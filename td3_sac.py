"""The TD3-SAC hybrid on the environment's reward (docs/algorithm.md §1-§3): the RL learner of the ladder.

Twin critics with TD3's clipped double-Q target, target policy smoothing and delayed actor updates,
and SAC's squashed-Gaussian actor with its entropy term, alpha auto-tuned as in SAC [choice].
`generate_experts.py` trains it per seed to make the expert data; `diff td3_sac.py td3_sac_gail_fixed.py`
shows what GAIL adds.

    python td3_sac.py --env-id Hopper-v5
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
    run_dir: Optional[str] = None
    """the run folder (default: runs/<run_name>)"""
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
    """the batch size B of sample from the replay memory"""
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
    alpha: float = 0.2
    """the entropy coefficient (the initial value when autotuned)"""
    autotune: bool = True
    """auto-tune alpha to a target entropy of -|A|, as in SAC [choice]"""
    hidden_dim: int = 256
    """width of the two hidden layers of the actor and the critics"""
    reseed_every: int = 10
    """reset the environment with a new seed every this many episodes (paper section III-A)"""
    # reliability
    checkpoint_every: int = 50_000
    """save a resumable checkpoint every this many steps (at the next episode end), and on SIGINT/SIGTERM"""
    resume: Optional[str] = None
    """continue the run in this folder (runs/<run_name>) with the settings it was started with"""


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


class ReplayBuffer:
    """(s, a, s', r, terminated) in preallocated numpy arrays; sampled through torch views of them."""

    KEYS = ("obs", "actions", "next_obs", "rewards", "terminations")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, device):
        self.capacity, self.size, self.pos, self.device = capacity, 0, 0, device
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, act_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.terminations = np.zeros(capacity, dtype=np.float32)
        self.views = {key: torch.from_numpy(getattr(self, key)) for key in self.KEYS}

    def add(self, obs, action, next_obs, reward, terminated):
        i = self.pos
        self.obs[i], self.actions[i], self.next_obs[i], self.terminations[i] = obs, action, next_obs, terminated
        self.rewards[i] = reward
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


@torch.no_grad()
def explore(actor, obs, exploration_std, action_low, action_high):
    """The rollout's action: a ~ pi(.|s) plus TD3's exploration noise N(0, sigma_explore scale), clipped to the bounds."""
    action = actor(torch.as_tensor(obs, dtype=torch.float32, device=action_low.device))[0]
    return (action + torch.randn_like(action) * exploration_std).clamp(action_low, action_high).cpu().numpy()


def main(args: Args):
    """Train; returns the actor and the training wall time in seconds, summed over resumed segments."""
    args, checkpoint = experiment.load_checkpoint(args, SCRIPT, CHECKPOINT_FORMAT, RESUME_OVERRIDES) if args.resume else (args, None)
    check_args(args)
    video_folder = experiment.check_video(args.env_id, args.capture_video)  # before the env: MuJoCo picks its GL backend once
    env = make_env(args.env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    run_dir, run_name, writer = experiment.open_run(args, checkpoint)
    video_folder = video_folder and os.path.join(run_dir, "videos")
    checkpoint_path = os.path.join(run_dir, "checkpoint.pt")
    device = experiment.seed_and_pick_device(args.seed, args.torch_threads, args.cuda)
    env.action_space.seed(args.seed)
    action_low = torch.as_tensor(env.action_space.low, device=device)
    action_high = torch.as_tensor(env.action_space.high, device=device)

    # networks (§2), and log alpha, a second parameter group of the actor's optimizer when autotuned
    actor = Actor(env, args.hidden_dim).to(device)
    qf = TwinCritic(env, args.hidden_dim).to(device)
    qf_target = TwinCritic(env, args.hidden_dim).to(device)
    qf_target.load_state_dict(qf.state_dict())
    qf_target.requires_grad_(False)
    target_entropy = -float(act_dim)  # -|A|
    log_alpha = torch.tensor(math.log(args.alpha), device=device, requires_grad=args.autotune)
    fused = device.type in ("cpu", "cuda")
    q_optimizer = torch.optim.Adam(qf.parameters(), lr=args.q_lr, fused=fused)
    actor_optimizer = torch.optim.Adam([{"params": actor.parameters()}, *([{"params": [log_alpha], "lr": args.q_lr}] if args.autotune else [])],
                                       lr=args.policy_lr, fused=fused)  # fmt: skip
    try:
        rb = ReplayBuffer(obs_dim, act_dim, args.buffer_size, device)
    except MemoryError:
        raise InputError(f"--buffer-size {args.buffer_size}: the replay buffer does not fit in memory") from None

    # hot-loop constants, read once
    gamma, tau, batch_size, autotune = args.gamma, args.tau, args.batch_size, args.autotune
    policy_frequency, learning_starts = args.policy_frequency, args.learning_starts
    exploration_std = args.exploration_noise * actor.action_scale
    target_std, noise_clip, action_scale = args.target_noise, args.noise_clip, actor.action_scale
    q_params, q_target_params = list(qf.parameters()), list(qf_target.parameters())
    eval_every = args.eval_every

    networks = {"actor": actor, "qf": qf, "qf_target": qf_target, "actor_optimizer": actor_optimizer, "q_optimizer": q_optimizer}
    state = {"global_step": 0, "episode": 0, "reseeds": 0, "training_returns": [], "train_time_s": 0.0}
    if checkpoint is not None:
        for key, module in networks.items():
            module.load_state_dict(checkpoint[key])
        with torch.no_grad():
            log_alpha.copy_(checkpoint["log_alpha"])
        rb.load_state_dict(checkpoint["replay_buffer"])
        state = {key: checkpoint[key] for key in state}
        experiment.restore_rng_state(checkpoint["rng"], env, args.seed)
    global_step, training_returns, segment_start = state["global_step"], state["training_returns"], time.time()
    alpha = log_alpha.detach().exp()
    logs = RunLogs(run_dir, ["episode", "global_step", "return", "length"], checkpoint, with_evals=eval_every > 0)
    guard = NaNGuard(device, checkpoint_path)
    tape = experiment.EpisodeTape(checkpoint and checkpoint.get("episode_tape"))
    actor_loss = torch.zeros((), device=device)

    def test_policy(obs):
        """a = tanh(mean(s)) for the test protocol."""
        with torch.no_grad():
            return actor.deterministic(torch.as_tensor(obs, dtype=torch.float32, device=device)).cpu().numpy()

    def save_checkpoint():
        guard.check(global_step, **{f"{key} weights": torch.cat([p.reshape(-1) for p in networks[key].parameters()]) for key in ("actor", "qf")})
        logs.flush()
        writer.flush()
        save_torch({"format": CHECKPOINT_FORMAT, "script": SCRIPT, "args": asdict(args), **{key: m.state_dict() for key, m in networks.items()},
                    "log_alpha": log_alpha.detach(), "replay_buffer": rb.state_dict(), **state, "global_step": global_step,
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
    console = Progress(args.total_timesteps if args.total_episodes == 0 else 0, global_step, f"[{args.env_id} seed {args.seed}] ")
    log_step, log_time = global_step, time.time()
    obs = tape.replay(env, checkpoint["obs"]) if tape.start is not None else reset_env()  # a mid-episode checkpoint goes on
    while not done_training():
        # rollout: uniform random actions first, then a ~ pi(.|s) plus TD3 exploration noise
        action = env.action_space.sample() if global_step < learning_starts else explore(actor, obs, exploration_std, action_low, action_high)
        next_obs, reward, terminated, truncated, info = env.step(action)
        tape.record(action)
        global_step += 1
        # s' is the true last observation (we reset by hand, so nothing crosses an episode boundary), and only
        # a termination (not a truncation) cuts the bootstrap
        rb.add(obs, action, next_obs, reward, terminated)
        obs = next_obs

        if global_step > learning_starts:
            # 2. a replay batch, and the actor's sample at s'
            b_obs, b_actions, b_next_obs, b_rewards, b_terminations = rb.sample(batch_size)
            with torch.no_grad():
                next_actions, next_log_prob = actor(b_next_obs)
                # 6. y = r + gamma (1 - terminated) (min_j Q_j^-(s', a~') - alpha log pi(a'|s')), a~' TD3-smoothed
                smoothing = (torch.randn_like(next_actions) * target_std).clamp(-noise_clip, noise_clip) * action_scale
                next_actions = (next_actions + smoothing).clamp(action_low, action_high)
                next_q = qf_target(b_next_obs, next_actions).min(0).values - alpha * next_log_prob
                target_q = b_rewards + gamma * (1.0 - b_terminations) * next_q

            # 7. critic loss: sum_j MSE(Q_j(s, a), y)
            q_values = qf(b_obs, b_actions)
            qf_loss = (q_values - target_q).pow(2).mean(1).sum()
            q_optimizer.zero_grad(set_to_none=True)
            qf_loss.backward()
            q_optimizer.step()

            # 8. delayed actor: L_pi = E[alpha log pi(a|s) - min_j Q_j(s, a)]; no critic parameter gradients
            if global_step % policy_frequency == 0:
                qf.requires_grad_(False)
                pi_actions, log_prob = actor(b_obs)
                actor_loss = (alpha * log_prob - qf(b_obs, pi_actions).min(0).values).mean()
                loss = actor_loss
                if autotune:  # SAC's alpha loss: -log alpha (log pi + target entropy)
                    loss = loss - log_alpha * (log_prob.detach().mean() + target_entropy)
                actor_optimizer.zero_grad(set_to_none=True)
                loss.backward()
                actor_optimizer.step()
                qf.requires_grad_(True)
                alpha = log_alpha.detach().exp()
                soft_update(q_target_params, q_params, tau)  # theta^- <- tau theta + (1 - tau) theta^-
            guard.watch(global_step, **{"losses/qf_loss": qf_loss, "losses/actor_loss": actor_loss})

            if global_step % 100 == 0:
                guard.check()
                sps, log_step, log_time = int((global_step - log_step) / (time.time() - log_time)), global_step, time.time()
                log_update(writer, global_step, sps, qf_loss, q_values, actor_loss, alpha)

        if eval_every and global_step % eval_every == 0:  # periodic test; the training RNG is not touched
            log_test(writer, logs, global_step, evaluate.run_test_episodes(test_policy, args.env_id, args.seed, args.eval_every_episodes,
                                                                 video_folder=video_folder, video_prefix=f"step{global_step}", stream=args.test_stream))

        if terminated or truncated:
            tape.end()
            state["episode"] += 1
            episode_return, episode_length = log_episode(writer, info, global_step, training_returns)
            logs.episode([state["episode"], global_step, episode_return, episode_length])
            if global_step - last_checkpoint_step >= args.checkpoint_every:
                save_checkpoint()
                last_checkpoint_step = global_step
            obs = reset_env()
        if experiment.stop_requested():  # at once: the episode in flight is on the tape, so any step resumes exactly
            save_checkpoint()
            raise experiment.stopped(global_step, run_dir)

        if console.due():
            last = f"{training_returns[-1]:.1f}" if training_returns else "-"
            console(global_step, f"{state['episode']} episodes | last return {last} | alpha {alpha.item():.4f}")

    if global_step != last_checkpoint_step or checkpoint is None:
        save_checkpoint()  # the final state: a larger --total-timesteps continues it, a stop during evaluation resumes to it
    if experiment.stop_requested():  # asked for as the budget ran out: never dropped
        raise experiment.stopped(global_step, run_dir)
    experiment.catch_stop_signals(False)
    console.close()
    logs.close()
    env.close()
    save_torch({"actor": actor.state_dict(), "qf": qf.state_dict(), "args": asdict(args)}, os.path.join(run_dir, "model.pt"), "the model")

    # evaluation: the shared test protocol of evaluate.py, on the environment's return
    if args.eval_episodes > 0:
        returns = evaluate.run_test_episodes(test_policy, args.env_id, args.seed, args.eval_episodes, stream=args.test_stream, video_folder=video_folder, video_prefix="final")
        report = {"env_id": args.env_id, "seed": args.seed, "run_name": run_name, "mean_return": float(np.mean(returns)),
                  "reward_sd": evaluate.reward_sd(returns), "episodes": len(returns), "returns": [float(r) for r in returns],
                  "convergence_episode": evaluate.convergence_episode(training_returns)}  # fmt: skip
        write_json_atomic(os.path.join(run_dir, "eval.json"), report)
        writer.add_scalar("final/mean_return", report["mean_return"], global_step)  # the final test: keys of its own
        print(f"test: mean return {report['mean_return']:.1f} | reward SD {report['reward_sd']:.1f} | {len(returns)} episodes", flush=True)
    writer.close()
    print(f"run folder: {run_dir}", flush=True)
    return actor, state["train_time_s"] + time.time() - segment_start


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


def log_update(writer, step, sps, qf_loss, q_values, actor_loss, alpha) -> None:
    writer.add_scalar("charts/SPS", sps, step)
    writer.add_scalar("losses/qf_loss", qf_loss.item(), step)
    writer.add_scalar("losses/qf_values", q_values.mean().item(), step)
    writer.add_scalar("losses/actor_loss", actor_loss.item(), step)
    writer.add_scalar("losses/alpha", alpha.item(), step)


def log_test(writer, logs, step, returns) -> None:
    """A periodic test into evals.csv (no expert here: P_E and the normalised return are empty), the scalars and the console."""
    mean_return, sd = float(np.mean(returns)), evaluate.reward_sd(returns)
    logs.test([step, mean_return, sd, "", "", ""])
    writer.add_scalar("eval/mean_return", mean_return, step)
    writer.add_scalar("eval/reward_sd", sd, step)
    print(f"test at step {step}: mean return {mean_return:.1f} | reward SD {sd:.1f} | {len(returns)} episodes", flush=True)


RESUME_OVERRIDES = ("total_timesteps", "total_episodes", "eval_episodes", "eval_every", "eval_every_episodes", "checkpoint_every",
                    "torch_threads", "cuda", "track", "wandb_project_name", "wandb_entity", "capture_video")  # fmt: skip


def check_args(args: Args) -> None:
    """One-line errors for invalid settings, before anything is built."""
    experiment.check([
        (0 < args.alpha < math.inf, "--alpha must be finite and > 0"),
        (args.seed >= 0, "--seed must be >= 0"),
        (all(0 < lr < math.inf for lr in (args.policy_lr, args.q_lr)), "--policy-lr and --q-lr must be finite and > 0"),
        (args.hidden_dim >= 1, "--hidden-dim must be >= 1"),
        (all(0 <= x < math.inf for x in (args.exploration_noise, args.target_noise, args.noise_clip)),
         "--exploration-noise, --target-noise and --noise-clip must be finite and >= 0"),
        (args.total_timesteps >= 1, "--total-timesteps must be >= 1"),
        (args.total_episodes >= 0, "--total-episodes must be >= 0"),
        (args.batch_size >= 1, "--batch-size must be >= 1"),
        (args.buffer_size >= 1, "--buffer-size must be >= 1"),
        (args.learning_starts >= 0, "--learning-starts must be >= 0"),
        (args.policy_frequency >= 1, "--policy-frequency must be >= 1"),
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
