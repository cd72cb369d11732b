"""Shared evaluation for every script: the metrics, the expert-data contract and the test protocol.

docs/algorithm.md §7. The training scripts import from here; nothing here imports them.

    python evaluate.py --checkpoint runs/<run>/model.pt --experts experts/Hopper-v5.json [--episodes 100]

prints P_E, the normalised return, the mean test return and the reward SD, and writes `eval.json`
next to the checkpoint.

    python evaluate.py report --runs results/sweep --out results/report

aggregates a folder of runs into the paper's tables (markdown and CSV, mu +- sigma over seeds) and plots.
"""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import sys
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

# ---------------------------------------------------------------------------------------------------
# Metrics (docs/algorithm.md §7). Pure functions of plain sequences.
# ---------------------------------------------------------------------------------------------------


def _as_returns(returns: Sequence[float]) -> np.ndarray:
    values = np.asarray(returns, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("need at least one return")
    if not np.all(np.isfinite(values)):
        raise ValueError("returns must be finite")
    return values


def expert_surpassing_rate(returns: Sequence[float], expert_mean_return: float) -> float:
    """P_E = 100 * #{R_i > R_e} / N. A return equal to the expert mean does not surpass it."""
    values = _as_returns(returns)
    if not math.isfinite(expert_mean_return):
        raise ValueError("the expert mean return must be finite")
    return 100.0 * float(np.count_nonzero(values > expert_mean_return)) / values.size


def reward_sd(returns: Sequence[float]) -> float:
    """Population SD of the test returns: sigma_R^2 = (1/N) sum (R_i - mean)^2."""
    return float(np.std(_as_returns(returns), ddof=0))


def mean_and_sd(values: Sequence[float]) -> tuple[float, float]:
    """mu and the population sigma across seeds (paper section III-M)."""
    values = _as_returns(values)
    return float(values.mean()), float(values.std(ddof=0))


def convergence_episode(returns: Sequence[float], window: int = 20) -> Optional[int]:
    """The first (1-based) episode e >= W from which the trailing mean m_e stays above
    tau = m_W + 0.9 (F - m_W), F being the mean of the last max(W, ceil(0.1 E)) returns.
    None when E < W, when there is no improvement (F <= m_W), or when no such e exists."""
    if window < 1:
        raise ValueError("window must be >= 1")
    values = np.asarray(returns, dtype=np.float64).reshape(-1)
    num_episodes = values.size
    if num_episodes < window:
        return None
    if not np.all(np.isfinite(values)):
        raise ValueError("returns must be finite")
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    trailing_mean = (cumulative[window:] - cumulative[:-window]) / window  # m_e for e = W..E
    final_level = values[-max(window, math.ceil(0.1 * num_episodes)) :].mean()  # F
    start_level = trailing_mean[0]  # m_W
    if final_level <= start_level:
        return None
    threshold = start_level + 0.9 * (final_level - start_level)  # tau
    below = np.flatnonzero(trailing_mean < threshold)
    if below.size == 0:
        return window
    if below[-1] == trailing_mean.size - 1:
        return None
    return int(below[-1] + 1 + window)  # index into m is e - W


def normalized_return(mean_return: float, expert_mean_return: float) -> float:
    """Test mean / R_e: reported next to P_E because P_E is brittle when the expert barely varies."""
    mean_return, expert_mean_return = float(mean_return), float(expert_mean_return)
    return mean_return / expert_mean_return if expert_mean_return != 0 else float("nan")


# ---------------------------------------------------------------------------------------------------
# Bad input: one line on stderr, exit code 2, no traceback.
# ---------------------------------------------------------------------------------------------------


class InputError(Exception):
    """A user-supplied flag or file is unusable. The message names it."""


def fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def make_checked_env(env_id: str, **kwargs):
    """gym.make, with an unknown id or a discrete action space turned into an InputError."""
    import gymnasium as gym

    try:
        env = gym.make(env_id, **kwargs)
    except Exception as error:  # gym.error.Error, or the import of an `module:Env-v0` id failing
        raise InputError(f"--env-id: unknown environment {env_id!r} ({type(error).__name__}: {error})") from None
    spaces = (env.observation_space, env.action_space)
    if not all(isinstance(space, gym.spaces.Box) and len(space.shape) == 1 for space in spaces):
        env.close()
        raise InputError(f"--env-id: {env_id!r} needs 1-D Box observation and action spaces")
    return env


# ---------------------------------------------------------------------------------------------------
# Expert data (docs/algorithm.md §1): experts/<env-id>.npz with a .json sidecar.
# ---------------------------------------------------------------------------------------------------

EXPERT_KEYS = (
    "observations",
    "actions",
    "next_observations",
    "terminations",
    "episode_returns",
    "episode_lengths",
    "episode_starts",
)


def derive_episode_arrays(path: str, raw: dict[str, np.ndarray]) -> None:
    """Fill in episode_starts, episode_lengths or episode_returns where the others determine them."""
    observations = raw.get("observations")
    num_transitions = observations.shape[0] if observations is not None and observations.ndim > 0 else None
    if "episode_starts" not in raw and "episode_lengths" in raw:
        raw["episode_starts"] = np.concatenate([[0], np.cumsum(raw["episode_lengths"].reshape(-1))[:-1]])
    if "episode_lengths" not in raw and "episode_starts" in raw and num_transitions is not None:
        raw["episode_lengths"] = np.diff(np.append(raw["episode_starts"].reshape(-1), num_transitions))
    if "episode_returns" not in raw and "rewards" in raw and "episode_starts" in raw:
        rewards, starts = raw["rewards"].reshape(-1).astype(np.float64), raw["episode_starts"].reshape(-1)
        valid = len(rewards) == num_transitions and len(starts) > 0 and starts[0] == 0 and np.all(np.diff(starts) > 0)
        if not valid or starts[-1] >= len(rewards):
            raise InputError(f"{path}: cannot derive episode_returns: rewards or episode_starts do not fit the transitions")
        raw["episode_returns"] = np.add.reduceat(rewards, starts.astype(np.int64))  # the sum over each episode


def load_experts(path: str, obs_dim: Optional[int] = None, act_dim: Optional[int] = None, env_id: Optional[str] = None) -> dict[str, np.ndarray]:
    """Load and check an experts .npz. Raises InputError naming the file and the problem.

    With env_id, a sidecar .json beside the file that names another environment is refused: Walker2d
    and HalfCheetah, for one, share their spaces, so the shapes alone would not catch the mix-up.

    Files from other tools are accepted as long as they hold the seven arrays with consistent
    shapes, or enough to derive the missing ones: episode_starts from episode_lengths or the other way
    round, and episode_returns from per-step `rewards`. Dtypes are converted (float32 for data, int64
    episode indices)."""
    if not os.path.exists(path):
        raise InputError(f"{path}: experts file not found")
    try:
        with np.load(path, allow_pickle=False) as npz:
            raw = {key: np.asarray(npz[key]) for key in (*EXPERT_KEYS, "rewards") if key in npz.files}
    except Exception as error:  # zip, pickle or header errors: the file is not a readable npz
        raise InputError(f"{path}: cannot read experts file ({type(error).__name__}: {error})") from None
    for key, value in raw.items():
        if not (np.issubdtype(value.dtype, np.number) or value.dtype == np.bool_) or np.iscomplexobj(value):
            raise InputError(f"{path}: {key} has non-real dtype {value.dtype}")
    derive_episode_arrays(path, raw)
    missing = [key for key in EXPERT_KEYS if key not in raw]
    if missing:
        raise InputError(f"{path}: experts file lacks the key(s) {', '.join(missing)}")
    data = {
        "observations": raw["observations"].astype(np.float32),
        "actions": raw["actions"].astype(np.float32),
        "next_observations": raw["next_observations"].astype(np.float32),
        "terminations": raw["terminations"].astype(np.float32).reshape(-1),
        "episode_returns": raw["episode_returns"].astype(np.float64).reshape(-1),
        "episode_lengths": raw["episode_lengths"].reshape(-1),
        "episode_starts": raw["episode_starts"].reshape(-1),
    }
    observations, actions = data["observations"], data["actions"]
    if observations.ndim != 2 or actions.ndim != 2:
        raise InputError(f"{path}: observations and actions must be 2-D, got {observations.shape} and {actions.shape}")
    num_transitions = observations.shape[0]
    if num_transitions == 0:
        raise InputError(f"{path}: experts file holds no transitions")
    if data["next_observations"].shape != observations.shape:
        raise InputError(f"{path}: next_observations {data['next_observations'].shape} != observations {observations.shape}")
    if actions.shape[0] != num_transitions or data["terminations"].shape[0] != num_transitions:
        raise InputError(
            f"{path}: inconsistent shapes: {num_transitions} observations, {actions.shape[0]} actions, "
            f"{data['terminations'].shape[0]} terminations"
        )
    num_episodes = data["episode_returns"].shape[0]
    if num_episodes == 0 or data["episode_lengths"].shape[0] != num_episodes or data["episode_starts"].shape[0] != num_episodes:
        raise InputError(
            f"{path}: inconsistent episode arrays: {num_episodes} returns, {data['episode_lengths'].shape[0]} lengths, "
            f"{data['episode_starts'].shape[0]} starts"
        )
    for key in ("episode_lengths", "episode_starts"):
        values = data[key]
        if not np.all(np.isfinite(values)) or not np.all(values == np.round(values)):
            raise InputError(f"{path}: {key} must hold whole numbers")
        data[key] = values.astype(np.int64)
    lengths, starts = data["episode_lengths"], data["episode_starts"]
    if np.any(lengths < 1) or lengths.sum() != num_transitions:
        raise InputError(f"{path}: episode_lengths sum to {lengths.sum()}, not the {num_transitions} transitions")
    if not np.array_equal(starts, np.concatenate([[0], np.cumsum(lengths)[:-1]])):
        raise InputError(f"{path}: episode_starts do not match episode_lengths")
    for key, value in data.items():
        if not np.all(np.isfinite(value)):
            raise InputError(f"{path}: {key} holds NaN or inf")
    if not np.all((data["terminations"] == 0) | (data["terminations"] == 1)):
        raise InputError(f"{path}: terminations must be 0 or 1 (or booleans)")
    if obs_dim is not None and observations.shape[1] != obs_dim:
        raise InputError(f"{path}: observations have dimension {observations.shape[1]}, the environment's have {obs_dim}")
    if act_dim is not None and actions.shape[1] != act_dim:
        raise InputError(f"{path}: actions have dimension {actions.shape[1]}, the environment's have {act_dim}")
    sidecar_env = _sidecar_env_id(path)
    if env_id is not None and sidecar_env not in (None, env_id):
        raise InputError(f"{path}: experts were made for {sidecar_env} (its .json says so), not {env_id}")
    return data


def _read_json_object(path: str) -> dict:
    """A json file's top-level object, or {} where the file is missing, unreadable or not an object."""
    try:
        with open(path) as file:
            content = json.load(file)
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return {}
    return content if isinstance(content, dict) else {}


def _sidecar_env_id(path: str) -> Optional[str]:
    """The env_id in the .json beside an experts .npz; None where there is no readable one."""
    env_id = _read_json_object(os.path.splitext(path)[0] + ".json").get("env_id")
    return env_id if isinstance(env_id, str) else None


def load_expert_mean_return(path: str, env_id: Optional[str] = None, obs_dim: Optional[int] = None, act_dim: Optional[int] = None) -> float:
    """R_e from an experts .json sidecar (its expert_mean_return) or, for an .npz, the mean episode return.

    The data beside a .json is checked too, and both are checked against the env when one is given."""
    if not os.path.exists(path):
        raise InputError(f"{path}: experts file not found")
    if not path.endswith(".json"):
        return float(load_experts(path, obs_dim, act_dim, env_id)["episode_returns"].mean())
    try:
        with open(path) as file:
            meta = json.load(file)
        value = float(meta["expert_mean_return"])
    except KeyError:
        raise InputError(f"{path}: experts json lacks expert_mean_return") from None
    except (OSError, ValueError, TypeError, UnicodeDecodeError, RecursionError) as error:
        raise InputError(f"{path}: cannot read experts json ({type(error).__name__})") from None
    if not math.isfinite(value):
        raise InputError(f"{path}: expert_mean_return is not finite")
    if env_id is not None and meta.get("env_id", env_id) != env_id:
        raise InputError(f"{path}: experts were made for {meta['env_id']}, not {env_id}")
    data_path = path[: -len(".json")] + ".npz"
    if os.path.exists(data_path):
        data_mean = float(load_experts(data_path, obs_dim, act_dim)["episode_returns"].mean())  # this json's env is checked above
        if not math.isclose(value, data_mean, rel_tol=1e-6, abs_tol=1e-6):
            raise InputError(f"{path}: expert_mean_return {value:.6g} is not the mean episode return {data_mean:.6g} of {data_path}")
    return value


# ---------------------------------------------------------------------------------------------------
# Test protocol: N deterministic episodes on environments seeded apart from training.
# ---------------------------------------------------------------------------------------------------

SEED_STREAMS = ("reseed", "test", "controller")  # [choice] one SeedSequence child per use of randomness


def derived_seeds(seed: int, stream: str, count: int) -> list[int]:
    """The first `count` seeds of one stream of `SeedSequence(seed)`: the env reseeds, the test episodes
    or the controller's scoring noise (docs/algorithm.md §8). Runs with different seeds share none of them, and a
    stream's first n seeds are the same whatever the count, so a 20-episode test is the 100's first 20."""
    child = np.random.SeedSequence(seed).spawn(len(SEED_STREAMS))[SEED_STREAMS.index(stream)]
    return [int(value) for value in child.generate_state(count)]


def run_test_episodes(policy: Callable[[np.ndarray], np.ndarray], env_id: str, seed: int, episodes: int = 100) -> list[float]:
    """Returns of `episodes` episodes of `policy` (obs -> action), reset with the seed's test stream."""
    env = make_checked_env(env_id)
    returns = []
    for episode_seed in derived_seeds(seed, "test", episodes):
        obs, _ = env.reset(seed=episode_seed)
        episode_return, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            episode_return += float(reward)
            done = terminated or truncated
        returns.append(episode_return)
    env.close()
    return returns


def deterministic_policy(actor_state: dict, device: str = "cpu") -> Callable[[np.ndarray], np.ndarray]:
    """Rebuild a = tanh(mean(s)) * scale + bias from an actor's state_dict, without its class.

    The contract every script's Actor keeps: a ReLU MLP `trunk.<i>` of Linear layers, a `mean` head,
    and `action_scale` / `action_bias` buffers. An actor with one input more than the observation is a
    GAIL script's, whose last input is the absorbing-state indicator: 0 for every real state."""
    import torch

    layer_ids = sorted({int(key.split(".")[1]) for key in actor_state if key.startswith("trunk.") and key.endswith(".weight")})
    layers = [(actor_state[f"trunk.{i}.weight"].to(device), actor_state[f"trunk.{i}.bias"].to(device)) for i in layer_ids]
    layers.append((actor_state["mean.weight"].to(device), actor_state["mean.bias"].to(device)))
    scale, bias = actor_state["action_scale"].to(device), actor_state["action_bias"].to(device)

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(obs, dtype=torch.float32, device=device)
        if x.shape[-1] == layers[0][0].shape[1] - 1:
            x = torch.cat([x, x.new_zeros(*x.shape[:-1], 1)], -1)
        for index, (weight, layer_bias) in enumerate(layers):
            x = torch.nn.functional.linear(x, weight, layer_bias)
            if index < len(layers) - 1:
                x = torch.relu(x)
        return (torch.tanh(x) * scale + bias).cpu().numpy()

    return policy


def test_report(returns: Sequence[float], expert_mean_return: float) -> dict:
    """The numbers every eval.json holds."""
    mean_return = float(np.mean(returns))
    return {
        "expert_surpassing_rate": expert_surpassing_rate(returns, expert_mean_return),
        "normalized_return": normalized_return(mean_return, expert_mean_return),
        "mean_return": mean_return,
        "reward_sd": reward_sd(returns),
        "expert_mean_return": float(expert_mean_return),
        "episodes": len(returns),
        "returns": [float(r) for r in returns],
    }


def expert_policy_report(expert_path: str, expert_mean_return: float) -> Optional[dict]:
    """The expert policy's own test, the yardstick for P_E: `<experts stem>/eval.json`, which
    `evaluate.py --checkpoint <stem>/model.pt` writes for a shipped actor. None where there is none,
    or where it was measured against another R_e. Top-k selection puts R_e above most of the expert's
    own episodes, so a perfect copy of the expert scores this P_E, not 50 %."""
    found = _read_json_object(os.path.join(os.path.splitext(expert_path)[0], "eval.json"))
    try:
        returns = [float(r) for r in found["returns"]]
        same_threshold = math.isclose(float(found["expert_mean_return"]), expert_mean_return, rel_tol=1e-6, abs_tol=1e-6)
    except (KeyError, TypeError, ValueError):
        return None
    if not (returns and same_threshold and all(math.isfinite(r) for r in returns)):
        return None
    return {"seed": found.get("seed"), **test_report(returns, expert_mean_return)}


def format_report(report: dict) -> str:
    return (
        f"P_E {report['expert_surpassing_rate']:.1f}% | normalised return {report['normalized_return']:.3f} | "
        f"mean return {report['mean_return']:.1f} | reward SD {report['reward_sd']:.1f} | "
        f"expert mean {report['expert_mean_return']:.1f} | {report['episodes']} episodes"
    )


def write_json_atomic(path: str, payload: dict) -> None:
    tmp_path = f"{path}.tmp"
    with open(tmp_path, "w") as file:
        json.dump(payload, file, indent=2)
    os.replace(tmp_path, path)


# ---------------------------------------------------------------------------------------------------
# `python evaluate.py report`: the paper's tables and plots from a folder of runs, mu +- sigma over seeds.
# ---------------------------------------------------------------------------------------------------


@dataclass
class ReportArgs:
    runs: str
    """a folder holding runs (a sweep's results folder, or any folder with runs/<run_name>/ inside)"""
    out: str
    """where the tables (markdown and CSV) and the plots (PNG) go"""
    window: int = 20
    """W for the convergence episode and the smoothing of the reward curves"""


def read_run(run_dir: str) -> dict:
    """A run's config, training episodes and test returns. Raises InputError saying what is missing."""
    try:
        with open(os.path.join(run_dir, "config.json")) as file:
            config = json.load(file)
        env_id, name, seed = config["env_id"], config["exp_name"], int(config["seed"])
        if not (isinstance(env_id, str) and isinstance(name, str)):
            raise TypeError("env_id and exp_name must be strings")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise InputError(f"{run_dir}: unreadable config.json ({type(error).__name__}: {error})") from None
    alpha = config.get("alpha")
    alpha = alpha if isinstance(alpha, (int, float)) and not isinstance(alpha, bool) and math.isfinite(alpha) else None
    try:
        with open(os.path.join(run_dir, "episodes.csv"), newline="") as file:
            rows = list(csv.DictReader(file))
        steps = [int(row["global_step"]) for row in rows]
        returns = [float(row["return"]) for row in rows]
        weights = [float(row["exploration_weight"]) for row in rows]
    except (OSError, ValueError, KeyError, TypeError, csv.Error) as error:
        raise InputError(f"{run_dir}: unreadable episodes.csv ({type(error).__name__}: {error})") from None
    eval_path = os.path.join(run_dir, "eval.json")
    if not os.path.exists(eval_path):
        raise InputError(f"{run_dir}: no eval.json (unfinished, or run with --eval-episodes 0)")
    try:
        with open(eval_path) as file:
            report = json.load(file)
        test_returns, expert_mean = [float(r) for r in report["returns"]], float(report["expert_mean_return"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise InputError(f"{eval_path}: unreadable ({type(error).__name__}: {error})") from None
    if not test_returns:
        raise InputError(f"{eval_path}: holds no test returns")
    if not all(math.isfinite(value) for value in [*returns, *test_returns, expert_mean]):
        raise InputError(f"{run_dir}: holds a NaN or inf return (in episodes.csv or eval.json)")
    expert_policy = report.get("expert_policy")
    try:  # the expert actor's own test, the yardstick row; optional
        expert_policy_returns = [float(r) for r in expert_policy["returns"]] if isinstance(expert_policy, dict) else []
    except (KeyError, TypeError, ValueError):
        expert_policy_returns = []
    eval_steps, eval_returns = [], []
    evals_path = os.path.join(run_dir, "evals.csv")
    if os.path.exists(evals_path):  # the periodic tests of --eval-every; optional
        try:
            with open(evals_path, newline="") as file:
                eval_rows = list(csv.DictReader(file))
            eval_steps = [int(row["global_step"]) for row in eval_rows]
            eval_returns = [float(row["mean_return"]) for row in eval_rows]
        except (OSError, ValueError, KeyError, TypeError, csv.Error) as error:
            raise InputError(f"{evals_path}: unreadable ({type(error).__name__}: {error})") from None
    return {"dir": run_dir, "env_id": env_id, "config": name, "seed": seed, "alpha": alpha,
            "steps": steps, "returns": returns, "weights": weights, "test_returns": test_returns,
            "expert_mean_return": expert_mean, "eval_steps": eval_steps, "eval_returns": eval_returns,
            "expert_policy_returns": [r for r in expert_policy_returns if math.isfinite(r)]}  # fmt: skip


def collect_runs(root: str) -> tuple[list[dict], list[str]]:
    """Every run under `root` (a folder with config.json), and one line per run that was skipped."""
    if not os.path.isdir(root):
        raise InputError(f"--runs {root}: not a folder")
    run_dirs = sorted(os.path.dirname(path) for path in glob.glob(os.path.join(root, "**", "config.json"), recursive=True))
    run_dirs = [d for d in run_dirs if os.path.exists(os.path.join(d, "episodes.csv"))]
    if not run_dirs:
        raise InputError(f"--runs {root}: no runs found (a run is a folder with config.json and episodes.csv)")
    runs, skipped = [], []
    for run_dir in run_dirs:
        try:
            runs.append(read_run(run_dir))
        except InputError as error:
            skipped.append(str(error))
    if not runs:
        raise InputError(f"--runs {root}: none of the {len(run_dirs)} runs can be reported: {skipped[0]}")
    return runs, skipped


def summarize(runs: list[dict], window: int) -> list[dict]:
    """One row per (env, configuration): mu and sigma over seeds, recomputed from the raw returns."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for run in runs:
        groups.setdefault((run["env_id"], run["config"]), []).append(run)
    rows = []
    for (env_id, name), group in sorted(groups.items()):
        per_seed = {
            "mean_return": [float(np.mean(r["test_returns"])) for r in group],
            "expert_surpassing_rate": [expert_surpassing_rate(r["test_returns"], r["expert_mean_return"]) for r in group],
            "normalized_return": [normalized_return(float(np.mean(r["test_returns"])), r["expert_mean_return"]) for r in group],
            "reward_sd": [reward_sd(r["test_returns"]) for r in group],
        }
        converged = [c for c in (convergence_episode(r["returns"], window) for r in group) if c is not None]
        row = {"env_id": env_id, "config": name, "n": len(group), "seeds": sorted(r["seed"] for r in group),
               "alpha": group[0]["alpha"], "expert_mean_return": group[0]["expert_mean_return"]}  # fmt: skip
        for key, values in per_seed.items():
            row[key], row[f"{key}_sd"] = mean_and_sd(values)
        row["convergence_episode"], row["convergence_episode_sd"] = mean_and_sd(converged) if converged else (None, None)
        row["n_converged"] = len(converged)
        rows.append(row)
    for env_id in sorted({run["env_id"] for run in runs}):  # the yardstick: the expert policy's own test
        run = next((r for r in runs if r["env_id"] == env_id and r["expert_policy_returns"]), None)
        if run is None:
            continue
        returns, expert_mean = run["expert_policy_returns"], run["expert_mean_return"]
        row = {"env_id": env_id, "config": EXPERT_POLICY_ROW, "n": 1, "seeds": [], "alpha": None, "expert_mean_return": expert_mean,
               "convergence_episode": None, "convergence_episode_sd": None, "n_converged": 0}  # fmt: skip
        for key, value in (("mean_return", float(np.mean(returns))), ("expert_surpassing_rate", expert_surpassing_rate(returns, expert_mean)),
                           ("normalized_return", normalized_return(float(np.mean(returns)), expert_mean)), ("reward_sd", reward_sd(returns))):  # fmt: skip
            row[key], row[f"{key}_sd"] = value, 0.0
        rows.append(row)
    return rows


EXPERT_POLICY_ROW = "expert policy"


def _pm(mean, sd, digits=1) -> str:
    return "-" if mean is None else f"{mean:.{digits}f} ± {sd:.{digits}f}"


def write_tables(rows: list[dict], out: str) -> list[str]:
    written = []
    # Table III's columns for every (env, configuration)
    columns = ["env_id", "config", "n", "mean_return", "mean_return_sd", "expert_surpassing_rate", "expert_surpassing_rate_sd",
               "normalized_return", "normalized_return_sd", "reward_sd", "reward_sd_sd", "convergence_episode",
               "convergence_episode_sd", "n_converged", "expert_mean_return"]  # fmt: skip
    with open(os.path.join(out, "summary.csv"), "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| env | configuration | n | mean test reward | P_E (%) | normalised return | reward SD | convergence episode |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        convergence = _pm(r["convergence_episode"], r["convergence_episode_sd"], 0) + f" ({r['n_converged']}/{r['n']})"
        lines.append(f"| {r['env_id']} | {r['config']} | {r['n']} | {_pm(r['mean_return'], r['mean_return_sd'])} | "
                     f"{_pm(r['expert_surpassing_rate'], r['expert_surpassing_rate_sd'])} | "
                     f"{_pm(r['normalized_return'], r['normalized_return_sd'], 3)} | {_pm(r['reward_sd'], r['reward_sd_sd'])} | "
                     f"{convergence} |")  # fmt: skip
    written += _write_markdown(out, "summary.md", "Test results, μ ± σ over seeds (Table III's columns)", lines)
    # Table II: P_E per env and configuration
    envs, configs = sorted({r["env_id"] for r in rows}), list(dict.fromkeys(r["config"] for r in rows))
    cell = {(r["env_id"], r["config"]): r for r in rows}
    lines = ["| env | " + " | ".join(configs) + " |", "|---|" + "---|" * len(configs)]
    csv_rows = [["env_id", *[f"{c}_{k}" for c in configs for k in ("P_E", "P_E_sd", "n")]]]
    for env_id in envs:
        found = [cell.get((env_id, c)) for c in configs]
        lines.append(f"| {env_id} | " + " | ".join(
            "-" if r is None else f"{_pm(r['expert_surpassing_rate'], r['expert_surpassing_rate_sd'])} (n={r['n']})" for r in found) + " |")  # fmt: skip
        csv_rows.append([env_id, *[v for r in found for v in ((None, None, 0) if r is None else
                                                                (r["expert_surpassing_rate"], r["expert_surpassing_rate_sd"], r["n"]))]])  # fmt: skip
    with open(os.path.join(out, "table2_expert_surpassing.csv"), "w", newline="") as file:
        csv.writer(file).writerows(csv_rows)
    written += _write_markdown(out, "table2_expert_surpassing.md", "Expert-surpassing rate P_E (%), μ ± σ over seeds (Table II)", lines)
    return written + ["summary.csv", "table2_expert_surpassing.csv"]


def _write_markdown(out: str, name: str, title: str, lines: list[str]) -> list[str]:
    with open(os.path.join(out, name), "w") as file:
        file.write(f"# {title}\n\n" + "\n".join(lines) + "\n")
    return [name]


def _smoothed(values, window: int) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.size < window:
        return values
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    head = cumulative[1:window] / np.arange(1, window)  # growing window until W episodes exist
    return np.concatenate([head, (cumulative[window:] - cumulative[:-window]) / window])


def plot_report(runs: list[dict], rows: list[dict], out: str, window: int) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = sorted({r["env_id"] for r in runs})
    configs = list(dict.fromkeys(r["config"] for r in rows))
    colors = {name: plt.get_cmap("tab10")(i % 10) for i, name in enumerate(configs)}
    written = []

    def panels(title):
        figure, axes = plt.subplots(1, len(envs), figsize=(max(7.0, 4.5 * len(envs)), 3.6), squeeze=False)
        figure.suptitle(title)
        return figure, axes[0]

    def save(figure, name):
        figure.tight_layout()
        figure.savefig(os.path.join(out, name), dpi=110)
        plt.close(figure)
        written.append(name)

    def expert_line(axis, env_id):
        expert = next(r["expert_mean_return"] for r in runs if r["env_id"] == env_id)
        axis.axhline(expert, color="black", linestyle="--", linewidth=1, label="expert mean")
        low, high = axis.get_ylim()  # autoscaling can put the expert line on the frame itself
        axis.set_ylim(low, max(high, expert + 0.05 * (high - low)))

    # training reward curves: mean +- SD over seeds against the training episode
    figure, axes = panels(f"Training return (trailing mean of {window} episodes), mean ± SD over seeds")
    for axis, env_id in zip(axes, envs):
        for config in configs:
            series = [r["returns"] for r in runs if r["env_id"] == env_id and r["config"] == config and r["returns"]]
            if not series:
                continue
            length = min(len(s) for s in series)
            curves = np.stack([_smoothed(s, window)[:length] for s in series])
            episodes = np.arange(1, length + 1)
            axis.plot(episodes, curves.mean(0), color=colors[config], label=f"{config} (n={len(series)})")
            axis.fill_between(episodes, curves.mean(0) - curves.std(0), curves.mean(0) + curves.std(0), color=colors[config], alpha=0.2)
        expert_line(axis, env_id)
        axis.set(title=env_id, xlabel="episode", ylabel="episodic return")
        axis.legend(fontsize=7)
    save(figure, "reward_curves.png")

    # the periodic test return and w against env steps: mean +- SD over seeds, on the steps all seeds reached
    for keys, name, title, ylabel in ((("eval_steps", "eval_returns"), "test_return.png", "Deterministic test return (--eval-every)", "test return"),
                                      (("steps", "weights"), "exploration_weight.png", "Exploration weight w", "w")):  # fmt: skip
        if not any(r[keys[0]] for r in runs):
            continue
        figure, axes = panels(f"{title} against env steps, mean ± SD over seeds")
        for axis, env_id in zip(axes, envs):
            for config in configs:
                series = [(np.asarray(r[keys[0]], dtype=np.float64), np.asarray(r[keys[1]], dtype=np.float64))
                          for r in runs if r["env_id"] == env_id and r["config"] == config and r[keys[0]]]  # fmt: skip
                if not series:
                    continue
                end = min(x[-1] for x, _ in series)
                grid = np.unique(np.concatenate([x[x <= end] for x, _ in series]))
                if grid.size > 400:
                    grid = np.linspace(grid[0], end, 400)
                curves = np.stack([np.interp(grid, x, y) for x, y in series])
                axis.plot(grid, curves.mean(0), color=colors[config], marker="o" if grid.size < 30 else None, markersize=3,
                          label=f"{config} (n={len(series)})")  # fmt: skip
                axis.fill_between(grid, curves.mean(0) - curves.std(0), curves.mean(0) + curves.std(0), color=colors[config], alpha=0.2)
            if keys[1] == "eval_returns":
                expert_line(axis, env_id)
            axis.set(title=env_id, xlabel="env steps", ylabel=ylabel)
            axis.legend(fontsize=7)
        save(figure, name)

    # P_E against alpha, where a configuration family varies alpha
    by_alpha = [r for r in rows if r["alpha"] is not None]
    if len({r["alpha"] for r in by_alpha}) > 1:
        figure, axes = panels("Expert-surpassing rate against α, mean ± SD over seeds")
        for axis, env_id in zip(axes, envs):
            points = sorted((r["alpha"], r["expert_surpassing_rate"], r["expert_surpassing_rate_sd"]) for r in by_alpha
                            if r["env_id"] == env_id and r["alpha"] > 0)  # fmt: skip
            if points:
                alphas, means, sds = map(np.array, zip(*points))
                axis.errorbar(alphas, means, yerr=sds, marker="o", capsize=3)
            axis.set(title=env_id, xlabel="α", ylabel="P_E (%)", xscale="log", ylim=(0, 100))
        save(figure, "pe_vs_alpha.png")

    # the ablation: P_E and the normalised return per configuration
    figure, axes = plt.subplots(2, len(envs), figsize=(max(5.0, 4.5 * len(envs)), 6.4), squeeze=False)
    figure.suptitle("Configurations compared, mean ± SD over seeds")
    for column, env_id in enumerate(envs):
        present = [r for r in rows if r["env_id"] == env_id]
        for row_index, (key, label) in enumerate((("expert_surpassing_rate", "P_E (%)"), ("normalized_return", "test mean / expert mean"))):
            axis = axes[row_index][column]
            axis.bar(range(len(present)), [r[key] for r in present], yerr=[r[f"{key}_sd"] for r in present], capsize=3,
                     color=[colors[r["config"]] for r in present])  # fmt: skip
            axis.set_xticks(range(len(present)), [r["config"] for r in present], rotation=30, ha="right", fontsize=7)
            axis.set(title=env_id if row_index == 0 else "", ylabel=label)
            if row_index == 0:
                axis.set_ylim(0, 100)
    save(figure, "ablation.png")
    return written


def report(args: ReportArgs) -> tuple[list[str], list[str]]:
    if args.window < 1:
        raise InputError("--window must be >= 1")
    runs, skipped = collect_runs(args.runs)
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as error:
        raise InputError(f"--out {args.out}: cannot make the folder ({error.strerror or error})") from None
    rows = summarize(runs, args.window)
    written = write_tables(rows, args.out) + plot_report(runs, rows, args.out, args.window)
    return written, skipped


@dataclass
class Args:
    checkpoint: str
    """a model.pt written by any script of this project (it must hold `actor` and `args`)"""
    experts: str
    """the experts .json (or .npz) whose mean return R_e is the threshold for P_E"""
    episodes: int = 100
    """number of deterministic test episodes N"""
    seed: Optional[int] = None
    """the test episodes' seeds come from this seed's test stream; default: the seed the checkpoint was trained with"""
    env_id: Optional[str] = None
    """default: the env the checkpoint was trained on"""


def evaluate_checkpoint(args: Args) -> dict:
    import torch

    if args.episodes < 1:
        raise InputError("--episodes must be >= 1")
    if not os.path.exists(args.checkpoint):
        raise InputError(f"{args.checkpoint}: checkpoint not found")
    try:
        checkpoint = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
        actor_state, run_args = checkpoint["actor"], checkpoint["args"]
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
    try:
        fits = actor_state["mean.weight"].shape[0] == act_dim and actor_state["trunk.0.weight"].shape[1] in (obs_dim, obs_dim + 1)
        policy = deterministic_policy(actor_state)
        action = policy(np.zeros(obs_dim, dtype=np.float32)) if fits else None  # one dry pass
    except Exception as error:  # missing keys, odd layer names, shapes or dtypes that do not chain
        raise InputError(f"{args.checkpoint}: the actor is not this project's (trunk.<i>, mean, action_scale, action_bias): "
                         f"{type(error).__name__}: {error}") from None  # fmt: skip
    if not fits or np.shape(action) != (act_dim,):
        raise InputError(f"{args.checkpoint}: the actor does not fit {env_id}'s spaces")
    if not np.all(np.isfinite(action)):
        raise InputError(f"{args.checkpoint}: the actor's actions are not finite (NaN or inf in its weights?)")
    returns = run_test_episodes(policy, env_id, seed, args.episodes)
    if not np.all(np.isfinite(returns)):
        raise InputError(f"{args.checkpoint}: the actor's test returns are not finite")
    report = {"env_id": env_id, "checkpoint": args.checkpoint, "experts": args.experts, "seed": seed}
    report.update(test_report(returns, expert_mean_return))
    eval_path = os.path.join(os.path.dirname(os.path.abspath(args.checkpoint)), "eval.json")
    report.update(_training_facts(eval_path))
    write_json_atomic(eval_path, report)
    return report


def _training_facts(eval_path: str) -> dict:
    """What a training run's own eval.json says about training (its name, its convergence episode), kept
    when evaluate.py rewrites the file, so that a re-evaluation loses nothing the report needs."""
    previous = _read_json_object(eval_path)
    return {key: previous[key] for key in ("run_name", "convergence_episode") if key in previous}


def main(argv: Optional[list[str]] = None) -> None:
    import tyro

    argv = sys.argv[1:] if argv is None else argv
    try:
        if argv[:1] == ["report"]:
            report_args = tyro.cli(ReportArgs, args=argv[1:], prog="evaluate.py report")
            written, skipped = report(report_args)
            for line in skipped:
                print(f"skipped: {line}")
            print(f"wrote {len(written)} files to {report_args.out}: {', '.join(written)}; {len(skipped)} run(s) skipped")
        else:
            print(format_report(evaluate_checkpoint(tyro.cli(Args, args=argv))))
    except InputError as error:
        fail(str(error))


if __name__ == "__main__":
    main()
