"""The evaluator every script shares: the test protocol and its command line (docs/algorithm.md §7), with the
metrics of common/metrics.py (re-exported here, so that a script calls evaluate.test_report).

The training scripts import from here; nothing here imports them. The expert-data contract is in
common/expert_data.py, and the report's tables and plots in common/report.py, which imports nothing from here.

    python evaluate.py --checkpoint runs/<run>/model.pt --experts experts/Hopper-v5.json [--episodes 100]

prints P_E, the normalised return (D4RL's score, (R - R_random) / (R_e - R_random), R_random from the
experts json), the mean test return and the reward SD, and writes `eval.json` next to the checkpoint.

    python evaluate.py report --runs results/sweep --out results/report

aggregates a folder of runs into the paper's tables (markdown and CSV, mu +- sigma over seeds) and plots.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from common.envs import check_video, derived_seeds, make_checked_env
from common.expert_data import load_expert_mean_return, load_experts, load_random_return  # noqa: F401 (for scripts too)
from common.files import InputError, fail, read_json_object, write_json_atomic
from common.metrics import (  # noqa: F401 (the metrics, docs/algorithm.md §7; the scripts call evaluate.<name>)
    convergence_episode, expert_surpassing_rate, first_step_at, mean_and_sd, normalized_return, reward_sd, test_report)

PROJECT_ROOT = os.path.dirname(os.path.abspath(__file__))


def random_policy_return(env_id: str, seed: int, episodes: int = 100) -> float:
    """R_random, D4RL's floor: the mean return of uniform random actions under the test protocol (the seed's
    test stream), the action space seeded with the run's seed."""
    env = make_checked_env(env_id)
    env.action_space.seed(seed)
    returns = run_test_episodes(lambda obs: env.action_space.sample(), env_id, seed, episodes)
    env.close()
    return float(np.mean(returns))


# ---------------------------------------------------------------------------------------------------
# Test protocol: N deterministic episodes on environments seeded apart from training.
# ---------------------------------------------------------------------------------------------------

def run_test_episodes(policy: Callable[[np.ndarray], np.ndarray], env_id: str, seed: int, episodes: int = 100,
                      video_folder: Optional[str] = None, video_prefix: str = "test", endings: Optional[list] = None,
                      stream: str = "test", video_episodes: int = 1) -> list[float]:  # fmt: skip
    """Returns of `episodes` episodes of `policy` (obs -> action), reset with the seed's test stream (or, to
    choose defaults, its validation stream, which no reported test uses). With
    `video_folder`, the first `video_episodes` are also recorded there (gymnasium's RecordVideo); rendering does not
    change the returns. With `endings`, a list, each episode's (length, terminated) is appended to it:
    terminated False is a truncation (the time limit)."""
    env = make_checked_env(env_id, **({"render_mode": "rgb_array"} if video_folder else {}))
    if video_folder:
        import gymnasium as gym

        env = gym.wrappers.RecordVideo(env, video_folder, episode_trigger=lambda index: index < video_episodes, name_prefix=video_prefix, disable_logger=True)
    returns, shown = [], time.time()
    for episode_seed in derived_seeds(seed, stream, episodes):
        if returns and time.time() - shown >= 10:  # progress on a long test, every 10 s
            print(f"test: {len(returns)}/{episodes} episodes, mean return so far {np.mean(returns):.1f}", flush=True)
            shown = time.time()
        obs, _ = env.reset(seed=episode_seed)
        episode_return, done, length = 0.0, False, 0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            episode_return += float(reward)
            done = terminated or truncated
            length += 1
        returns.append(episode_return)
        if endings is not None:
            endings.append((length, bool(terminated)))
    env.close()
    return returns


ACTIVATIONS, ACTION_OUTPUTS = ("relu", "tanh"), ("tanh", "clip")


def deterministic_policy(actor_state: dict, device: str = "cpu", activation: str = "relu", action_output: str = "tanh") -> Callable[[np.ndarray], np.ndarray]:
    """Rebuild an actor's deterministic action from its state_dict, without its class.

    The contract every script's Actor keeps: an MLP `trunk.<i>` of Linear layers with `activation`
    between them, a `mean` head, and `action_scale` / `action_bias` buffers. action_output "tanh" (the
    TD3-SAC scripts) gives a = tanh(mean(s)) * scale + bias; "clip" (PPO's Gaussian) gives mean(s)
    clipped to [bias - scale, bias + scale]. An actor with `obs_mean`, `obs_std` and `obs_clip` buffers
    first normalises s: clip((s - obs_mean) / obs_std, -obs_clip, obs_clip). An actor with one input
    more than the observation is a GAIL script's, whose last input is the absorbing-state indicator: 0
    for every real state."""
    import torch

    if activation not in ACTIVATIONS or action_output not in ACTION_OUTPUTS:
        raise ValueError(f"activation must be one of {ACTIVATIONS} and action_output one of {ACTION_OUTPUTS}")
    layer_ids = sorted({int(key.split(".")[1]) for key in actor_state if key.startswith("trunk.") and key.endswith(".weight")})
    layers = [(actor_state[f"trunk.{i}.weight"].to(device), actor_state[f"trunk.{i}.bias"].to(device)) for i in layer_ids]
    layers.append((actor_state["mean.weight"].to(device), actor_state["mean.bias"].to(device)))
    scale, bias = actor_state["action_scale"].to(device), actor_state["action_bias"].to(device)
    normalizer = [actor_state[key].to(device) for key in ("obs_mean", "obs_std", "obs_clip")] if "obs_mean" in actor_state else None
    hidden_activation = torch.relu if activation == "relu" else torch.tanh

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(obs, dtype=torch.float32, device=device)
        if normalizer is not None:
            mean, std, clip = normalizer
            x = ((x - mean) / std).clamp(-clip, clip)
        if x.shape[-1] == layers[0][0].shape[1] - 1:
            x = torch.cat([x, x.new_zeros(*x.shape[:-1], 1)], -1)
        for index, (weight, layer_bias) in enumerate(layers):
            x = torch.nn.functional.linear(x, weight, layer_bias)
            if index < len(layers) - 1:
                x = hidden_activation(x)
        if action_output == "clip":
            return torch.maximum(torch.minimum(x, bias + scale), bias - scale).cpu().numpy()
        return (torch.tanh(x) * scale + bias).cpu().numpy()

    return policy


def expert_policy_report(expert_path: str, expert_mean_return: float) -> Optional[dict]:
    """The expert policy's own test, the yardstick for P_E: `<experts stem>/eval.json`, which
    `evaluate.py --checkpoint <stem>/model.pt` writes for a shipped actor. None where there is none,
    or where it was measured against another R_e. Top-k selection puts R_e above most of the expert's
    own episodes, so a perfect copy of the expert scores this P_E, not 50 %."""
    found = read_json_object(os.path.join(os.path.splitext(expert_path)[0], "eval.json"))
    try:
        returns = [float(r) for r in found["returns"]]
        same_threshold = math.isclose(float(found["expert_mean_return"]), expert_mean_return, rel_tol=1e-6, abs_tol=1e-6)
    except (KeyError, TypeError, ValueError):
        return None
    if not (returns and same_threshold and all(math.isfinite(r) for r in returns)):
        return None
    try:
        random_return = load_random_return(expert_path)
    except InputError:  # a yardstick, read at a run's end: an unreadable R_random falls back as test_report says
        random_return = None
    return {"seed": found.get("seed"), **test_report(returns, expert_mean_return, random_return)}


def format_report(report: dict) -> str:
    return (
        f"P_E {report['expert_surpassing_rate']:.1f}% | normalised return {report['normalized_return']:.3f} | "
        f"mean return {report['mean_return']:.1f} | reward SD {report['reward_sd']:.1f} | "
        f"expert mean {report['expert_mean_return']:.1f} | {report['episodes']} episodes"
        + ("" if report.get("random_return") is None else f" | R_random {report['random_return']:.1f}")
    )


def format_endings(report: dict) -> str:
    """How a test's episodes ended, for the checkpoint re-test: terminated (a fall, a crash, a landing:
    the environment's own end) against truncated (the time limit), with the mean length."""
    lengths, terminated = report["lengths"], report["terminated"]
    return (f"episodes: {sum(terminated)} terminated, {len(terminated) - sum(terminated)} truncated at the time limit | "
            f"length {np.mean(lengths):.0f} ± {np.std(lengths):.0f}")


@dataclass
class Args:
    checkpoint: str
    """a model.pt written by any script of this project (it must hold `actor` and `args`; `activation` and
    `action_output` when they are not relu and tanh)"""
    experts: str
    """the experts .json (or .npz) whose mean return R_e is the threshold for P_E"""
    episodes: int = 100
    """number of deterministic test episodes N"""
    seed: Optional[int] = None
    """the test episodes' seeds come from this seed's test stream; default: the seed the checkpoint was trained with"""
    env_id: Optional[str] = None
    """default: the env the checkpoint was trained on"""
    out: Optional[str] = None
    """the folder for eval.json (default: beside the checkpoint; for a shipped expert actor, recheck/<env-id>/,
    so that the tracked experts/<env-id>/eval.json changes only when named here)"""
    overwrite: bool = False
    """replace an eval.json that is already there (a run's own final test, say); without it, such a file is kept"""
    capture_video: bool = False
    """record every test episode into <out>/videos/ (headless: MUJOCO_GL=egl unless set)"""


def evaluate_checkpoint(args: Args) -> dict:
    import torch

    if args.episodes < 1:
        raise InputError("--episodes must be >= 1")
    if not os.path.exists(args.checkpoint):
        raise InputError(f"{args.checkpoint}: checkpoint not found")
    try:
        checkpoint = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
        actor_state, run_args = checkpoint["actor"], checkpoint["args"]
        activation, action_output = checkpoint.get("activation", "relu"), checkpoint.get("action_output", "tanh")
    except KeyError as error:
        raise InputError(f"{args.checkpoint}: checkpoint lacks {error}") from None
    except Exception as error:
        hint = "; a run's checkpoint.pt is for --resume, evaluate its model.pt" if os.path.basename(args.checkpoint) == "checkpoint.pt" else ""
        raise InputError(f"{args.checkpoint}: cannot read checkpoint ({type(error).__name__}){hint}") from None
    try:
        env_id = args.env_id or run_args["env_id"]
        seed = args.seed if args.seed is not None else int(run_args["seed"])
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{args.checkpoint}: its args name no env_id and seed; give --env-id and --seed") from None
    if not isinstance(env_id, str):
        raise InputError(f"{args.checkpoint}: its args' env_id {env_id!r} is not a name; give --env-id")
    if seed < 0:
        raise InputError(f"--seed {seed}: must be >= 0")
    env = make_checked_env(env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    expert_mean_return = load_expert_mean_return(args.experts, env_id, obs_dim, act_dim)
    random_return = load_random_return(args.experts)  # R_random; measured below where the experts json records none
    try:
        fits = actor_state["mean.weight"].shape[0] == act_dim and actor_state["trunk.0.weight"].shape[1] in (obs_dim, obs_dim + 1)
        policy = deterministic_policy(actor_state, activation=activation, action_output=action_output)
        action = policy(np.zeros(obs_dim, dtype=np.float32)) if fits else None  # one dry pass
    except Exception as error:  # missing keys, odd layer names, shapes or dtypes that do not chain
        raise InputError(f"{args.checkpoint}: the actor is not this project's (trunk.<i>, mean, action_scale, action_bias): "
                         f"{type(error).__name__}: {error}") from None  # fmt: skip
    if not fits or np.shape(action) != (act_dim,):
        raise InputError(f"{args.checkpoint}: the actor does not fit {env_id}'s spaces")
    if not np.all(np.isfinite(action)):
        raise InputError(f"{args.checkpoint}: the actor's actions are not finite (NaN or inf in its weights?)")
    folder = os.path.dirname(os.path.abspath(args.checkpoint))
    if args.out is None and os.path.dirname(folder) == os.path.join(PROJECT_ROOT, "experts"):
        folder = os.path.join("recheck", os.path.basename(folder))  # never over the shipped yardstick unless asked
    folder = args.out or folder
    eval_path = os.path.join(folder, "eval.json")
    if os.path.exists(eval_path) and not args.overwrite:  # before the episodes run: nothing is lost, no time wasted
        raise InputError(f"{eval_path} exists (a run's own test?); give --out <folder> to write elsewhere, or --overwrite to replace it")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as error:
        raise InputError(f"--out {folder}: cannot make the folder ({error.strerror or error})") from None

    video_folder = os.path.join(folder, "videos") if check_video(env_id, args.capture_video) else None
    endings: list[tuple[int, bool]] = []
    returns = run_test_episodes(policy, env_id, seed, args.episodes, endings=endings, video_folder=video_folder,
                                video_episodes=args.episodes)
    if not np.all(np.isfinite(returns)):
        raise InputError(f"{args.checkpoint}: the actor's test returns are not finite")
    report = {"env_id": env_id, "checkpoint": args.checkpoint, "experts": args.experts, "seed": seed}
    if random_return is None:
        print(f"note: {args.experts} records no random_return; R_random is measured here: 100 episodes of uniform "
              f"random actions on seed {seed}'s test stream", file=sys.stderr)  # fmt: skip
        random_return = random_policy_return(env_id, seed)
    report.update(test_report(returns, expert_mean_return, random_return))
    report.update(lengths=[length for length, _ in endings], terminated=[ended for _, ended in endings])  # how each episode ended
    report.update(_training_facts(eval_path))
    yardstick_path = os.path.join(os.path.splitext(args.experts)[0], "eval.json")
    if os.path.abspath(yardstick_path) != os.path.abspath(eval_path):  # the yardstick, unless this is the expert's own test
        report["expert_policy"] = expert_policy_report(args.experts, expert_mean_return)
    write_json_atomic(eval_path, report)
    return {**report, "eval_path": eval_path}


def _training_facts(eval_path: str) -> dict:
    """What a training run's own eval.json says about training (its name, its convergence episode), kept
    when evaluate.py rewrites the file, so that a re-evaluation loses nothing the report needs."""
    previous = read_json_object(eval_path)
    return {key: previous[key] for key in ("run_name", "convergence_episode", "train_time_s") if key in previous}


CHECKPOINT_HELP = (
    "Test a checkpoint under the shared protocol: P_E, the normalised return, the mean test return and the reward SD, "
    "written to eval.json. To aggregate a folder of runs into tables and plots instead: "
    "python evaluate.py report --runs <folder> --out <folder>/report (see python evaluate.py report --help)."
)


def main(argv: Optional[list[str]] = None) -> None:
    import tyro

    argv = sys.argv[1:] if argv is None else argv
    try:
        if argv[:1] == ["report"]:
            from common.report import ReportArgs, report

            report_args = tyro.cli(ReportArgs, args=argv[1:], prog="evaluate.py report")
            written, skipped = report(report_args)
            for line in skipped:
                print(f"skipped: {line}")
            print(f"wrote {len(written)} files to {report_args.out}: {', '.join(written)}; {len(skipped)} run(s) skipped")
        else:
            report = evaluate_checkpoint(tyro.cli(Args, args=argv, description=CHECKPOINT_HELP))
            print(f"{format_report(report)} -> {report['eval_path']}")
            print(format_endings(report))
    except InputError as error:
        fail(str(error))


if __name__ == "__main__":
    main()
