"""The run folder and what keeps a long run safe: resume rules, checkpoints' RNG state, clean stops on
SIGINT/SIGTERM, episode and test logs that continue, a NaN guard without a per-step device sync, and
the progress line. None of it is the method; the scripts read as the method with these calls in it."""

from __future__ import annotations

import collections
import csv
import hashlib
import json
import math
import os
import random
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, fields
from typing import Literal, Optional

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter

import evaluate
from common.envs import EXTRAS_INSTALL, check_video, derived_seeds  # noqa: F401 (check_video: for ppo_gail.py)
from common.expert_data import load_random_return
from common.files import InputError, atomic_write, fail, save_torch, write_json_atomic


class Interrupted(Exception):
    """SIGINT or SIGTERM: the run saved a checkpoint and stops."""


class NonFiniteError(Exception):
    """A loss, a reward or a weight became NaN or inf."""


# a clean stop: the first SIGINT / SIGTERM asks the loop to save a checkpoint at the next point it can resume
# from exactly (the next step; a PPO iteration's end), a second stops at once, keeping the last checkpoint

_stop = {"requested": False, "when": "after this step"}


def request_stop(signum, frame) -> None:
    if _stop["requested"]:
        raise KeyboardInterrupt("stopped at once; the last checkpoint is kept")
    _stop["requested"] = True
    print(f"stopping: a checkpoint is saved {_stop['when']}; press Ctrl-C again to stop at once, keeping the last checkpoint",
          file=sys.stderr, flush=True)


def stop_requested() -> bool:
    return _stop["requested"]


def catch_stop_signals(catch: bool = True, when: str = "after this step") -> None:
    """Route SIGINT and SIGTERM to request_stop (catch=True), or give them back their defaults."""
    _stop["when"] = when
    signal.signal(signal.SIGINT, request_stop if catch else signal.default_int_handler)
    signal.signal(signal.SIGTERM, request_stop if catch else signal.SIG_DFL)


def stopped(step: int, run_dir: str) -> Interrupted:
    """The stop, with the command that continues the run, as the user can type it from where they are."""
    script = sys.argv[0] if sys.argv and sys.argv[0].endswith(".py") else "<script>.py"
    return Interrupted(f"stopped at step {step}; continue with: python {shlex.quote(script)} --resume {shlex.quote(run_dir)}")


def run_main(main, args) -> None:
    """Run a script's main(args) with the project's exits: bad input 2, a NaN 1, a stop 130."""
    try:
        main(args)
    except InputError as error:
        fail(str(error))
    except NonFiniteError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(1)
    except (Interrupted, KeyboardInterrupt) as stop:
        print(f"{stop or 'interrupted'}", file=sys.stderr)
        sys.exit(130)


# flags and checkpoints


def check(checks: list[tuple[bool, str]]) -> None:
    """One-line errors for invalid settings, before anything is built: the first failing check's message."""
    for ok, message in checks:
        if not ok:
            raise InputError(message)


def load_checkpoint(args, script: str, checkpoint_format: int, overrides: tuple[str, ...]):
    """The checkpoint in --resume's folder and the run's own settings. Refuses another script's, another
    env's or another format's checkpoint, and flags that change a learning setting: only the schedule
    flags in `overrides` may change."""
    defaults = type(args)
    path = os.path.join(args.resume, "checkpoint.pt")
    if not os.path.isfile(path):
        raise InputError(f"--resume {args.resume}: not a run folder (it holds no checkpoint.pt)")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:
        raise InputError(f"--resume {path}: cannot read the checkpoint ({type(error).__name__})") from None
    if not isinstance(checkpoint, dict) or checkpoint.get("format") != checkpoint_format:
        found = checkpoint.get("format") if isinstance(checkpoint, dict) else None
        raise InputError(f"--resume {path}: checkpoint format {found} is not this script's format {checkpoint_format}")
    if checkpoint.get("script") != script:
        raise InputError(f"--resume {path}: the checkpoint was made by {checkpoint.get('script')}, not {script}")
    run_env = checkpoint["args"]["env_id"]
    if args.env_id not in (defaults.env_id, run_env):
        raise InputError(f"--env-id {args.env_id}: the run in {args.resume} is on {run_env}")
    given = {f.name: getattr(args, f.name) for f in fields(defaults) if getattr(args, f.name) != f.default and f.name != "resume"}
    changed = sorted(key for key, value in given.items() if key not in overrides and value != checkpoint["args"].get(key))
    if changed:
        flags = ", ".join("--" + key.replace("_", "-") for key in changed)
        allowed = ", ".join("--" + key.replace("_", "-") for key in overrides)
        raise InputError(f"--resume {args.resume}: a resumed run keeps its own settings; drop {flags} (only {allowed} may change)")
    kept = {key: value for key, value in given.items() if key in overrides}
    return defaults(**{**checkpoint["args"], **kept, "resume": args.resume}), checkpoint


_locks: dict[str, int] = {}  # run folder -> the open lock file this process holds until it exits


def lock_run_dir(run_dir: str) -> None:
    """One writer per run folder: an exclusive lock on <run_dir>/.lock, held until the process exits, so
    that a rerun while the first process still runs (a sweep's orphaned worker, say) is refused instead of
    appending to the same logs and checkpoint. A process may reopen a folder it holds (an in-process resume)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        return
    key = os.path.realpath(run_dir)
    if key in _locks:
        return
    descriptor = os.open(os.path.join(run_dir, ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.read(descriptor, 32).decode(errors="replace").strip() or "unknown"
        os.close(descriptor)
        raise InputError(f"{run_dir}: another process (pid {holder}) is writing this run; stop it or let it finish first") from None
    os.ftruncate(descriptor, 0)
    os.write(descriptor, str(os.getpid()).encode())
    _locks[key] = descriptor


REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def code_version(root: str = REPO_ROOT) -> Optional[str]:
    """The git commit that the code under root is at, with "+uncommitted" when a tracked .py file (or the
    requirements) differs from it; None outside a git checkout or without git. config.json records it, so
    that a result names the code that made it."""
    try:
        head = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=30)
        if head.returncode != 0:
            return None
        changed = subprocess.run(["git", "-C", root, "diff", "--quiet", "HEAD", "--", "*.py", "requirements*.txt", "constraints.txt"],
                                 capture_output=True, timeout=30)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+uncommitted" if changed.returncode != 0 else "")


def code_versions(config_path: Optional[str]) -> list:
    """config.json's code_version list: a resumed run's earlier list (from config_path; None for a new run)
    with this start's version appended when it differs from the last one, so that a run resumed on other
    code keeps the record of every version that trained it. "unknown" where code_version finds none, and
    first in the list of a run whose config.json has no record (one started before it, or unreadable)."""
    versions = []
    if config_path is not None:
        try:
            with open(config_path) as file:
                versions = json.load(file).get("code_version", ["unknown"])
        except (OSError, ValueError, AttributeError):
            versions = ["unknown"]
        versions = [v for v in versions if isinstance(v, str)] if isinstance(versions, list) else ["unknown"]
    current = code_version() or "unknown"
    return versions if versions and versions[-1] == current else versions + [current]


def open_run(args, checkpoint: Optional[dict]):
    """runs/<env_id>__<exp_name>__<seed>__<unix_time>/ for a new run, or the resumed run's folder, with
    its config.json (the flags, rewritten on resume since a resumed run's schedule may have changed, and
    code_version: the git commit of each start, see code_versions) and a SummaryWriter that
    drops the events logged after the checkpoint. Returns (run_dir, run_name, writer)."""
    if getattr(args, "track", False):
        import_wandb()  # before the folder exists: a missing package leaves nothing behind
    if checkpoint is None:
        run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
        run_dir = getattr(args, "run_dir", None) or os.path.join("runs", run_name)
        os.makedirs(run_dir, exist_ok=True)
    else:
        run_dir = args.resume.rstrip("/")
        run_name = os.path.basename(run_dir)
    lock_run_dir(run_dir)
    config_path = os.path.join(run_dir, "config.json")
    write_json_atomic(config_path, {**asdict(args), "code_version": code_versions(config_path if checkpoint else None)})
    if getattr(args, "track", False):  # before the writer: W&B patches tensorboard to sync it
        start_tracking(args, run_name, run_dir)
    writer = SummaryWriter(run_dir, purge_step=checkpoint["global_step"] + 1 if checkpoint else None)
    if checkpoint is None:
        writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in asdict(args).items()))
    return run_dir, run_name, writer


def import_wandb():
    try:
        import wandb
    except ImportError:
        raise InputError(f"--track: Weights & Biases needs the optional wandb package: {EXTRAS_INSTALL}") from None
    return wandb


def start_tracking(args, run_name: str, run_dir: str) -> None:
    """--track: a Weights & Biases run that syncs the tensorboard scalars and records the config, as
    CleanRL does. Its id comes from the run name, so a resumed run continues the same W&B run. W&B's own
    files go beside the run folder (runs/wandb/), never inside the folder it syncs: there it would sync
    its own mirrored event files again, one level deeper each time."""
    wandb = import_wandb()
    wandb.init(project=args.wandb_project_name, entity=args.wandb_entity, name=run_name, id=hashlib.sha1(run_name.encode()).hexdigest()[:16],
               resume="allow", dir=os.path.dirname(os.path.abspath(run_dir)), config=asdict(args), sync_tensorboard=True,
               save_code=True)  # fmt: skip


def seed_and_pick_device(seed: int, torch_threads: int, cuda: bool) -> torch.device:
    """Seed python, numpy and torch; deterministic algorithms; the GPU when there is one and --cuda."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    device = torch.device("cuda" if torch.cuda.is_available() and cuda else "cpu")
    if device.type == "cuda":  # cuBLAS is deterministic only with a fixed workspace (PyTorch's reproducibility notes)
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True)
    torch.set_flush_denormal(True)  # denormal floats cost ~100x on x86 CPUs; tiny gradients and Adam moments underflow into them
    if torch_threads > 0:
        torch.set_num_threads(torch_threads)
    return device


def rng_state(env=None) -> dict:
    """Every random stream a run draws from, for its checkpoint (an env's too, when given)."""
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
             "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []}  # fmt: skip
    if env is not None:
        state.update(env=env.unwrapped.np_random.bit_generator.state, action_space=env.action_space.np_random.bit_generator.state)
    return state


def restore_rng_state(rng: dict, env=None, seed: Optional[int] = None) -> None:
    """Every stream back as the checkpoint saved it. A checkpoint saved without the GPUs this run has (a CPU
    run resumed on a GPU) holds no state for them: their generators are then reseeded from the saved CPU
    generator, which differs at every step, so the resumed run does not repeat its first segment's noise."""
    random.setstate(rng["python"])
    np.random.set_state(rng["numpy"])
    torch.set_rng_state(rng["torch"])
    saved_gpus, gpus = len(rng.get("cuda") or []), torch.cuda.device_count() if torch.cuda.is_available() else 0
    if saved_gpus and saved_gpus == gpus:
        torch.cuda.set_rng_state_all(rng["cuda"])
    elif gpus:
        torch.cuda.manual_seed_all(int.from_bytes(hashlib.sha256(rng["torch"].numpy().tobytes()).digest()[:8], "little"))
    if saved_gpus != gpus:
        print(f"note: the checkpoint was saved with {saved_gpus} GPU(s) and this run has {gpus}: it continues exactly on the CPU "
              "streams, but its GPU noise differs from an uninterrupted run's", file=sys.stderr)
    if env is not None:
        env.reset(seed=seed)  # builds the env's generators, then they are restored
        env.unwrapped.np_random.bit_generator.state = rng["env"]
        env.action_space.np_random.bit_generator.state = rng["action_space"]


class EpisodeTape:
    """The episode in flight: how it started (a seed, or the env's generator before a seedless reset) and the
    actions since. A checkpoint saved mid-episode (the final one) holds it, and a resume replays it, so the
    run goes on from the same env state: the partial episode is neither left in the buffer without its end
    nor missing from the training returns. The envs are deterministic given their generator and actions."""

    def __init__(self, saved: Optional[dict] = None):
        self.start, self.actions = (saved["start"], list(saved["actions"])) if saved else (None, [])

    def reset(self, env, seed: Optional[int] = None):
        rng = None if seed is not None else env.unwrapped.np_random.bit_generator.state
        self.start, self.actions = {"seed": seed, "rng": rng}, []
        return env.reset(seed=seed)[0]

    def record(self, action) -> None:
        self.actions.append(np.array(action, copy=True))

    def end(self) -> None:
        self.start, self.actions = None, []

    def state_dict(self) -> dict:
        return {"start": self.start, "actions": list(self.actions)}

    def replay(self, env, expected_obs):
        """Reset as the episode began and step its actions again; returns the observation it reached."""
        if self.start["seed"] is None:
            env.unwrapped.np_random.bit_generator.state = self.start["rng"]
        obs = env.reset(seed=self.start["seed"])[0]
        for action in self.actions:
            obs = env.step(action)[0]
        if not np.array_equal(obs, expected_obs):
            raise InputError(f"--resume: replaying the episode in flight ({len(self.actions)} steps) did not reach the saved state")
        return obs


# logs that continue where the checkpoint left off


EVALS_HEADER = ["global_step", "mean_return", "reward_sd", "expert_surpassing_rate", "normalized_return", "exploration_weight"]


def _read_rows(path: str) -> list[list[str]]:
    if not os.path.isfile(path):
        return []
    with open(path, newline="") as file:
        return list(csv.reader(file))


def _rewrite(path: str, rows: list[list]):
    """The kept rows, written atomically (a stop mid-rewrite leaves the old file, so the run can resume),
    then the file opened for appending."""

    def write(tmp_path):
        with open(tmp_path, "w", newline="") as file:
            csv.writer(file).writerows(rows)

    atomic_write(path, write, os.path.basename(path))
    file = open(path, "a", newline="")
    return file, csv.writer(file)


class RunLogs:
    """episodes.csv (one row per training episode) and evals.csv (one row per periodic test). A
    resumed run keeps the rows up to its checkpoint and appends after them."""

    def __init__(self, run_dir: str, episode_header: list[str], checkpoint: Optional[dict]):
        episodes_path, evals_path = os.path.join(run_dir, "episodes.csv"), os.path.join(run_dir, "evals.csv")
        episode_rows, eval_rows = [episode_header], [EVALS_HEADER]
        if checkpoint is not None:
            episode, step = checkpoint["episode"], checkpoint["global_step"]
            episode_rows = _read_rows(episodes_path)[: episode + 1]
            if len(episode_rows) != episode + 1 or episode_rows[0] != episode_header:
                raise InputError(f"--resume {run_dir}: episodes.csv lacks rows of the checkpoint's {episode} episodes; the run cannot continue it")
            eval_rows += [row for row in _read_rows(evals_path)[1:] if row[:1] and row[0].isdigit() and int(row[0]) <= step]
        self.episode_file, self.episodes = _rewrite(episodes_path, episode_rows)
        self.eval_file, self.evals = _rewrite(evals_path, eval_rows)
        self.files = [self.episode_file, self.eval_file]

    def episode(self, row: list) -> None:
        self.episodes.writerow(row)
        self.episode_file.flush()

    def test(self, row: list) -> None:
        self.evals.writerow(row)
        self.eval_file.flush()

    def flush(self) -> None:
        for file in self.files:
            file.flush()

    def close(self) -> None:
        for file in self.files:
            file.close()


class NaNGuard:
    """The NaN guard. `watch` keeps a flag per quantity on the device and the step of the first
    non-finite value, with no sync; `check` reads them (once per log interval, at a checkpoint and at
    the end) and names the quantity and the step, and the last good checkpoint."""

    def __init__(self, device, checkpoint_path: str):
        self.device, self.checkpoint_path, self.names = device, checkpoint_path, None
        self.first_bad_step = torch.full((), -1, dtype=torch.int64, device=device)
        self.last_good_step = None

    def watch(self, step: int, **quantities) -> None:
        if self.names is None:
            self.names, self.bad = [], torch.zeros(0, dtype=torch.bool, device=self.device)
        if len(quantities) != len(self.names):  # a quantity that joins later (the actor's loss at its first update)
            self.names += list(quantities)[len(self.names):]
            self.bad = torch.cat([self.bad, torch.zeros(len(self.names) - len(self.bad), dtype=torch.bool, device=self.device)])
        finite = torch.isfinite(torch.stack([q.detach().sum() for q in quantities.values()]))
        fresh = (self.first_bad_step < 0) & ~finite.all()  # the first non-finite step only
        self.first_bad_step = torch.where(fresh, step, self.first_bad_step)
        self.bad = torch.where(fresh, ~finite, self.bad)

    def check(self, step: Optional[int] = None, **quantities) -> None:
        """Raise NonFiniteError if a watched quantity was non-finite, or one given here is now (at `step`)."""
        where = (f"the last good checkpoint is {self.checkpoint_path} (step {self.last_good_step})"
                 if self.last_good_step is not None and os.path.exists(self.checkpoint_path) else "no checkpoint was saved yet")  # fmt: skip
        if self.names is not None and int(self.first_bad_step) >= 0:
            name = self.names[int(self.bad.int().argmax())]
            raise NonFiniteError(f"{name} is not finite at step {int(self.first_bad_step)}; {where}")
        for name, value in quantities.items():
            if not bool(torch.isfinite(value).all()):
                raise NonFiniteError(f"{name} is not finite at step {step}; {where}")


class Progress:
    """Progress with a total: a tqdm bar (step / total, steps/s, time left) when the output is a terminal,
    and otherwise, as in logs, a plain line every 10 s with the same facts. The log's time left is read off
    the rate over the last `window` seconds, not since the start: the random steps before learning starts
    run many times faster than the updates after them and would keep it optimistic long after."""

    def __init__(self, total: int, step: int, label: str = "", window: float = 300.0):
        self.total, self.label, self.window = total, label, window
        self.last_time, self.last_step = time.time(), step
        self.recent = collections.deque([(self.last_time, step)])  # (time, step) of the lines in the window
        self.bar = None
        if sys.stdout.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total or None, initial=step, unit="step", desc=label.strip() or None, dynamic_ncols=True)
        self.every = 1.0 if self.bar is not None else 10.0

    def due(self) -> bool:
        return time.time() - self.last_time >= self.every

    def __call__(self, step: int, text: str) -> None:
        now = time.time()
        if self.bar is not None:
            self.bar.update(step - self.bar.n)
            self.bar.set_postfix_str(text, refresh=True)
        else:
            sps = (step - self.last_step) / (now - self.last_time)
            self.recent.append((now, step))
            while len(self.recent) > 2 and now - self.recent[1][0] >= self.window:
                self.recent.popleft()  # keep one line at least `window` old, so the window spans it
            since, from_step = self.recent[0]
            rate = (step - from_step) / max(now - since, 1e-9)
            left = (self.total - step) / rate if rate > 0 and self.total > 0 else math.nan
            seconds = round(max(left, 0)) if math.isfinite(left) else None
            eta = "-" if seconds is None else f"{seconds // 3600:02d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
            total = f"/{self.total}" if self.total > 0 else ""
            print(f"{self.label}step {step}{total} | {sps:.0f} steps/s | {text} | left {eta}", flush=True)
        self.last_time, self.last_step = now, step

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# one training run, behind a few calls


@dataclass
class RunArgs:
    """The flags of a run that are not the method: which run, how long, its tests, where it is logged, and
    how it survives a stop. Each script's Args adds the method's flags to these."""

    exp_name: str = "run"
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
    reseed_every: int = 10
    """reset the environment with a new seed every this many episodes (paper section III-A)"""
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
    checkpoint_every: int = 50_000
    """save a resumable checkpoint every this many steps (at the next episode end), and on SIGINT/SIGTERM"""
    resume: Optional[str] = None
    """continue the run in this folder (runs/<run_name>) with the settings it was started with"""


# the flags a resumed run may change: its schedule and where it runs, never a learning setting
RESUME_OVERRIDES = ("total_timesteps", "total_episodes", "eval_episodes", "eval_every", "eval_every_episodes",
                    "checkpoint_every", "torch_threads", "cuda", "track", "wandb_project_name", "wandb_entity",
                    "capture_video")


def _at_least(low):
    return lambda x: x >= low, f">= {low}"


def _finite(low_ok, text):
    return lambda x: low_ok(x) and x < math.inf, f"finite and {text}"


# the range of every flag whose meaning the scripts share; flag_checks applies those a script has
FLAG_RANGES = {
    **{name: _at_least(0) for name in ("seed", "total_episodes", "eval_episodes", "eval_every", "learning_starts")},
    **{name: _at_least(1) for name in ("total_timesteps", "reseed_every", "eval_every_episodes", "checkpoint_every",
                                        "buffer_size", "batch_size", "policy_frequency", "disc_frequency",
                                        "gp_frequency", "hidden_dim", "disc_hidden_dim", "adapt_window")},
    **{name: _finite(lambda x: x > 0, "> 0") for name in ("policy_lr", "q_lr", "disc_lr", "target_progress",
                                                           "gap_threshold")},
    **{name: _finite(lambda x: x >= 0, ">= 0") for name in ("alpha", "exploration_noise", "target_noise", "noise_clip",
                                                             "gradient_penalty", "adaptation_rate")},
    **{name: (lambda x: 0 <= x <= 1, "in [0, 1]") for name in ("gamma", "exploration_weight", "min_weight", "max_weight")},
    "tau": (lambda x: 0 < x <= 1, "in (0, 1]"),
    "max_weight_change": (lambda x: x > 0, "> 0"),
}


def flag_checks(args) -> list[tuple[bool, str]]:
    """(ok, message) for each flag of FLAG_RANGES that `args` has."""
    return [(bool(ok(getattr(args, name))), f"--{name.replace('_', '-')} must be {text}")
            for name, (ok, text) in FLAG_RANGES.items() if hasattr(args, name)]


def prepare(args, script: str, checkpoint_format: int, method_checks):
    """The run's settings (a resumed run's own, with only RESUME_OVERRIDES changed), checked before anything is
    built (flag_checks, then `method_checks(args)`: the script's own (ok, message) pairs), and the video renderer checked before the
    env, since MuJoCo picks its GL backend once. Returns (args, checkpoint), checkpoint None for a new run."""
    args, checkpoint = load_checkpoint(args, script, checkpoint_format, RESUME_OVERRIDES) if args.resume else (args, None)
    check(flag_checks(args) + method_checks(args))
    check_video(args.env_id, args.capture_video)
    return args, checkpoint


class Run:
    """What an off-policy training loop needs besides the method: the run folder, its tensorboard writer and
    csv logs, the seeds and the device, the reseed protocol, the NaN guard, the progress line, periodic and
    final tests, clean stops, and checkpoints that a resume continues exactly (the episode in flight included).

        run = Run(args, SCRIPT, CHECKPOINT_FORMAT, checkpoint, env)     # seeds, picks run.device
        ...build the networks on run.device...
        run.restore(networks, rb)                                       # from the checkpoint, if any
        obs = run.start()
        for global_step in run.steps():
            ...act, env.step, run.record(action), store, update, run.watch(losses)...
            run.periodic_test(test_policy)
            if terminated or truncated:
                obs = run.end_episode(info)
            run.after_step(obs)
        run.finish(obs, model, test_policy)
    """

    def __init__(self, args, script: str, checkpoint_format: int, checkpoint: Optional[dict], env,
                 expert: Optional[dict] = None, exploration_weight=None, status=None):
        """`expert`: the GAIL scripts' demonstrations, whose mean return R_e (with the R_random of
        args.expert_path, where recorded) scores each test: P_E and the normalised return. `exploration_weight`:
        a function that reads their w, which goes into each episodes.csv and evals.csv row, the tensorboard
        scalars, the progress line and the checkpoint. `status`: the script's own part of the progress line."""
        self.args, self.script, self.format, self.checkpoint, self.env = args, script, checkpoint_format, checkpoint, env
        self.weight = exploration_weight
        self.status = status or (lambda: "" if exploration_weight is None else f"w {exploration_weight():.3f}")
        self.expert_return = None if expert is None else float(expert["episode_returns"].mean())  # R_e
        self.random_return = None if expert is None else load_random_return(args.expert_path)  # R_random
        columns = () if exploration_weight is None else ("exploration_weight",)
        self.dir, self.name, self.writer = open_run(args, checkpoint)
        self.checkpoint_path = os.path.join(self.dir, "checkpoint.pt")
        self.videos = os.path.join(self.dir, "videos") if args.capture_video else None
        self.device = seed_and_pick_device(args.seed, args.torch_threads, args.cuda)
        env.action_space.seed(args.seed)
        self.columns = ["episode", "global_step", "return", "length", *columns]
        self.global_step = self.episode = self.reseeds = 0
        self.training_returns, self.train_time_s, self.losses = [], 0.0, {}

    def restore(self, networks: dict, replay_buffer, tensors: Optional[dict] = None) -> dict:
        """Load the networks, optimizers, buffer, counters and every RNG stream from the checkpoint; returns
        the checkpoint (empty for a new run) for the script's own state."""
        self.networks, self.replay_buffer, self.tensors = networks, replay_buffer, tensors or {}
        saved = self.checkpoint or {}
        if saved:
            for key, module in networks.items():
                module.load_state_dict(saved[key])
            with torch.no_grad():
                for key, tensor in self.tensors.items():
                    tensor.copy_(saved[key])
            replay_buffer.load_state_dict(saved["replay_buffer"])
            self.global_step, self.episode, self.reseeds = saved["global_step"], saved["episode"], saved["reseeds"]
            self.training_returns, self.train_time_s = saved["training_returns"], saved["train_time_s"]
            restore_rng_state(saved["rng"], self.env, self.args.seed)
        self.logs = RunLogs(self.dir, self.columns, self.checkpoint)
        self.guard = NaNGuard(self.device, self.checkpoint_path)
        self.tape = EpisodeTape(saved.get("episode_tape"))
        return saved

    def start(self):
        """Catch stops, and the first observation: the saved episode replayed, or a fresh reset."""
        catch_stop_signals()
        self.segment_start = time.time()
        self.last_checkpoint_step = self.guard.last_good_step = self.global_step
        total = self.args.total_timesteps if self.args.total_episodes == 0 else 0
        self.console = Progress(total, self.global_step, f"[{self.args.env_id} seed {self.args.seed}] ")
        self.log_step, self.log_time = self.global_step, time.time()
        if self.tape.start is not None:  # a checkpoint saved mid-episode goes on with that episode
            return self.tape.replay(self.env, self.checkpoint["obs"])
        return self.reset()

    def steps(self):
        """global_step = 1, 2, ... up to --total-timesteps, or until --total-episodes have ended."""
        args = self.args
        while not (self.episode >= args.total_episodes if args.total_episodes > 0 else self.global_step >= args.total_timesteps):
            self.global_step += 1
            yield self.global_step

    def reset(self):
        """The reseed protocol: every reseed_every episodes the env restarts from the next seed of its stream."""
        if self.episode == 0:
            return self.tape.reset(self.env, self.args.seed)
        if self.episode % self.args.reseed_every == 0:
            self.reseeds += 1
            return self.tape.reset(self.env, derived_seeds(self.args.seed, "reseed", self.reseeds)[-1])
        return self.tape.reset(self.env)

    def record(self, action) -> None:
        self.tape.record(action)

    def watch(self, new_losses: dict, **scalars) -> None:
        """The NaN guard on the update's values at every step (no device sync), and every 100 steps a check and
        the values, `scalars` and SPS into tensorboard."""
        step, losses = self.global_step, self.losses  # a value an update leaves out (the delayed actor's) keeps its last
        losses.update({key: value.detach() for key, value in new_losses.items()})  # the value, not its graph
        self.guard.watch(step, **losses)
        if step % 100 == 0:
            self.guard.check()
            sps, self.log_step, self.log_time = int((step - self.log_step) / (time.time() - self.log_time)), step, time.time()
            self.writer.add_scalar("charts/SPS", sps, step)
            weight = {} if self.weight is None else {"charts/exploration_weight": self.weight()}
            for key, value in {**losses, **scalars, **weight}.items():
                self.writer.add_scalar(key, float(value), step)

    def log(self, scalars: dict) -> None:
        """Scalars into tensorboard at the current step."""
        for key, value in scalars.items():
            self.writer.add_scalar(key, value, self.global_step)

    def test(self, policy, episodes: int, prefix: str):
        """The test protocol of evaluate.py: deterministic episodes on the run's test (or validation) seeds."""
        return evaluate.run_test_episodes(policy, self.args.env_id, self.args.seed, episodes, stream=self.args.test_stream,
                                          video_folder=self.videos, video_prefix=prefix)

    def score(self, returns) -> dict:
        """A test's numbers: with an expert, P_E against R_e and the normalised return; else return_stats."""
        if self.expert_return is None:
            return return_stats(returns)
        return evaluate.test_report(returns, self.expert_return, self.random_return)

    def periodic_test(self, policy) -> None:
        """Every --eval-every steps, a test into evals.csv, the eval/* scalars and the console; the training RNG
        is not touched."""
        step = self.global_step
        if not self.args.eval_every or step % self.args.eval_every:
            return
        returns = self.test(policy, self.args.eval_every_episodes, f"step{step}")
        report = self.score(returns)
        keys = [key for key in EVALS_HEADER[1:-1] if key in report]
        weight = "" if self.weight is None else self.weight()
        self.logs.test([step, *(report.get(key, "") for key in EVALS_HEADER[1:-1]), weight])
        for key in keys:
            self.writer.add_scalar(f"eval/{key}", report[key], step)
        print(f"test at step {step}: {describe(report)}", flush=True)

    def end_episode(self, info):
        """Log the episode (its environment return is for monitoring only), checkpoint when due, reset."""
        self.tape.end()
        self.episode += 1
        episode_return, episode_length = float(info["episode"]["r"]), int(info["episode"]["l"])
        self.training_returns.append(episode_return)
        self.writer.add_scalar("charts/episodic_return", episode_return, self.global_step)
        self.writer.add_scalar("charts/episodic_length", episode_length, self.global_step)
        self.logs.episode([self.episode, self.global_step, episode_return, episode_length,
                           *(() if self.weight is None else (self.weight(),))])
        if self.global_step - self.last_checkpoint_step >= self.args.checkpoint_every:
            self.save(None)
            self.last_checkpoint_step = self.global_step
        return self.reset()

    def after_step(self, obs) -> None:
        """A stop asked for is taken at once (the episode in flight is on the tape); the progress line when due."""
        if stop_requested():
            self.save(obs)
            raise stopped(self.global_step, self.dir)
        if self.console.due():
            last = f"{self.training_returns[-1]:.1f}" if self.training_returns else "-"
            self.console(self.global_step, f"{self.episode} episodes | last return {last} | {self.status()}")

    def save(self, obs) -> None:
        """The checkpoint: everything a resume needs to continue exactly, after a check that no weight is NaN."""
        modules = {key: m for key, m in self.networks.items() if isinstance(m, torch.nn.Module) and "target" not in key}
        self.guard.check(self.global_step, **{f"{key} weights": torch.cat([p.reshape(-1) for p in m.parameters()])
                                              for key, m in modules.items()})
        self.logs.flush()
        self.writer.flush()
        save_torch({"format": self.format, "script": self.script, "args": asdict(self.args),
                    **{key: m.state_dict() for key, m in self.networks.items()},
                    **{key: t.detach() for key, t in self.tensors.items()},
                    **({} if self.weight is None else {"exploration_weight": self.weight()}),
                    "replay_buffer": self.replay_buffer.state_dict(), "global_step": self.global_step,
                    "episode": self.episode, "reseeds": self.reseeds, "training_returns": self.training_returns,
                    "train_time_s": self.train_time(), "rng": rng_state(self.env), "episode_tape": self.tape.state_dict(),
                    "obs": obs}, self.checkpoint_path)
        self.guard.last_good_step = self.global_step

    def train_time(self) -> float:
        """Training wall time in seconds, summed over the resumed segments."""
        return self.train_time_s + time.time() - self.segment_start

    def finish(self, obs, model: dict, policy) -> float:
        """The final checkpoint (a larger --total-timesteps continues it), model.pt, and the final test into
        eval.json, with the expert policy's own test beside it where there is one. Returns the training wall time."""
        if self.global_step != self.last_checkpoint_step or self.checkpoint is None:
            self.save(obs)
        if stop_requested():  # asked for as the budget ran out: never dropped
            raise stopped(self.global_step, self.dir)
        train_time_s = self.train_time()
        catch_stop_signals(False)
        self.console.close()
        self.logs.close()
        self.env.close()
        save_torch({**model, "args": asdict(self.args)}, os.path.join(self.dir, "model.pt"), "the model")
        if self.args.eval_episodes > 0:
            returns = self.test(policy, self.args.eval_episodes, "final")
            numbers = self.score(returns)
            if self.expert_return is not None:
                numbers["expert_policy"] = evaluate.expert_policy_report(self.args.expert_path, self.expert_return)
            result = {"env_id": self.args.env_id, "seed": self.args.seed, "run_name": self.name, **numbers,
                      "returns": [float(r) for r in returns], "train_time_s": train_time_s,
                      "convergence_episode": evaluate.convergence_episode(self.training_returns)}
            write_json_atomic(os.path.join(self.dir, "eval.json"), result)
            for key in ("expert_surpassing_rate", "mean_return"):  # the final test: keys of its own
                if key in result:
                    self.writer.add_scalar(f"final/{key}", result[key], self.global_step)
            print(f"test: {describe(result)}", flush=True)
        self.writer.close()
        print(f"run folder: {self.dir}", flush=True)
        return train_time_s


def return_stats(returns) -> dict:
    """A test's numbers without an expert: the mean return, the reward SD and the episodes."""
    return {"mean_return": float(np.mean(returns)), "reward_sd": evaluate.reward_sd(returns), "episodes": len(returns)}


def describe(report: dict) -> str:
    """A test's numbers in one line: P_E and the normalised return where there is an expert."""
    if "expert_surpassing_rate" in report:
        return evaluate.format_report(report)
    return f"mean return {report['mean_return']:.1f} | reward SD {report['reward_sd']:.1f} | {report['episodes']} episodes"
