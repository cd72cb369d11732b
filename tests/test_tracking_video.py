"""CleanRL's first flags: --track (Weights & Biases, tested offline) and --capture-video (headless), with
one-line errors when their optional packages or a renderer are missing."""

import importlib.util
import os
import subprocess
import sys

import pytest
from conftest import ROOT, assert_input_error

SHORT = ("--total-timesteps", 300, "--learning-starts", 100, "--batch-size", 32, "--eval-episodes", 1, "--eval-every", 0, "--torch-threads", 1)
BLOCK = ("import os, sys, runpy; sys.modules[sys.argv[1]] = None; sys.argv = sys.argv[2:]; "
         "sys.path.insert(0, os.path.dirname(sys.argv[0])); runpy.run_path(sys.argv[0], run_name='__main__')")  # fmt: skip


def run(cwd, *args, check=True, **env):
    result = subprocess.run([sys.executable, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600,
                            env={**os.environ, "PYTHONWARNINGS": "ignore", **env})  # fmt: skip
    if check:
        assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    return result


def test_track_writes_an_offline_wandb_run_with_the_config_and_scalars(tiny_experts):
    pytest.importorskip("wandb")
    folder = tiny_experts("LunarLanderContinuous-v3")
    run(folder, os.path.join(ROOT, "td3_sac_gail_fixed.py"), "--env-id", "LunarLanderContinuous-v3", *SHORT, "--track", "--exp-name", "tracked",
        WANDB_MODE="offline")  # fmt: skip
    (run_dir,) = (folder / "runs").glob("*__tracked__*")
    (offline,) = (run_dir / "wandb").glob("offline-run-*")
    (log,) = offline.glob("run-*.wandb")  # the offline run's record, which `wandb sync` uploads
    record = log.read_bytes()
    for expected in (b"exploration_weight", b"LunarLanderContinuous-v3", b"charts/episodic_return", b"losses/qf_loss"):
        assert expected in record, expected  # the config and the synced tensorboard scalars


@pytest.mark.parametrize("env_id", ["LunarLanderContinuous-v3", "Hopper-v5"])
def test_capture_video_records_the_first_test_episode(tiny_experts, env_id):
    pytest.importorskip("moviepy")
    folder = tiny_experts(env_id)
    run(folder, os.path.join(ROOT, "td3_sac_gail_fixed.py"), "--env-id", env_id, *SHORT, "--capture-video", "--exp-name", "video")
    (run_dir,) = (folder / "runs").glob("*__video__*")
    (video,) = (run_dir / "videos").glob("final-episode-0.mp4")
    assert video.stat().st_size > 1000


def test_missing_optional_packages_and_renderers_get_one_line(tmp_path):
    script = os.path.join(ROOT, "td3_sac_gail_fixed.py")
    result = run(tmp_path, "-c", BLOCK, "wandb", script, "--env-id", "Hopper-v5", "--track", check=False)
    assert_input_error(result, "--track", "wandb package", "requirements-extras.txt")
    result = run(tmp_path, "-c", BLOCK, "moviepy", script, "--env-id", "Hopper-v5", "--capture-video", check=False)
    assert_input_error(result, "--capture-video", "moviepy package")
    if importlib.util.find_spec("moviepy") is not None:
        result = run(tmp_path, script, "--env-id", "Hopper-v5", "--capture-video", check=False, MUJOCO_GL="osmesa")
        assert_input_error(result, "--capture-video: no working renderer for Hopper-v5", "MUJOCO_GL=osmesa")
    assert not (tmp_path / "runs").exists()
