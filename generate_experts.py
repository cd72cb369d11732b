"""Expert demonstrations for GAIL (docs/algorithm.md §1, paper section III-B).

Train `num_seeds` TD3-SAC hybrid agents on the environment reward, roll each out deterministically
(a = tanh(mean)), keep the top-k episodes across all seeds, and save them as experts/<env-id>.npz
with a .json sidecar. Each seed lives in runs/experts/<env-id>/seed_<seed>/ and resumes from its
checkpoint, so a long run survives being stopped and started again with the same command.

    python generate_experts.py --env-id LunarLanderContinuous-v3 --num-seeds 3 --total-timesteps 300000
"""

from __future__ import annotations

import csv
import math
import multiprocessing
import os
import random
import shlex
import signal
import sys
import time
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter

from evaluate import InputError, fail, make_checked_env, write_json_atomic

CHECKPOINT_FORMAT = 1
ROLLOUT_SEED_OFFSET = 200_000  # [choice] expert rollouts are seeded apart from training and from the test protocol


@dataclass
class Args:
    exp_name: str = "experts"
    """the name of this experiment"""
    env_id: str = "LunarLanderContinuous-v3"
    """the id of the environment"""
    seed: int = 1
    """the first seed; seed i of the run is seed + i"""
    num_seeds: int = 10
    """number of independently seeded agents (the paper trains 10)"""
    workers: int = 1
    """seeds trained in parallel, as separate processes"""
    torch_threads: int = 0
    """torch threads per process (0: torch's own; 1 is best with several workers)"""
    cuda: bool = True
    """use a GPU when one is present"""
    total_timesteps: int = 1_000_000
    """environment steps per seed"""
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
    rollout_episodes: int = 10
    """deterministic rollout episodes per trained seed"""
    num_expert_episodes: int = 10
    """k: the top-k rollout episodes across all seeds make the dataset [choice]"""
    checkpoint_every: int = 50_000
    """save a resumable checkpoint every this many steps (at the next episode end)"""
    output_dir: str = "experts"
    """where <env-id>.npz, <env-id>.json and <env-id>/model.pt are written"""
    overwrite: bool = False
    """replace an existing experts file"""


def make_env(env_id: str):
    env = make_checked_env(env_id)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    return env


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
        self.views = [torch.from_numpy(getattr(self, key)) for key in self.KEYS]

    def add(self, obs, action, next_obs, reward, terminated):
        i = self.pos
        self.obs[i], self.actions[i], self.next_obs[i] = obs, action, next_obs
        self.rewards[i], self.terminations[i] = reward, terminated
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int):
        idx = torch.randint(self.size, (batch_size,))
        return [view[idx].to(self.device) for view in self.views]

    def state_dict(self):
        n = self.size  # the filled part only; pos tells where writing continues
        return {"size": n, "pos": self.pos, **{key: torch.from_numpy(getattr(self, key)[:n].copy()) for key in self.KEYS}}

    def load_state_dict(self, state):
        n = state["size"]
        if n > self.capacity:
            raise InputError(f"checkpoint: its replay buffer holds {n} transitions, more than --buffer-size {self.capacity}")
        self.size, self.pos = n, state["pos"] % self.capacity
        for key in self.KEYS:
            getattr(self, key)[:n] = state[key].numpy()


# ---------------------------------------------------------------------------------------------------
# Stopping cleanly: SIGINT / SIGTERM ask the loop to save a checkpoint at the next episode end.
# ---------------------------------------------------------------------------------------------------

STOP_REQUESTED = False


class Interrupted(Exception):
    pass


def request_stop(signum, frame):
    global STOP_REQUESTED
    STOP_REQUESTED = True


def save_atomic(obj, path: str) -> None:
    """Write, then rename: a crash or a full disk mid-write leaves the previous file intact."""
    tmp_path = f"{path}.tmp"
    try:
        torch.save(obj, tmp_path)
        os.replace(tmp_path, path)
    except OSError as error:
        if os.path.exists(tmp_path):
            os.remove(tmp_path)
        raise InputError(f"{path}: cannot write the checkpoint ({error.strerror or error}); the previous one is intact") from None


def env_rng_state(env):
    return {"env": env.unwrapped.np_random.bit_generator.state, "action_space": env.action_space.np_random.bit_generator.state}


def seed_everything(seed: int):
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


# ---------------------------------------------------------------------------------------------------
# Training one seed: the TD3-SAC hybrid of docs/algorithm.md §3 with r = the environment reward.
# ---------------------------------------------------------------------------------------------------


def train_seed(args: Args, seed: int, run_dir: str, device) -> tuple[Actor, float]:
    """Returns the trained actor and the training wall time in seconds, summed over resumed segments."""
    os.makedirs(run_dir, exist_ok=True)
    seed_everything(seed)
    env = make_env(args.env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    action_low = torch.as_tensor(env.action_space.low, device=device)
    action_high = torch.as_tensor(env.action_space.high, device=device)

    actor = Actor(env, args.hidden_dim).to(device)
    qf = TwinCritic(env, args.hidden_dim).to(device)
    qf_target = TwinCritic(env, args.hidden_dim).to(device)
    qf_target.load_state_dict(qf.state_dict())
    qf_target.requires_grad_(False)
    fused = device.type in ("cpu", "cuda")
    q_optimizer = torch.optim.Adam(qf.parameters(), lr=args.q_lr, fused=fused)
    target_entropy = -float(act_dim)  # -|A|
    log_alpha = torch.tensor(math.log(args.alpha), device=device, requires_grad=args.autotune)
    # log alpha is a second parameter group of the actor's optimizer: its loss rides along in the actor's step
    actor_optimizer = torch.optim.Adam(
        [{"params": actor.parameters()}, *([{"params": [log_alpha], "lr": args.q_lr}] if args.autotune else [])],
        lr=args.policy_lr, fused=fused,
    )
    rb = ReplayBuffer(obs_dim, act_dim, args.buffer_size, device)

    global_step, episode, reseeds, earlier_time, segment_start = 0, 0, 0, 0.0, time.time()
    checkpoint_path = os.path.join(run_dir, "checkpoint.pt")
    resumed = os.path.exists(checkpoint_path)
    if resumed:
        try:
            ckpt = torch.load(checkpoint_path, map_location=device, weights_only=False)
        except Exception as error:
            raise InputError(f"{checkpoint_path}: cannot read checkpoint ({type(error).__name__}); delete it to start this seed again") from None
        if ckpt.get("format") != CHECKPOINT_FORMAT or ckpt.get("script") != "generate_experts" or ckpt["args"]["env_id"] != args.env_id:
            raise InputError(f"{checkpoint_path}: not a generate_experts checkpoint for {args.env_id} (format {CHECKPOINT_FORMAT})")
        check_same_settings(args, ckpt["args"], checkpoint_path)
        if ckpt["global_step"] > args.total_timesteps:
            raise InputError(f"{checkpoint_path}: trained for {ckpt['global_step']} steps, more than --total-timesteps {args.total_timesteps}")
        actor.load_state_dict(ckpt["actor"])
        qf.load_state_dict(ckpt["qf"])
        qf_target.load_state_dict(ckpt["qf_target"])
        actor_optimizer.load_state_dict(ckpt["actor_optimizer"])
        q_optimizer.load_state_dict(ckpt["q_optimizer"])
        with torch.no_grad():
            log_alpha.copy_(ckpt["log_alpha"])
        rb.load_state_dict(ckpt["replay_buffer"])
        global_step, episode, reseeds = ckpt["global_step"], ckpt["episode"], ckpt["reseeds"]
        earlier_time = ckpt.get("train_time_s", 0.0)
        random.setstate(ckpt["rng"]["python"])
        np.random.set_state(ckpt["rng"]["numpy"])
        torch.set_rng_state(ckpt["rng"]["torch"])
        env.reset(seed=seed)  # builds the env's generators, then they are restored
        env.unwrapped.np_random.bit_generator.state = ckpt["rng"]["env"]["env"]
        env.action_space.np_random.bit_generator.state = ckpt["rng"]["env"]["action_space"]
    else:
        env.action_space.seed(seed)

    def save_checkpoint():
        save_atomic({
            "format": CHECKPOINT_FORMAT, "script": "generate_experts", "args": asdict(args), "seed": seed,
            "actor": actor.state_dict(), "qf": qf.state_dict(), "qf_target": qf_target.state_dict(),
            "actor_optimizer": actor_optimizer.state_dict(), "q_optimizer": q_optimizer.state_dict(),
            "log_alpha": log_alpha.detach(),
            "replay_buffer": rb.state_dict(), "global_step": global_step, "episode": episode, "reseeds": reseeds,
            "train_time_s": earlier_time + time.time() - segment_start,
            "rng": {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
                    "env": env_rng_state(env)},
        }, checkpoint_path)  # fmt: skip

    def reset_env():
        """Reseed protocol: every reseed_every episodes the env restarts from seed + #reseeds."""
        nonlocal reseeds
        if episode == 0 and not resumed:
            return env.reset(seed=seed)[0]
        if episode % args.reseed_every == 0:
            reseeds += 1
            return env.reset(seed=seed + reseeds)[0]
        return env.reset()[0]

    # episodes.csv and tensorboard continue where the checkpoint left off: later rows and events are dropped
    csv_path = os.path.join(run_dir, "episodes.csv")
    rows = []
    if resumed and os.path.exists(csv_path):
        with open(csv_path, newline="") as file:
            rows = list(csv.reader(file))[1 : episode + 1]
    with open(csv_path, "w", newline="") as file:
        csv.writer(file).writerows([["episode", "global_step", "return", "length"], *rows])
    csv_file = open(csv_path, "a", newline="")
    episode_log = csv.writer(csv_file)
    writer = SummaryWriter(run_dir, purge_step=global_step + 1 if resumed else None)
    if not resumed:
        writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in asdict(args).items()))

    # hot-loop constants, read once
    gamma, tau, batch_size = args.gamma, args.tau, args.batch_size
    policy_frequency, learning_starts, total_timesteps = args.policy_frequency, args.learning_starts, args.total_timesteps
    exploration_std = args.exploration_noise * actor.action_scale
    target_std, noise_clip = args.target_noise, args.noise_clip
    action_scale, autotune = actor.action_scale, args.autotune
    alpha = log_alpha.detach().exp()
    q_params, q_target_params = list(qf.parameters()), list(qf_target.parameters())

    obs = reset_env()
    last_return, last_checkpoint_step = float("nan"), global_step
    actor_loss = torch.zeros(())
    last_print = interval_time = time.time()
    print_step = interval_step = global_step
    while global_step < total_timesteps:
        # rollout: uniform random actions first, then a ~ pi(.|s) plus TD3 exploration noise
        if global_step < learning_starts:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                action = actor(torch.as_tensor(obs, dtype=torch.float32, device=device))[0]
                action = (action + torch.randn_like(action) * exploration_std).clamp(action_low, action_high).cpu().numpy()
        next_obs, reward, terminated, truncated, info = env.step(action)
        global_step += 1
        # s' is the true last observation: we reset by hand, so nothing crosses an episode boundary,
        # and only termination (not truncation) cuts the bootstrap
        rb.add(obs, action, next_obs, reward, terminated)
        obs = next_obs

        if global_step > learning_starts:
            # target: y = r + gamma (1 - terminated) (min_j Q_j^-(s', a~') - alpha log pi(a'|s'))
            b_obs, b_actions, b_next_obs, b_rewards, b_terminations = rb.sample(batch_size)
            with torch.no_grad():
                next_actions, next_log_prob = actor(b_next_obs)
                smoothing = (torch.randn_like(next_actions) * target_std).clamp(-noise_clip, noise_clip) * action_scale
                next_actions = (next_actions + smoothing).clamp(action_low, action_high)
                next_q = qf_target(b_next_obs, next_actions).min(0).values - alpha * next_log_prob
                target_q = b_rewards + gamma * (1.0 - b_terminations) * next_q
            # critic loss: sum_j MSE(Q_j(s, a), y)
            q_values = qf(b_obs, b_actions)
            qf_loss = (q_values - target_q).pow(2).mean(1).sum()
            q_optimizer.zero_grad(set_to_none=True)
            qf_loss.backward()
            q_optimizer.step()

            if global_step % policy_frequency == 0:
                # delayed actor: L_pi = E[alpha log pi(a|s) - min_j Q_j(s, a)]; no critic parameter gradients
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

            if global_step % 100 == 0:
                sps = int((global_step - interval_step) / (time.time() - interval_time))  # over the last 100 steps
                interval_step, interval_time = global_step, time.time()
                writer.add_scalar("losses/qf_loss", qf_loss.item(), global_step)
                writer.add_scalar("losses/qf_values", q_values.mean().item(), global_step)
                writer.add_scalar("losses/actor_loss", actor_loss.item(), global_step)
                writer.add_scalar("losses/alpha", alpha.item(), global_step)
                writer.add_scalar("charts/SPS", sps, global_step)

        if terminated or truncated:
            last_return = float(info["episode"]["r"])
            episode += 1
            writer.add_scalar("charts/episodic_return", last_return, global_step)
            writer.add_scalar("charts/episodic_length", int(info["episode"]["l"]), global_step)
            episode_log.writerow([episode, global_step, last_return, int(info["episode"]["l"])])
            csv_file.flush()
            if STOP_REQUESTED or global_step - last_checkpoint_step >= args.checkpoint_every:
                writer.flush()
                save_checkpoint()
                last_checkpoint_step = global_step
                if STOP_REQUESTED:
                    csv_file.close()
                    writer.close()
                    raise Interrupted(f"seed {seed}: stopped at step {global_step}; checkpoint saved to {checkpoint_path}")
            obs = reset_env()

        if time.time() - last_print >= 10:
            sps = (global_step - print_step) / (time.time() - last_print)
            last_print, print_step = time.time(), global_step
            print(f"[{args.env_id} seed {seed}] step {global_step}/{total_timesteps} | {sps:.0f} steps/s | "
                  f"{episode} episodes | last return {last_return:.1f}", flush=True)  # fmt: skip

    # the final state, so that a larger --total-timesteps continues this seed later
    if global_step != last_checkpoint_step or not resumed:
        save_checkpoint()
    csv_file.close()
    writer.close()
    env.close()
    return actor, earlier_time + time.time() - segment_start


# ---------------------------------------------------------------------------------------------------
# Deterministic rollouts and top-k selection.
# ---------------------------------------------------------------------------------------------------


@torch.no_grad()
def rollout(actor: Actor, env_id: str, seed: int, episodes: int, device) -> dict[str, np.ndarray]:
    """`episodes` episodes of a = tanh(mean(s)), the i-th reset with seed + ROLLOUT_SEED_OFFSET + i."""
    env = make_env(env_id)
    columns = {key: [] for key in ("observations", "actions", "next_observations", "terminations")}
    returns, lengths = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + ROLLOUT_SEED_OFFSET + i)
        done, episode_return, length = False, 0.0, 0
        while not done:
            action = actor.deterministic(torch.as_tensor(obs, dtype=torch.float32, device=device)).cpu().numpy()
            next_obs, reward, terminated, truncated, _ = env.step(action)
            for key, value in zip(columns, (obs, action, next_obs, terminated)):
                columns[key].append(value)
            episode_return, length, obs = episode_return + float(reward), length + 1, next_obs
            done = terminated or truncated
        returns.append(episode_return)
        lengths.append(length)
    env.close()
    data = {key: np.asarray(value, dtype=np.float32) for key, value in columns.items()}
    data["terminations"] = data["terminations"].astype(bool)
    data["episode_returns"] = np.asarray(returns, dtype=np.float64)
    data["episode_lengths"] = np.asarray(lengths, dtype=np.int64)
    data["episode_starts"] = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return data


def select_top_episodes(rollouts: dict[int, dict[str, np.ndarray]], k: int):
    """The k highest-return episodes across all seeds (ties: lower seed, then earlier episode)."""
    candidates = [(-float(r), seed, i) for seed, data in rollouts.items() for i, r in enumerate(data["episode_returns"])]
    chosen = sorted(candidates)[:k]
    columns = {key: [] for key in ("observations", "actions", "next_observations", "terminations")}
    returns, lengths, sources = [], [], []
    for _, seed, i in chosen:
        data = rollouts[seed]
        start, length = int(data["episode_starts"][i]), int(data["episode_lengths"][i])
        for key in columns:
            columns[key].append(data[key][start : start + length])
        returns.append(float(data["episode_returns"][i]))
        lengths.append(length)
        sources.append({"seed": seed, "episode": i, "return": returns[-1], "length": length})
    dataset = {key: np.concatenate(value) for key, value in columns.items()}
    dataset["episode_returns"] = np.asarray(returns, dtype=np.float64)
    dataset["episode_lengths"] = np.asarray(lengths, dtype=np.int64)
    dataset["episode_starts"] = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return dataset, sources


# the settings that shape a trained seed; the others (workers, threads, budget, rollouts, k, paths) may change
RUN_ONLY_KEYS = ("exp_name", "seed", "num_seeds", "workers", "torch_threads", "cuda", "total_timesteps",
                 "rollout_episodes", "num_expert_episodes", "checkpoint_every", "output_dir", "overwrite")  # fmt: skip


def check_same_settings(args: Args, stored: dict, path: str) -> None:
    """Refuse to reuse a seed trained with other learning settings: the json would misstate its provenance."""
    changed = [key for key, value in asdict(args).items() if key not in RUN_ONLY_KEYS and key in stored and stored[key] != value]
    if changed:
        settings = ", ".join(f"--{key.replace('_', '-')} {stored[key]}" for key in changed)
        raise InputError(f"{path}: this seed was trained with {settings}; rerun with that, or give another --exp-name")


def seed_dir(args: Args, seed: int) -> str:
    return os.path.join("runs", args.exp_name, args.env_id, f"seed_{seed}")


def run_seeds(args: Args, seeds: list[int]) -> None:
    """Train, then roll out, each seed in turn. A seed already rolled out at this budget is skipped."""
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    if args.torch_threads > 0:
        torch.set_num_threads(args.torch_threads)
    torch.use_deterministic_algorithms(True)
    torch.set_flush_denormal(True)  # denormal floats cost ~100x on x86 CPUs; tiny gradients and Adam moments underflow into them
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")
    for seed in seeds:
        run_dir = seed_dir(args, seed)
        rollouts_path = os.path.join(run_dir, "rollouts.npz")
        if os.path.exists(rollouts_path):
            done = load_rollouts(rollouts_path)
            if int(done["total_timesteps"]) == args.total_timesteps and len(done["episode_returns"]) == args.rollout_episodes:
                model_path = os.path.join(run_dir, "model.pt")
                check_same_settings(args, load_model(model_path)["args"], model_path)
                print(f"[{args.env_id} seed {seed}] already trained and rolled out: skipped", flush=True)
                continue
        actor, train_time = train_seed(args, seed, run_dir, device)
        start = time.time() - train_time
        data = rollout(actor, args.env_id, seed, args.rollout_episodes, device)
        torch.save({"actor": actor.state_dict(), "args": {**asdict(args), "seed": seed}}, os.path.join(run_dir, "model.pt"))
        tmp_path = os.path.join(run_dir, "rollouts.tmp.npz")
        np.savez(tmp_path, **data, total_timesteps=args.total_timesteps, wall_time_s=time.time() - start)
        os.replace(tmp_path, rollouts_path)
        returns = data["episode_returns"]
        print(f"[{args.env_id} seed {seed}] deterministic rollouts: {returns.mean():.1f} +- {returns.std():.1f}", flush=True)


def load_rollouts(path: str) -> dict[str, np.ndarray]:
    """A seed's rollouts.npz, or an InputError that says how to redo it."""
    try:
        with np.load(path, allow_pickle=False) as data:
            rollouts = {key: data[key] for key in data.files}
        int(rollouts["total_timesteps"]), float(rollouts["wall_time_s"]), len(rollouts["episode_returns"])
        return rollouts
    except Exception as error:
        raise InputError(f"{path}: unreadable rollouts ({type(error).__name__}); delete it to roll the seed out again") from None


def load_model(path: str) -> dict:
    """A seed's model.pt (its actor and the args it was trained with)."""
    try:
        model = torch.load(path, map_location="cpu", weights_only=True)
        model["actor"], model["args"]["env_id"]
        return model
    except Exception as error:
        raise InputError(f"{path}: unreadable or missing seed model ({type(error).__name__}); delete the seed's rollouts.npz to roll it out again") from None


def worker_main(args: Args, seeds: list[int]) -> None:
    try:
        run_seeds(args, seeds)
    except Interrupted as stop:
        print(stop, flush=True)
        sys.exit(130)
    except InputError as error:
        fail(str(error))


def check_args(args: Args) -> None:
    checks = [
        (args.num_seeds >= 1, "--num-seeds must be >= 1"),
        (args.seed >= 0, "--seed must be >= 0"),
        (args.hidden_dim >= 1, "--hidden-dim must be >= 1"),
        (all(0 < lr < math.inf for lr in (args.policy_lr, args.q_lr)), "--policy-lr and --q-lr must be finite and > 0"),
        (all(0 <= x < math.inf for x in (args.exploration_noise, args.target_noise, args.noise_clip)),
         "--exploration-noise, --target-noise and --noise-clip must be finite and >= 0"),
        (args.workers >= 1, "--workers must be >= 1"),
        (args.total_timesteps >= 1, "--total-timesteps must be >= 1"),
        (args.batch_size >= 1, "--batch-size must be >= 1"),
        (args.buffer_size >= 1, "--buffer-size must be >= 1"),
        (args.learning_starts >= 0, "--learning-starts must be >= 0"),
        (args.policy_frequency >= 1, "--policy-frequency must be >= 1"),
        (args.reseed_every >= 1, "--reseed-every must be >= 1"),
        (args.rollout_episodes >= 1, "--rollout-episodes must be >= 1"),
        (1 <= args.num_expert_episodes <= args.num_seeds * args.rollout_episodes,
         "--num-expert-episodes must be between 1 and num_seeds * rollout_episodes"),
        (0 < args.alpha < math.inf, "--alpha must be finite and > 0"),
        (0 < args.tau <= 1, "--tau must be in (0, 1]"),
        (0 <= args.gamma <= 1, "--gamma must be in [0, 1]"),
        (args.checkpoint_every >= 1, "--checkpoint-every must be >= 1"),
    ]  # fmt: skip
    for ok, message in checks:
        if not ok:
            raise InputError(message)


def main(args: Args) -> None:
    check_args(args)
    make_checked_env(args.env_id).close()
    npz_path = os.path.join(args.output_dir, f"{args.env_id}.npz")
    json_path = os.path.join(args.output_dir, f"{args.env_id}.json")
    for path in (npz_path, json_path):
        if os.path.exists(path) and not args.overwrite:
            raise InputError(f"{path}: experts file exists; pass --overwrite to replace it")

    seeds = [args.seed + i for i in range(args.num_seeds)]
    started = time.time()
    if args.workers == 1:
        run_seeds(args, seeds)
    else:
        # one process per worker, each taking every workers-th seed; a signal is passed on to them
        context = multiprocessing.get_context("spawn")
        processes = [context.Process(target=worker_main, args=(args, seeds[w :: args.workers])) for w in range(args.workers)]
        for process in processes:
            process.start()
        forward = lambda signum, frame: [p.terminate() for p in processes if p.is_alive()]  # noqa: E731
        signal.signal(signal.SIGINT, forward)
        signal.signal(signal.SIGTERM, forward)
        for process in processes:
            process.join()
        codes = [p.exitcode for p in processes]
        if any(code == 2 for code in codes):
            sys.exit(2)
        if any(code != 0 for code in codes):
            raise Interrupted(f"a worker stopped (exit codes {codes}); rerun the same command to resume")

    rollouts, per_seed = {}, []
    for seed in seeds:
        rollouts[seed] = load_rollouts(os.path.join(seed_dir(args, seed), "rollouts.npz"))
        per_seed.append({
            "seed": seed, "total_timesteps": int(rollouts[seed]["total_timesteps"]),
            "wall_time_s": float(rollouts[seed]["wall_time_s"]),
            "rollout_returns": rollouts[seed]["episode_returns"].tolist(),
        })  # fmt: skip
    dataset, sources = select_top_episodes(rollouts, args.num_expert_episodes)
    selected_returns = dataset["episode_returns"]

    # the best seed's actor ships next to the data, so that evaluate.py can re-check the expert
    best_seed = max(seeds, key=lambda s: rollouts[s]["episode_returns"].mean())
    os.makedirs(os.path.join(args.output_dir, args.env_id), exist_ok=True)
    best = load_model(os.path.join(seed_dir(args, best_seed), "model.pt"))
    torch.save(best, os.path.join(args.output_dir, args.env_id, "model.pt"))

    tmp_path = os.path.join(args.output_dir, f"{args.env_id}.tmp.npz")
    np.savez_compressed(tmp_path, **dataset)
    os.replace(tmp_path, npz_path)
    import mujoco

    write_json_atomic(json_path, {
        "env_id": args.env_id,
        "versions": {"gymnasium": gym.__version__, "mujoco": mujoco.__version__, "torch": torch.__version__},
        "seeds": seeds,
        "total_timesteps_per_seed": args.total_timesteps,
        "total_timesteps": int(sum(s["total_timesteps"] for s in per_seed)),
        "per_seed": per_seed,
        "best_seed": best_seed,
        "rollout_episodes": args.rollout_episodes,
        "num_expert_episodes": args.num_expert_episodes,
        "selected": sources,
        "selected_returns": selected_returns.tolist(),
        "expert_mean_return": float(selected_returns.mean()),
        "expert_return_sd": float(selected_returns.std(ddof=0)),
        "num_transitions": int(dataset["observations"].shape[0]),
        "command": shlex.join([sys.executable.split("/")[-1], *sys.argv]),
        "wall_time_s": time.time() - started,
        "args": asdict(args),
    })  # fmt: skip
    print(f"{npz_path}: {len(selected_returns)} episodes, {dataset['observations'].shape[0]} transitions, "
          f"R_e = {selected_returns.mean():.1f} +- {selected_returns.std():.1f} (best seed {best_seed})")  # fmt: skip


if __name__ == "__main__":
    args = tyro.cli(Args)
    try:
        main(args)
    except InputError as error:
        fail(str(error))
    except Interrupted as stop:
        print(f"{stop}. Rerun the same command to resume.", file=sys.stderr)
        sys.exit(130)
