"""Expert demonstrations for GAIL (docs/algorithm.md §1, paper section III-B): the driver of td3_sac.py.

Train `num_seeds` TD3-SAC hybrid agents on the environment reward, roll each out deterministically
(a = tanh(mean)), keep the top-k episodes across all seeds, and save them as experts/<env-id>.npz
with a .json sidecar. Each seed lives in runs/experts/<env-id>/seed_<seed>/ and resumes from its
checkpoint, so a long run survives being stopped and started again with the same command.

    python generate_experts.py --env-id LunarLanderContinuous-v3 --num-seeds 3 --total-timesteps 300000
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import shlex
import signal
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Annotated, Optional

import gymnasium as gym
import numpy as np
import torch
import tyro

import evaluate
import td3_sac
from common.envs import derived_seeds, make_checked_env
from common.expert_data import import_minari, load_experts, minari_root, save_experts, save_minari
from common import experiment
from common.experiment import Interrupted
from common.files import InputError, fail, read_json_object, save_npz, save_torch

CHECKPOINT_FORMAT = td3_sac.CHECKPOINT_FORMAT


def expert_learner() -> td3_sac.Args:
    """td3_sac.py's settings for the expert seeds: SAC's alpha tuning [choice], no periodic tests (the rollouts
    are the seeds' test)."""
    return td3_sac.Args(exp_name="experts", env_id="LunarLanderContinuous-v3", alpha=0.2, autotune=True,
                        eval_episodes=0, eval_every=0)


@dataclass
class Args:
    learner: Annotated[td3_sac.Args, tyro.conf.OmitArgPrefixes] = field(default_factory=expert_learner)
    """td3_sac.py's flags, for every seed: --seed is the first (seed i is seed + i), --exp-name names runs/<exp-name>/"""
    num_seeds: int = 10
    """number of independently seeded agents (the paper trains 10)"""
    workers: int = 1
    """seeds trained in parallel, as separate processes"""
    rollout_episodes: int = 10
    """deterministic rollout episodes per trained seed"""
    num_expert_episodes: int = 10
    """k: the top-k rollout episodes across all seeds make the dataset [choice]"""
    target_return: Optional[float] = None
    """stop a seed's training at the first check whose deterministic rollouts average at least this (a medium expert)"""
    check_every: int = 10_000
    """with --target-return: roll the seed out after every this many steps"""
    output_dir: str = "experts"
    """where <name>.npz, <name>.json and <name>/model.pt are written"""
    name: Optional[str] = None
    """the experts' file name (default: the env id; e.g. Hopper-v5-medium)"""
    overwrite: bool = False
    """replace an existing experts file (and Minari dataset)"""
    minari_dataset_id: Optional[str] = None
    """also write the dataset as this local Minari dataset (e.g. hopper/td3-sac-expert-v0), with the json's provenance"""


def settings(args: Args) -> dict:
    """The command's settings as one flat record, as the json and each seed's model.pt store them."""
    return {**asdict(args.learner), **{f.name: getattr(args, f.name) for f in fields(args) if f.name != "learner"}}


# ---------------------------------------------------------------------------------------------------
# Training one seed: td3_sac.py on the environment reward, in runs/<exp-name>/<env-id>/seed_<seed>/.
# ---------------------------------------------------------------------------------------------------


def train_seed(args: Args, seed: int, run_dir: str, budget: int):
    """td3_sac.main for one seed up to `budget` steps, continuing its checkpoint if there is one. Returns the
    trained actor and the training wall time in seconds, summed over resumed segments."""
    checkpoint_path = os.path.join(run_dir, "checkpoint.pt")
    rl_args = replace(args.learner, seed=seed, run_dir=run_dir, total_timesteps=budget)
    if os.path.exists(checkpoint_path):
        try:
            stored = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
            stored_args, stored_step = stored["args"], stored["global_step"]
        except Exception as error:
            raise InputError(f"{checkpoint_path}: cannot read checkpoint ({type(error).__name__}); delete it to start this seed again") from None
        if stored.get("format") != CHECKPOINT_FORMAT or stored.get("script") != td3_sac.SCRIPT or stored_args.get("env_id") != args.learner.env_id:
            raise InputError(f"{checkpoint_path}: not a td3_sac.py checkpoint for {args.learner.env_id} (format {CHECKPOINT_FORMAT}); delete it to start this seed again")
        check_same_settings(args, stored_args, checkpoint_path)
        if stored_step > budget:
            raise InputError(f"{checkpoint_path}: trained for {stored_step} steps, more than --total-timesteps {budget}")
        rl_args.resume = run_dir
    os.makedirs(run_dir, exist_ok=True)
    try:
        return td3_sac.main(rl_args)
    except Interrupted:
        raise Interrupted(f"seed {seed}: stopped; checkpoint saved to {checkpoint_path}") from None


# ---------------------------------------------------------------------------------------------------
# Deterministic rollouts and top-k selection.
# ---------------------------------------------------------------------------------------------------


@torch.no_grad()
def rollout(actor, env_id: str, seed: int, episodes: int) -> dict[str, np.ndarray]:
    """`episodes` episodes of a = tanh(mean(s)), reset with the seeds of the seed's rollout stream [choice]:
    apart from training and from the test protocol."""
    env, device = td3_sac.make_env(env_id), next(actor.parameters()).device
    columns = {key: [] for key in ("observations", "actions", "next_observations", "terminations", "rewards")}
    returns, lengths = [], []
    for episode_seed in derived_seeds(seed, "rollout", episodes):
        if returns:
            print(f"[{env_id} seed {seed}] rollout {len(returns)}/{episodes}: return {returns[-1]:.1f}", flush=True)
        obs, _ = env.reset(seed=episode_seed)
        done, episode_return, length = False, 0.0, 0
        while not done:
            action = actor.deterministic(torch.as_tensor(obs, dtype=torch.float32, device=device)).cpu().numpy()
            next_obs, reward, terminated, truncated, _ = env.step(action)
            for key, value in zip(columns, (obs, action, next_obs, terminated, reward)):
                columns[key].append(value)
            episode_return, length, obs = episode_return + float(reward), length + 1, next_obs
            done = terminated or truncated
        returns.append(episode_return)
        lengths.append(length)
    env.close()
    data = {key: np.asarray(value, dtype=np.float32) for key, value in columns.items()}
    data["terminations"] = data["terminations"].astype(bool)
    data["rewards"] = np.asarray(columns["rewards"], dtype=np.float64)  # per step: optional in the contract, needed by Minari
    data["episode_returns"] = np.asarray(returns, dtype=np.float64)
    data["episode_lengths"] = np.asarray(lengths, dtype=np.int64)
    data["episode_starts"] = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return data


def select_top_episodes(rollouts: dict[int, dict[str, np.ndarray]], k: int):
    """The k highest-return episodes across all seeds (ties: lower seed, then earlier episode)."""
    candidates = [(-float(r), seed, i) for seed, data in rollouts.items() for i, r in enumerate(data["episode_returns"])]
    chosen = sorted(candidates)[:k]
    columns = {key: [] for key in ("observations", "actions", "next_observations", "terminations", "rewards")}
    columns = {key: value for key, value in columns.items() if all(key in data for data in rollouts.values())}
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


# the settings that shape neither a trained seed nor the set: how a run is logged, tested and stored (and
# total_episodes, refused unless 0, which older sets' json does not record)
LOGGING_KEYS = ("run_dir", "resume", "total_episodes", "eval_episodes", "eval_every", "eval_every_episodes",
                "test_stream", "track", "wandb_project_name", "wandb_entity", "capture_video")
# these may change between the runs that make one set (workers, threads, budget, rollouts, k, paths); the
# other settings shape a trained seed
RUN_ONLY_KEYS = LOGGING_KEYS + ("exp_name", "seed", "num_seeds", "workers", "torch_threads", "cuda", "total_timesteps",
                                "rollout_episodes", "num_expert_episodes", "checkpoint_every", "output_dir",
                                "overwrite", "target_return", "check_every", "name")


def check_same_settings(args: Args, stored: dict, path: str) -> None:
    """Refuse to reuse a seed trained with other learning settings: the json would misstate its provenance."""
    changed = [key for key, value in settings(args).items()
               if key not in RUN_ONLY_KEYS and key in stored and stored[key] != value]
    if changed:
        flags = ", ".join(f"--{key.replace('_', '-')} {stored[key]}" for key in changed)
        raise InputError(f"{path}: this seed was trained with {flags}; rerun with that, or give another --exp-name")


def seed_dir(args: Args, seed: int) -> str:
    return os.path.join("runs", args.learner.exp_name, args.learner.env_id, f"seed_{seed}")


def seed_is_done(args: Args, done: dict) -> bool:
    """Rolled out at this budget, or, with --target-return, at a check that reached the target."""
    if len(done["episode_returns"]) != args.rollout_episodes:
        return False
    reached = args.target_return is not None and float(done["episode_returns"].mean()) >= args.target_return
    return int(done["total_timesteps"]) == args.learner.total_timesteps or reached


def run_seeds(args: Args, seeds: list[int]) -> None:
    """Train, then roll out, each seed in turn; with --target-return, in steps of --check-every, stopping at
    the first rollout that reaches it. A seed already done is skipped."""
    for seed in seeds:
        run_dir = seed_dir(args, seed)
        rollouts_path = os.path.join(run_dir, "rollouts.npz")
        if os.path.exists(rollouts_path) and seed_is_done(args, load_rollouts(rollouts_path)):
            model_path = os.path.join(run_dir, "model.pt")
            check_same_settings(args, load_model(model_path)["args"], model_path)
            print(f"[{args.learner.env_id} seed {seed}] already trained and rolled out: skipped", flush=True)
            continue
        budget = args.learner.total_timesteps
        if args.target_return is not None:  # the first check at or past where a stopped seed's checkpoint is
            checkpoint_path = os.path.join(run_dir, "checkpoint.pt")
            stored = torch.load(checkpoint_path, map_location="cpu", weights_only=False)["global_step"] if os.path.exists(checkpoint_path) else 0
            budget = min(max(1, math.ceil(stored / args.check_every)) * args.check_every, args.learner.total_timesteps)
        while True:
            actor, train_time = train_seed(args, seed, run_dir, budget)
            start = time.time() - train_time
            data = rollout(actor, args.learner.env_id, seed, args.rollout_episodes)
            returns = data["episode_returns"]
            print(f"[{args.learner.env_id} seed {seed}] deterministic rollouts at {budget} steps: {returns.mean():.1f} +- {returns.std():.1f}",
                  flush=True)  # fmt: skip
            if args.target_return is None or returns.mean() >= args.target_return or budget >= args.learner.total_timesteps:
                break
            budget = min(budget + args.check_every, args.learner.total_timesteps)
        save_torch({"actor": actor.state_dict(), "args": {**settings(args), "seed": seed}}, os.path.join(run_dir, "model.pt"),
                   "the model")
        save_npz(rollouts_path, {**data, "total_timesteps": budget, "wall_time_s": time.time() - start})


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
    """One-line errors for invalid settings: td3_sac.py's checks of the learner's flags, and the driver's own."""
    learner = args.learner
    experiment.check(experiment.flag_checks(learner) + td3_sac.check_args(learner) + [
        (learner.run_dir is None and learner.resume is None,
         "--run-dir and --resume are each seed's own (runs/<exp-name>/<env-id>/seed_<seed>/); rerun the command to resume"),
        (learner.total_episodes == 0, "--total-episodes: the seeds' budget is --total-timesteps"),
        (args.num_seeds >= 1 and args.workers >= 1, "--num-seeds and --workers must be >= 1"),
        (args.rollout_episodes >= 1 and args.check_every >= 1, "--rollout-episodes and --check-every must be >= 1"),
        (1 <= args.num_expert_episodes <= args.num_seeds * args.rollout_episodes,
         "--num-expert-episodes must be between 1 and num_seeds * rollout_episodes"),
        (args.target_return is None or math.isfinite(args.target_return), "--target-return must be finite"),
    ])


# how it runs, not what it makes
RUN_ONLY_FIELDS = LOGGING_KEYS + ("workers", "torch_threads", "cuda", "checkpoint_every", "overwrite", "minari_dataset_id")


def already_made(args: Args, npz_path: str, json_path: str) -> bool:
    """True when this command's experts exist already (a rerun after it finished, or after a stop while the
    optional Minari copy was being written): the json records the same settings and its data reads. The
    missing Minari copy, if one is asked for, is then made from the files."""
    meta = read_json_object(json_path)
    recorded = meta.get("args") if isinstance(meta.get("args"), dict) else {}
    wanted = {key: value for key, value in settings(args).items() if key not in RUN_ONLY_FIELDS}
    if not os.path.exists(npz_path) or {key: recorded.get(key) for key in wanted} != wanted:
        return False
    dataset = load_experts(npz_path, env_id=args.learner.env_id)  # refuses a broken file with its reason
    print(f"{npz_path}: already made by this command (R_e = {meta.get('expert_mean_return')}); pass --overwrite to make it again")
    if args.minari_dataset_id and args.minari_dataset_id not in import_minari(f"--minari-dataset-id {args.minari_dataset_id}").list_local_datasets():
        with np.load(npz_path) as npz:
            if "rewards" in npz.files:
                dataset["rewards"] = npz["rewards"]
        folder = save_minari(args.minari_dataset_id, args.learner.env_id, dataset, json.dumps(meta))
        print(f"Minari dataset {args.minari_dataset_id}: {folder}")
    return True


def clearly_above_random(expert_mean_return: float, random_return: float) -> bool:
    """R_e above R_random by more than a tenth of |R_random| (at least 1): an expert with something to imitate."""
    return expert_mean_return > random_return + 0.1 * max(abs(random_return), 1.0)


def main(args: Args) -> None:
    check_args(args)
    make_checked_env(args.learner.env_id).close()
    name = args.name or args.learner.env_id
    npz_path = os.path.join(args.output_dir, f"{name}.npz")
    json_path = os.path.join(args.output_dir, f"{name}.json")
    if not args.overwrite and already_made(args, npz_path, json_path):
        return
    for path in (npz_path, json_path):
        if os.path.exists(path) and not args.overwrite:
            raise InputError(f"{path}: experts file exists; pass --overwrite to replace it")
    if args.minari_dataset_id:  # before any training: the package, and an id that is free or may be replaced
        minari = import_minari(f"--minari-dataset-id {args.minari_dataset_id}")
        if args.minari_dataset_id in minari.list_local_datasets() and not args.overwrite:
            raise InputError(f"--minari-dataset-id {args.minari_dataset_id}: that dataset exists in {minari_root()}; pass --overwrite to replace it")

    seeds = [args.learner.seed + i for i in range(args.num_seeds)]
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
            raise Interrupted(f"a worker stopped (exit codes {codes})")  # the caller adds: rerun the same command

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
    os.makedirs(os.path.join(args.output_dir, name), exist_ok=True)
    best = load_model(os.path.join(seed_dir(args, best_seed), "model.pt"))
    save_torch(best, os.path.join(args.output_dir, name, "model.pt"), "the model")
    import mujoco

    meta = {
        "env_id": args.learner.env_id,
        "versions": {"gymnasium": gym.__version__, "mujoco": mujoco.__version__, "torch": torch.__version__},
        "seeds": seeds,
        "total_timesteps_per_seed": args.learner.total_timesteps,
        "target_return": args.target_return,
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
        "args": settings(args),
    }  # fmt: skip
    meta["random_return"] = evaluate.random_policy_return(args.learner.env_id, args.learner.seed)  # R_random, D4RL's floor
    if not clearly_above_random(meta["expert_mean_return"], meta["random_return"]):
        print(f"warning: R_e = {meta['expert_mean_return']:.1f} is not clearly above a uniform random policy's "
              f"{meta['random_return']:.1f}: these experts show little to imitate; train longer", file=sys.stderr)  # fmt: skip
    save_experts(args.output_dir, args.learner.env_id, dataset, meta, name)
    if args.minari_dataset_id:
        folder = save_minari(args.minari_dataset_id, args.learner.env_id, dataset, json.dumps(meta), overwrite=args.overwrite)
        print(f"Minari dataset {args.minari_dataset_id}: {folder}")
    print(f"{npz_path}: {len(selected_returns)} episodes, {dataset['observations'].shape[0]} transitions, "
          f"R_e = {selected_returns.mean():.1f} +- {selected_returns.std():.1f} (best seed {best_seed})")  # fmt: skip


# ---------------------------------------------------------------------------------------------------
# export-minari: a shipped set as a Minari dataset, its per-step rewards replayed from the recorded episodes.
# ---------------------------------------------------------------------------------------------------


@dataclass
class ExportArgs:
    env_id: str
    """the experts set to export (<experts-dir>/<env-id>.npz and .json)"""
    dataset_id: Optional[str] = None
    """the local Minari dataset id; default: <env name in lower case>/td3-sac-expert-v0"""
    experts_dir: str = "experts"
    """where the set is"""
    overwrite: bool = False
    """replace a Minari dataset of that id"""


def replay_rewards(env_id: str, data: dict[str, np.ndarray], meta: dict) -> np.ndarray:
    """The per-step rewards of a set's episodes, which its npz may not hold: each episode is reset from its
    recorded rollout seed (the seed's rollout stream, or seed + 200000 + i for sets made before the streams)
    and stepped with its recorded actions. Refused unless every observation comes back exactly."""
    env = make_checked_env(env_id)

    def replay(reset_seed, observations, actions):  # the episode's rewards, or None where it does not come back
        obs, rewards = env.reset(seed=int(reset_seed))[0], []
        for stored_obs, action in zip(observations, actions):
            if not np.array_equal(obs.astype(np.float32), stored_obs):
                return None
            obs, reward, *_ = env.step(action)
            rewards.append(reward)
        return rewards

    rewards = []
    for start, length, source in zip(data["episode_starts"], data["episode_lengths"], meta["selected"]):
        steps = slice(int(start), int(start + length))
        seeds = (derived_seeds(source["seed"], "rollout", source["episode"] + 1)[-1], source["seed"] + 200000 + source["episode"])
        replayed = next((r for r in (replay(s, data["observations"][steps], data["actions"][steps]) for s in seeds) if r is not None), None)
        if replayed is None:
            raise InputError(f"{env_id}: episode {source} does not replay to its stored observations; its rewards cannot be recovered")
        rewards.extend(replayed)
    env.close()
    return np.asarray(rewards, dtype=np.float64)


def export_minari(args: ExportArgs) -> str:
    npz_path, json_path = (os.path.join(args.experts_dir, f"{args.env_id}.{ext}") for ext in ("npz", "json"))
    data, meta = load_experts(npz_path, env_id=args.env_id), read_json_object(json_path)
    with np.load(npz_path) as npz:
        rewards = npz["rewards"] if "rewards" in npz.files else replay_rewards(args.env_id, data, meta)
    returns = np.add.reduceat(rewards, data["episode_starts"])
    if not np.allclose(returns, data["episode_returns"], rtol=1e-9, atol=1e-6):
        raise InputError(f"{npz_path}: the replayed rewards do not sum to the stored episode returns")
    dataset_id = args.dataset_id or f"{args.env_id.split('-')[0].lower()}/td3-sac-expert-v0"
    folder = save_minari(dataset_id, args.env_id, {**data, "rewards": rewards}, json.dumps(meta), overwrite=args.overwrite)
    print(f"Minari dataset {dataset_id}: {folder} ({len(data['episode_returns'])} episodes, R_e = {data['episode_returns'].mean():.1f})")
    return folder


if __name__ == "__main__" and sys.argv[1:2] == ["export-minari"]:
    try:
        export_minari(tyro.cli(ExportArgs, args=sys.argv[2:], prog="generate_experts.py export-minari"))
    except InputError as error:
        fail(str(error))
elif __name__ == "__main__":
    args = tyro.cli(Args)
    try:
        main(args)
    except InputError as error:
        fail(str(error))
    except (Interrupted, KeyboardInterrupt) as stop:
        print(f"{stop or 'interrupted'}. Rerun the same command to resume.", file=sys.stderr)
        sys.exit(130)
