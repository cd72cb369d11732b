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
from dataclasses import asdict, fields
from typing import Optional

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter

from common.files import InputError, atomic_write, fail, write_json_atomic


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


EXTRAS_INSTALL = "pip install -r requirements-extras.txt -c constraints.txt"


def check_video(env_id: str, capture_video: bool) -> bool:
    """--capture-video: moviepy and a renderer that works here, headless included (MUJOCO_GL=egl unless
    set), or one line saying what is missing."""
    if not capture_video:
        return False
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import moviepy  # noqa: F401 (gymnasium's RecordVideo writes with it)
    except ImportError:
        raise InputError(f"--capture-video: writing videos needs the optional moviepy package: {EXTRAS_INSTALL}") from None
    import gymnasium as gym

    from common.envs import make_checked_env

    try:
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=0)
        frame = env.render()
        env.close()
    except gym.error.Error:  # not the renderer: the env id itself
        make_checked_env(env_id).close()
        raise
    except Exception as error:  # a GL backend that cannot start fails at the env's import or its first frame
        raise InputError(f"--capture-video: no working renderer for {env_id} (MUJOCO_GL={os.environ['MUJOCO_GL']}: {type(error).__name__}: "
                         f"{error}); install EGL (libegl1) or OSMesa (libosmesa6) and set MUJOCO_GL to egl or osmesa") from None  # fmt: skip
    if frame is None or getattr(frame, "size", 0) == 0:
        raise InputError(f"--capture-video: {env_id} renders no frame")
    return True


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

    def __init__(self, run_dir: str, episode_header: list[str], checkpoint: Optional[dict], with_evals: bool = True):
        episodes_path, evals_path = os.path.join(run_dir, "episodes.csv"), os.path.join(run_dir, "evals.csv")
        episode_rows, eval_rows = [episode_header], [EVALS_HEADER]
        if checkpoint is not None:
            episode, step = checkpoint["episode"], checkpoint["global_step"]
            episode_rows = _read_rows(episodes_path)[: episode + 1]
            if len(episode_rows) != episode + 1 or episode_rows[0] != episode_header:
                raise InputError(f"--resume {run_dir}: episodes.csv lacks rows of the checkpoint's {episode} episodes; the run cannot continue it")
            eval_rows += [row for row in _read_rows(evals_path)[1:] if row[:1] and row[0].isdigit() and int(row[0]) <= step]
        self.episode_file, self.episodes = _rewrite(episodes_path, episode_rows)
        self.files, self.evals = [self.episode_file], None
        if with_evals:
            self.eval_file, self.evals = _rewrite(evals_path, eval_rows)
            self.files.append(self.eval_file)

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
            self.names = list(quantities)
            self.bad = torch.zeros(len(self.names), dtype=torch.bool, device=self.device)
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
