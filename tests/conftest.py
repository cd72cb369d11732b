"""Shared helpers: run a script of the project as a user would, in a scratch folder."""

import csv
import os
import subprocess
import sys

import pytest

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
