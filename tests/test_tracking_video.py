"""CleanRL's first flags: --track (Weights & Biases, tested offline) and --capture-video (headless), with
one-line errors when their optional packages or a renderer are missing."""

import collections
import importlib.util
import os
import subprocess
import sys

import pytest
from conftest import ROOT, assert_input_error, csv_rows

SHORT = ("--total-timesteps", 300, "--learning-starts", 100, "--batch-size", 32, "--eval-episodes", 1, "--eval-every", 0, "--torch-threads", 1)
BLOCK = ("import os, sys, runpy; sys.modules[sys.argv[1]] = None; sys.argv = sys.argv[2:]; "
         "sys.path.insert(0, os.path.dirname(sys.argv[0])); runpy.run_path(sys.argv[0], run_name='__main__')")  # fmt: skip


def run(cwd, *args, check=True, **env):
    result = subprocess.run([sys.executable, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600,
                            env={**os.environ, "PYTHONWARNINGS": "ignore", **env})  # fmt: skip
    if check:
        assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    return result


def wandb_records(path):
    """The records of a W&B transaction log (run-<id>.wandb), parsed with W&B's own protobuf schema: a 7-byte
    header, then LevelDB-style log records (CRC 4 bytes, length 2, type 1) in 32 KiB blocks."""
    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    pos, pending = 7, b""
    while pos + 7 <= len(data):
        if 32768 - pos % 32768 < 7:  # a block's tail too short for a header is padding
            pos += 32768 - pos % 32768
            continue
        length, kind = int.from_bytes(data[pos + 4 : pos + 6], "little"), data[pos + 6]
        pending, pos = pending + data[pos + 7 : pos + 7 + length], pos + 7 + length
        if kind in (1, 4):  # a full record, or the last piece of one
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            yield record


def test_track_logs_every_scalar_once_and_keeps_wandb_out_of_the_run_folder(tiny_experts):
    pytest.importorskip("wandb")
    folder = tiny_experts("LunarLanderContinuous-v3")
    run(folder, os.path.join(ROOT, "td3_sac_gail_fixed.py"), "--env-id", "LunarLanderContinuous-v3", *SHORT[:-6], "--total-timesteps", 1500,
        "--eval-episodes", 2, "--eval-every", 500, "--eval-every-episodes", 1, "--torch-threads", 1, "--track", "--exp-name", "tracked",
        WANDB_MODE="offline")  # fmt: skip
    (run_dir,) = (folder / "runs").glob("*__tracked__*")
    assert not list(run_dir.rglob("*wandb*")), "W&B's files inside the folder it syncs"
    (log,) = (folder / "runs" / "wandb").glob("offline-run-*/run-*.wandb")  # the offline run, which `wandb sync` uploads
    counts, config = collections.Counter(), {}
    for record in wandb_records(log):
        if record.WhichOneof("record_type") == "history":
            counts.update(item.key or "/".join(item.nested_key) for item in record.history.item)
        elif record.WhichOneof("record_type") == "run":
            config.update({item.key or "/".join(item.nested_key): item.value_json for item in record.run.config.update})
    episodes, tests = (len(csv_rows(run_dir / name)) - 1 for name in ("episodes.csv", "evals.csv"))
    assert episodes > 3 and counts["charts/episodic_return"] == episodes  # once per episode
    assert tests == 3 and counts["eval/mean_return"] == tests and counts["final/mean_return"] == 1
    assert "exploration_weight" in config and "LunarLanderContinuous-v3" in config["env_id"]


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
