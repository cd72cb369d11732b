"""The expert-data contract (docs/algorithm.md §1): `<env-id>.npz` with a `<env-id>.json` sidecar.

The reader (`load_experts`) and the writer (`save_experts`) live here together with the key list, so
the format is defined in one place. Files from other tools are accepted where they hold enough to
derive the contract's arrays."""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass
from typing import Optional

import numpy as np

from common.files import InputError, read_json_object, save_npz, write_json_atomic


EXPERT_KEYS = (
    "observations",
    "actions",
    "next_observations",
    "terminations",
    "episode_returns",
    "episode_lengths",
    "episode_starts",
)


OTHER_TOOLS_KEYS = ("rewards", "terminals", "timeouts", "truncations")  # per-step arrays other tools write
# other tools' names for the same arrays: Stable-Baselines 2's ExpertDataset (obs, actions, rewards,
# episode_returns, episode_starts) and imitation's flattened transitions (obs, acts, next_obs, dones, rews)
KEY_ALIASES = {"obs": "observations", "acts": "actions", "next_obs": "next_observations", "rews": "rewards"}
CONVENTIONS = ("this project's (observations, actions, next_observations, terminations, episode_returns, episode_lengths, "
               "episode_starts), D4RL's (observations, actions, rewards, terminals, timeouts), Stable-Baselines' (obs, actions, "
               "rewards, episode_starts), imitation's (obs, acts, next_obs, dones) or a Minari dataset")


def rename_other_tools_keys(path: str, raw: dict[str, np.ndarray]) -> None:
    """Other tools' key names to the contract's. imitation's `dones` marks a trajectory's true end only (a
    truncated one has none), so there an episode also ends where next_obs is not the next row's obs."""
    for alias, key in KEY_ALIASES.items():
        if alias in raw and key not in raw:
            raw[key] = raw.pop(alias)
    if "dones" in raw and "terminations" not in raw:
        raw["terminations"] = raw.pop("dones")
        obs, next_obs = raw.get("observations"), raw.get("next_observations")
        if obs is not None and next_obs is not None and obs.shape == next_obs.shape and obs.ndim == 2 and len(obs) > 0:
            terminal = raw["terminations"].reshape(-1).astype(bool)
            ends = np.append(np.any(next_obs[:-1] != obs[1:], axis=1), True)  # the last transition ends the last trajectory
            raw["truncations"] = ends & ~terminal


def derive_next_observations(path: str, raw: dict[str, np.ndarray]) -> None:
    """Where a file has no next_observations (D4RL, Stable-Baselines): s' = the next row's s within each
    episode. An episode's last step, whose s' the file does not hold, repeats its s; the imitators read
    the experts' (s, a) pairs only, never their s'."""
    obs, starts = raw["observations"], raw["episode_starts"].reshape(-1).astype(np.int64)
    next_obs = np.concatenate([obs[1:], obs[-1:]])
    last_steps = np.append(starts[1:], len(obs)) - 1
    next_obs[last_steps] = obs[last_steps]
    raw["next_observations"] = next_obs
    print(f"note: {path}: no next_observations; derived within each episode (the last step of each repeats its observation)", file=sys.stderr)


def derive_episode_arrays(path: str, raw: dict[str, np.ndarray]) -> None:
    """Fill in what the field's other conventions determine:
    - `episode_starts` as a per-step boolean mask (Stable-Baselines3) becomes the start indices;
    - per-step ends, Minari's `terminations`/`truncations` or D4RL's `terminals`/`timeouts`, give the
      episode boundaries (and D4RL's `terminals` the terminations);
    - `episode_starts` and `episode_lengths` give each other;
    - per-step `rewards` give `episode_returns`."""
    observations = raw.get("observations")
    num_transitions = observations.shape[0] if observations is not None and observations.ndim > 0 else None
    if "terminations" not in raw and "terminals" in raw:
        raw["terminations"] = raw["terminals"]
    starts = raw.get("episode_starts")
    if starts is not None and num_transitions and starts.reshape(-1).shape[0] == num_transitions > 1:
        mask = starts.reshape(-1)
        if mask.dtype == np.bool_ or (np.isin(mask, (0, 1)).all() and mask[0] == 1):  # index arrays start at 0
            raw["episode_starts"] = np.flatnonzero(mask)  # a per-step mask (SB3): True where an episode starts
    if "episode_starts" not in raw and "episode_lengths" not in raw and num_transitions:
        ends = [raw[key].reshape(-1) for key in ("terminations", "truncations", "terminals", "timeouts") if key in raw]
        if "truncations" in raw or "timeouts" in raw:  # terminations alone cannot tell where a truncated episode ends
            if any(end.shape[0] != num_transitions for end in ends):
                raise InputError(f"{path}: per-step terminations/truncations do not fit the {num_transitions} transitions")
            done = np.logical_or.reduce([end.astype(bool) for end in ends])
            if not done[-1]:
                done = drop_unfinished_tail(path, raw, done, num_transitions)
                num_transitions = done.shape[0]
            raw["episode_starts"] = np.concatenate([[0], np.flatnonzero(done[:-1]) + 1])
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


def drop_unfinished_tail(path: str, raw: dict[str, np.ndarray], done: np.ndarray, num_transitions: int) -> np.ndarray:
    """A file cut off mid-episode (D4RL's last episode often has no end flag): the steps after the last
    end are no whole episode, and their return would enter R_e, so they are dropped, with a note."""
    ends = np.flatnonzero(done)
    if ends.size == 0:
        raise InputError(f"{path}: no step of its {num_transitions} ends an episode (terminations/truncations, or terminals/timeouts)")
    keep = int(ends[-1]) + 1
    print(f"note: {path}: its last {num_transitions - keep} step(s) end no episode; that unfinished episode is dropped", file=sys.stderr)
    for key, value in raw.items():
        if value.ndim > 0 and value.shape[0] == num_transitions:
            raw[key] = value[:keep]
    return done[:keep]


def load_experts(path: str, obs_dim: Optional[int] = None, act_dim: Optional[int] = None, env_id: Optional[str] = None,
                 action_bounds: Optional[tuple] = None) -> dict[str, np.ndarray]:  # fmt: skip
    """Load and check an experts .npz. Raises InputError naming the file and the problem.

    With env_id, a sidecar .json beside the file that names another environment is refused: Walker2d
    and HalfCheetah, for one, share their spaces, so the shapes alone would not catch the mix-up.

    Files from other tools are accepted as long as they hold the seven arrays with consistent
    shapes, or enough to derive the missing ones: episode_starts from episode_lengths or the other way
    round, and episode_returns from per-step `rewards`. Dtypes are converted (float32 for data, int64
    episode indices)."""
    if not os.path.exists(path):
        raise InputError(f"{path}: experts file not found")
    wanted = (*EXPERT_KEYS, *OTHER_TOOLS_KEYS, *KEY_ALIASES, "dones")
    raw, found = (_read_hdf5 if _file_head(path).startswith(HDF5_MAGIC) else _read_npz)(path, wanted)
    if not {"observations", "obs"} & set(raw) or not {"actions", "acts"} & set(raw):
        raise InputError(f"{path}: no observations and actions under any known names; its keys are {', '.join(found) or 'none'}, "
                         f"and the conventions read are {CONVENTIONS}")
    for key, value in raw.items():
        if not (np.issubdtype(value.dtype, np.number) or value.dtype == np.bool_) or np.iscomplexobj(value):
            raise InputError(f"{path}: {key} has non-real dtype {value.dtype}")
    return check_experts(path, raw, obs_dim, act_dim, env_id, action_bounds)


def _read_hdf5(path: str, wanted: tuple[str, ...]) -> tuple[dict[str, np.ndarray], list[str]]:
    """A D4RL-style .hdf5 file: its wanted top-level datasets, read with h5py, and all its top-level names."""
    try:
        import h5py
    except ImportError:
        raise InputError(f"{path}: an HDF5 file (D4RL's format) needs the optional h5py package: {MINARI_INSTALL}") from None
    try:
        with h5py.File(path, "r") as file:
            raw = {key: np.asarray(file[key]) for key in wanted if key in file and isinstance(file[key], h5py.Dataset)}
            return raw, sorted(file)
    except OSError as error:
        raise InputError(f"{path}: cannot read the HDF5 file ({error})") from None


def _read_npz(path: str, wanted: tuple[str, ...]) -> tuple[dict[str, np.ndarray], list[str]]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {key: np.asarray(npz[key]) for key in wanted if key in npz.files}, sorted(npz.files)
    except Exception as error:  # zip, pickle or header errors: the file is not a readable npz
        hint = _format_hint(path)  # what the file is, where its first bytes say; else numpy's own reason
        raise InputError(f"{path}: cannot read experts file{hint or f' ({type(error).__name__}: {error})'}") from None


HDF5_MAGIC = b"\x89HDF"


def _file_head(path: str) -> bytes:
    try:
        with open(path, "rb") as file:
            return file.read(8)
    except OSError:
        return b""


def _format_hint(path: str) -> str:
    """What an unreadable experts file is, from its first bytes, where another format is recognised."""
    head = _file_head(path)
    if os.path.isfile(path) and os.path.getsize(path) == 0:
        return ": the file is empty"
    formats = {b"\x93NUMPY": "a single .npy array, not an .npz of named arrays", HDF5_MAGIC: "an HDF5 file (D4RL or Minari's data file), not an .npz",
               b"\x80": "a pickle, which is not read for safety; save the arrays with numpy.savez"}  # fmt: skip
    for magic, name in formats.items():
        if head.startswith(magic):
            return f": it is {name}"
    if head and not head.startswith(b"PK"):  # an .npz is a zip archive
        return ": it is neither an .npz (a zip of named arrays) nor an HDF5 file"
    return ""


def check_experts(path: str, raw: dict[str, np.ndarray], obs_dim: Optional[int] = None, act_dim: Optional[int] = None,
                  env_id: Optional[str] = None, action_bounds: Optional[tuple] = None) -> dict[str, np.ndarray]:  # fmt: skip
    """The contract's arrays from raw ones, derived where other conventions give them, converted and checked."""
    rename_other_tools_keys(path, raw)
    if "terminations" not in raw and "terminals" not in raw and "episode_starts" in raw:  # Stable-Baselines' files have none
        raw["terminations"] = np.zeros(len(raw["observations"]), dtype=bool)
        print(f"note: {path}: no per-step termination flags; every episode is taken to end at a time limit", file=sys.stderr)
    derive_episode_arrays(path, raw)
    if "next_observations" not in raw and "episode_starts" in raw and "episode_lengths" in raw:
        derive_next_observations(path, raw)
    missing = [key for key in EXPERT_KEYS if key not in raw]
    if "episode_starts" in missing or "episode_lengths" in missing:
        raise InputError(f"{path}: experts file has no episode boundaries: give episode_starts or episode_lengths, or per-step "
                         f"terminations and truncations (D4RL: terminals and timeouts)")  # fmt: skip
    if "episode_returns" in missing:
        raise InputError(f"{path}: no episode returns: give episode_returns, or per-step rewards (imitation: rews) to derive them; "
                         f"R_e and P_E are measured against them")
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
    if num_transitions < 2:  # D's input statistics need two samples at least
        raise InputError(f"{path}: experts file holds {num_transitions} transition(s); it needs at least 2")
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
    if np.any(lengths < 1):
        raise InputError(f"{path}: episode_lengths holds {int(np.sum(lengths < 1))} episode(s) shorter than 1 step")
    if lengths.sum() != num_transitions:
        raise InputError(f"{path}: episode_lengths sum to {lengths.sum()}, not the {num_transitions} transitions")
    if not np.array_equal(starts, np.concatenate([[0], np.cumsum(lengths)[:-1]])):
        raise InputError(f"{path}: episode_starts do not match episode_lengths")
    for key, value in data.items():
        if not np.all(np.isfinite(value)):
            raise InputError(f"{path}: {key} holds NaN or inf")
    if not np.all((data["terminations"] == 0) | (data["terminations"] == 1)):
        raise InputError(f"{path}: terminations must be 0 or 1 (or booleans)")
    last_steps = np.zeros(num_transitions, dtype=bool)
    last_steps[starts + lengths - 1] = True
    mid_episode = np.flatnonzero((data["terminations"] == 1) & ~last_steps)  # an absorbing state would follow a step the episode goes on from
    if mid_episode.size:
        raise InputError(f"{path}: transition {int(mid_episode[0])} terminates, but it is not the last step of its episode")
    if obs_dim is not None and observations.shape[1] != obs_dim:
        raise InputError(f"{path}: observations have dimension {observations.shape[1]}, the environment's have {obs_dim}")
    if act_dim is not None and actions.shape[1] != act_dim:
        raise InputError(f"{path}: actions have dimension {actions.shape[1]}, the environment's have {act_dim}")
    if action_bounds is not None:
        data["actions"] = _clip_to_bounds(path, actions, *action_bounds)
    sidecar_path = os.path.splitext(path)[0] + ".json"
    sidecar = read_json_object(sidecar_path)
    sidecar_env = sidecar.get("env_id") if isinstance(sidecar.get("env_id"), str) else None
    if env_id is not None and sidecar_env not in (None, env_id):
        raise InputError(f"{path}: experts were made for {sidecar_env} (its .json says so), not {env_id}")
    sidecar_mean, data_mean = sidecar.get("expert_mean_return"), float(data["episode_returns"].mean())
    if isinstance(sidecar_mean, (int, float)) and not math.isclose(sidecar_mean, data_mean, rel_tol=1e-6, abs_tol=1e-6):
        raise InputError(f"{sidecar_path}: expert_mean_return {sidecar_mean:.6g} is not the mean episode return {data_mean:.6g} of {path}")
    return data


def _clip_to_bounds(path: str, actions: np.ndarray, low, high) -> np.ndarray:
    """Expert actions beyond the action bounds (a tool that stores its policy's unclipped samples) are
    clipped to them, as the environment clipped them when it stepped; a note says how many."""
    low, high = np.broadcast_to(np.asarray(low, np.float32), actions.shape[1:]), np.broadcast_to(np.asarray(high, np.float32), actions.shape[1:])
    outside = (actions < low) | (actions > high)
    if not outside.any():
        return actions
    excess = float(np.max(np.maximum(actions - high, low - actions)))
    print(f"note: {path}: {int(outside.any(axis=1).sum())} of {len(actions)} expert actions lie outside the action bounds "
          f"(by up to {excess:.3g}); they are clipped to them, as the environment clips them", file=sys.stderr)  # fmt: skip
    return np.clip(actions, low, high)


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


def load_random_return(path: str) -> Optional[float]:
    """R_random, the mean return of uniform random actions under the test protocol, as the experts .json
    sidecar of `path` (the .json itself, or the one beside an .npz) records it under random_return
    (generate_experts.py measures it); None where there is no sidecar or it records none."""
    json_path = os.path.splitext(path)[0] + ".json"
    if not os.path.exists(json_path):
        return None
    try:
        with open(json_path) as file:
            value = json.load(file).get("random_return")
    except (OSError, ValueError, AttributeError, UnicodeDecodeError, RecursionError) as error:
        raise InputError(f"{json_path}: cannot read experts json ({type(error).__name__})") from None
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{json_path}: random_return {value!r} is not a finite number")
    return float(value)


def save_experts(output_dir: str, env_id: str, dataset: dict[str, np.ndarray], meta: dict, name: Optional[str] = None) -> tuple[str, str]:
    """Write `<output_dir>/<name>.npz` (name: the env id unless given; the arrays of EXPERT_KEYS, and per-step `rewards` when given)
    and its `.json` sidecar (`meta`, which must hold env_id and expert_mean_return), each atomically. Returns both paths."""
    missing = [key for key in EXPERT_KEYS if key not in dataset]
    if missing or meta.get("env_id") != env_id or "expert_mean_return" not in meta:
        raise ValueError(f"save_experts: the dataset lacks {missing} or the json its env_id / expert_mean_return")
    npz_path, json_path = (os.path.join(output_dir, f"{name or env_id}.{ext}") for ext in ("npz", "json"))
    save_npz(npz_path, {key: dataset[key] for key in (*EXPERT_KEYS, "rewards") if key in dataset}, compressed=True)
    write_json_atomic(json_path, meta)
    return npz_path, json_path


PROJECT_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def default_expert_path(env_id: str) -> str:
    """experts/<env-id>.npz in the current folder if it is there, else the one shipped beside the scripts,
    so that a run started from any folder finds the shipped experts."""
    here = os.path.join("experts", f"{env_id}.npz")
    shipped = os.path.join(PROJECT_ROOT, "experts", f"{env_id}.npz")
    return shipped if not os.path.exists(here) and os.path.exists(shipped) else here


MINARI_INSTALL = "pip install -r requirements-extras.txt -c constraints.txt"


def import_minari(flag: str):
    try:
        import minari
    except ImportError:
        raise InputError(f"{flag}: Minari datasets need the optional minari package: {MINARI_INSTALL}") from None
    return minari


def minari_root() -> str:
    return os.environ.get("MINARI_DATASETS_PATH", os.path.join(os.path.expanduser("~"), ".minari", "datasets"))


def looks_like_minari(expert_path: str) -> bool:
    """A folder (a Minari dataset's, or its data/ folder), or a name that is no file: a Minari dataset id."""
    return os.path.isdir(expert_path) or (not os.path.exists(expert_path) and not expert_path.endswith(".npz"))


def load_minari_experts(spec: str, obs_dim: Optional[int] = None, act_dim: Optional[int] = None, env_id: Optional[str] = None,
                        action_bounds: Optional[tuple] = None):  # fmt: skip
    """A local Minari dataset, by its path or by its id in the local Minari root, as the contract's arrays.
    Each episode's observations (n + 1 of them) give the n transitions' s and s'."""
    minari = import_minari(f"--expert-path {spec}")
    try:
        if os.path.isdir(spec):
            dataset = minari.MinariDataset(spec if os.path.basename(os.path.normpath(spec)) == "data" else os.path.join(spec, "data"))
        elif spec in minari.list_local_datasets():
            dataset = minari.load_dataset(spec)
        else:
            raise InputError(f"--expert-path {spec}: no such file, and no Minari dataset of that id in the local root {minari_root()}")
        episodes = list(dataset.iterate_episodes())
        dataset_env = dataset.spec.env_spec.id if dataset.spec.env_spec is not None else None
    except InputError:
        raise
    except Exception as error:
        raise InputError(f"--expert-path {spec}: cannot read the Minari dataset ({type(error).__name__}: {error})") from None
    if env_id is not None and dataset_env not in (None, env_id):
        raise InputError(f"--expert-path {spec}: the Minari dataset was recorded on {dataset_env}, not {env_id}")
    if not episodes or not all(isinstance(e.observations, np.ndarray) and isinstance(e.actions, np.ndarray) for e in episodes):
        raise InputError(f"--expert-path {spec}: the Minari dataset needs episodes with flat array observations and actions")
    lengths = np.array([len(e.actions) for e in episodes])
    raw = {"observations": np.concatenate([e.observations[:-1] for e in episodes]),
           "next_observations": np.concatenate([e.observations[1:] for e in episodes]),
           "actions": np.concatenate([e.actions for e in episodes]),
           "terminations": np.concatenate([np.asarray(e.terminations, dtype=np.float32) for e in episodes]),
           "episode_returns": np.array([float(np.sum(e.rewards)) for e in episodes]),
           "episode_lengths": lengths, "episode_starts": np.concatenate([[0], np.cumsum(lengths)[:-1]])}  # fmt: skip
    return check_experts(spec, raw, obs_dim, act_dim, action_bounds=action_bounds)


def save_minari(dataset_id: str, env_id: str, dataset: dict[str, np.ndarray], description: str, overwrite: bool = False) -> str:
    """The contract's episodes as a local Minari dataset (minari.create_dataset_from_buffers). Returns its path."""
    minari = import_minari(f"--minari-dataset-id {dataset_id}")
    from minari.data_collector import EpisodeBuffer

    if dataset_id in minari.list_local_datasets():
        if not overwrite:
            raise InputError(f"--minari-dataset-id {dataset_id}: that dataset exists in {minari_root()}; pass --overwrite to replace it")
        minari.delete_dataset(dataset_id)
    if "rewards" not in dataset:
        raise InputError(f"--minari-dataset-id {dataset_id}: the dataset has no per-step rewards, which Minari needs")
    buffers = []
    for start, length in zip(dataset["episode_starts"], dataset["episode_lengths"]):
        steps = slice(int(start), int(start + length))
        observations = np.concatenate([dataset["observations"][steps], dataset["next_observations"][steps][-1:]])
        terminations = dataset["terminations"][steps].astype(bool)
        buffers.append(EpisodeBuffer(observations=observations, actions=dataset["actions"][steps], rewards=list(dataset["rewards"][steps]),
                                     terminations=list(terminations), truncations=list(~terminations & (np.arange(length) == length - 1)),
                                     infos={}))  # fmt: skip
    created = minari.create_dataset_from_buffers(dataset_id, buffer=buffers, env=env_id, algorithm_name="generate_experts.py (TD3-SAC hybrid, top-k)",
                                                  description=description)  # fmt: skip
    return os.path.dirname(created.spec.data_path)


def load_experts_for(expert_path: str, env_id: str, obs_dim: int, act_dim: int, action_space=None) -> dict[str, np.ndarray]:
    """load_experts for a training script: a Minari dataset by path or id, or an npz; a missing file gets
    the generate_experts.py command that makes it. With the env's Box `action_space`, expert actions
    beyond its bounds are clipped to them."""
    bounds = None if action_space is None else (action_space.low, action_space.high)
    if looks_like_minari(expert_path):
        npz_beside = os.path.normpath(expert_path) + ".npz"
        if os.path.isdir(expert_path) and os.path.isfile(npz_beside) and not os.path.isdir(os.path.join(expert_path, "data")):
            raise InputError(f"--expert-path {expert_path}: a folder that is no Minari dataset; did you mean {npz_beside}?")
        return load_minari_experts(expert_path, obs_dim, act_dim, env_id, bounds)
    if not os.path.exists(expert_path):
        folder = os.path.dirname(expert_path) or "."
        command = f"python generate_experts.py --env-id {env_id}"
        if os.path.basename(expert_path) != f"{env_id}.npz":
            command += f" --output-dir {folder}, then rename {folder}/{env_id}.npz to {expert_path}"
        elif os.path.normpath(folder) != "experts":
            command += f" --output-dir {folder}"
        raise InputError(f"--expert-path {expert_path}: experts file not found; make it with: {command}")
    return load_experts(expert_path, obs_dim, act_dim, env_id=env_id, action_bounds=bounds)


def keep_expert_subset(expert: dict[str, np.ndarray], episodes: int = 0, subsample: int = 1, seed: int = 0) -> dict[str, np.ndarray]:
    """Scarcer experts, as GAIL and DAC evaluate them: `episodes` > 0 keeps the first that many episodes, and
    `subsample` K > 1 keeps every K-th transition of each, from a random offset in [0, min(K, length)) per episode (from
    `seed`), plus a terminated episode's last transition, which the absorbing state follows (§4). The
    episode returns, and so R_e and P_E, are those of the episodes kept."""
    available = len(expert["episode_returns"])
    if episodes < 0 or subsample < 1:
        raise InputError("--expert-episodes must be >= 0 and --expert-subsample >= 1")
    if episodes > available:
        raise InputError(f"--expert-episodes {episodes}: the experts file holds {available} episode(s)")
    if episodes in (0, available) and subsample == 1:
        return expert
    kept_episodes = range(episodes or available)
    rng = np.random.default_rng(seed)
    steps, lengths = [], []
    for i in kept_episodes:
        start, length = int(expert["episode_starts"][i]), int(expert["episode_lengths"][i])
        chosen = np.arange(int(rng.integers(min(subsample, length))), length, subsample)  # one step at least
        if expert["terminations"][start + length - 1] and (chosen.size == 0 or chosen[-1] != length - 1):
            chosen = np.append(chosen, length - 1)
        steps.append(start + chosen)
        lengths.append(len(chosen))
    index = np.concatenate(steps)
    subset = {key: expert[key][index] for key in ("observations", "actions", "next_observations", "terminations")}
    subset["episode_returns"] = expert["episode_returns"][list(kept_episodes)]
    subset["episode_lengths"] = np.asarray(lengths, dtype=np.int64)
    subset["episode_starts"] = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    if len(index) < 2:  # D's input statistics need two samples at least
        raise InputError(f"--expert-episodes / --expert-subsample keep {len(index)} transition(s); at least 2 are needed")
    return subset


@dataclass
class ExpertArgs:
    """The GAIL scripts' flags for which demonstrations to imitate; their Args add the method's flags."""

    expert_path: Optional[str] = None
    """the experts .npz; unset: experts/<env-id>.npz in this folder, else the one shipped beside the scripts"""
    expert_episodes: int = 0
    """keep the first N expert episodes (0: all); R_e is theirs"""
    expert_subsample: int = 1
    """keep every K-th transition of each expert episode, from a random offset per episode, as GAIL does (1: all)"""


def load_expert_data(args, obs_dim: int, act_dim: int, action_space=None) -> dict[str, np.ndarray]:
    """The demonstrations of `args` (ExpertArgs): --expert-path (its default filled in on args), then the
    episodes and the subsample kept (keep_expert_subset, from args.seed)."""
    args.expert_path = args.expert_path or default_expert_path(args.env_id)
    expert = load_experts_for(args.expert_path, args.env_id, obs_dim, act_dim, action_space)
    return keep_expert_subset(expert, args.expert_episodes, args.expert_subsample, args.seed)


def defaults_from_experts(expert: dict[str, np.ndarray], reward_type: Optional[str] = None,
                          absorbing_states: Optional[bool] = None) -> tuple[str, bool]:
    """R^I's form and the absorbing state, from how the expert's episodes end (docs/algorithm.md §4) [choice]:
    where most end in a termination (a goal reached), airl with no s_abs; where they run to the time limit,
    gail with DAC's s_abs. A setting given (not None) is kept."""
    goal_reaching = float(np.sum(expert["terminations"])) > 0.5 * len(expert["episode_returns"])
    default_type, default_absorbing = ("airl", False) if goal_reaching else ("gail", True)
    return reward_type or default_type, default_absorbing if absorbing_states is None else absorbing_states
