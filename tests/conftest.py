"""Shared helpers: run a script of the project as a user would, in a scratch folder."""

import contextlib
import csv
import io
import os
import random
import runpy
import signal
import subprocess
import sys

import numpy as np
import pytest
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def run_script(cwd, script, *flags, check=True, timeout=300):
    """`python <script> <flags>` in `cwd`; returns the CompletedProcess. `check` asserts exit code 0."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    result = subprocess.run(
        [sys.executable, os.path.join(ROOT, script), *map(str, flags)],
        cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env,
    )
    if check:
        assert result.returncode == 0, f"{script} failed ({result.returncode}):\n{result.stdout}\n{result.stderr}"
    return result


def run_checks_only(cwd, script, *flags, timeout=60):
    """`python <script> <flags>` in `cwd`, run in this process, for a command that must stop at its
    checks (a bad flag, file or checkpoint): the script's own `__main__` block runs (runpy) with its
    argv, working folder and stdout/stderr swapped in, which saves a fresh interpreter and its torch
    import (about 4 s a call). Returns a CompletedProcess as run_script does. The RNGs and torch's
    thread count are put back afterwards, and a command that gets past its checks fails the test after
    `timeout` s instead of training here."""
    command = [os.path.join(ROOT, script), *map(str, flags)]
    saved = (sys.argv, os.getcwd(), torch.get_num_threads(), torch.get_rng_state(), np.random.get_state(), random.getstate(),
             {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGALRM)})  # fmt: skip
    out, err, code = io.StringIO(), io.StringIO(), 0

    def too_long(*_):
        raise AssertionError(f"{' '.join(command)} ran past its checks")

    signal.signal(signal.SIGALRM, too_long)
    signal.alarm(timeout)
    try:
        sys.argv = command
        os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            runpy.run_path(command[0], run_name="__main__")
    except SystemExit as stop:
        code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
        if isinstance(stop.code, str):
            err.write(stop.code + "\n")
    finally:
        signal.alarm(0)
        sys.argv, folder, threads, torch_rng, numpy_rng, python_rng, handlers = saved
        os.chdir(folder)
        torch.set_num_threads(threads)
        torch.set_rng_state(torch_rng)
        np.random.set_state(numpy_rng)
        random.setstate(python_rng)
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    return subprocess.CompletedProcess(command, code, out.getvalue(), err.getvalue())


def only_run(folder, exp_name):
    """The one run folder of `exp_name` under folder/runs."""
    (run_dir,) = (folder / "runs").glob(f"*__{exp_name}__*")
    return run_dir


def csv_rows(path):
    with open(path) as file:
        return list(csv.reader(file))


def assert_input_error(result, *words):
    """Exit code 2, no traceback, one `error:` line on stderr that names each of `words`."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])


TINY_EXPERT_FLAGS = ("--num-seeds", 1, "--total-timesteps", 300, "--learning-starts", 200, "--batch-size", 64,
                     "--rollout-episodes", 2, "--num-expert-episodes", 2, "--torch-threads", 1)  # fmt: skip


@pytest.fixture(scope="session")
def tiny_experts(tmp_path_factory):
    """experts/<env>.npz made by generate_experts.py in a few hundred steps, one folder per env."""
    made = {}

    def make(env_id):
        if env_id not in made:
            folder = tmp_path_factory.mktemp(env_id.replace("-", "_"))
            run_script(folder, "generate_experts.py", "--env-id", env_id, *TINY_EXPERT_FLAGS)
            made[env_id] = folder
        return made[env_id]

    return make
