"""Something learns: a GAIL run on a toy task reaches a stated share of its expert in a stated number of steps."""

import json
import os

import gymnasium as gym
import numpy as np
from conftest import ROOT, only_run, run_script

import evaluate
from common.expert_data import save_experts

TOY = "tests.toy_env:ToyTarget-v0"


def toy_experts(folder, episodes=10):
    """The toy expert (a = x) for `episodes` 20-step episodes, with R_e = 20 and R_random measured."""
    env = gym.make(TOY)
    rows = {key: [] for key in ("observations", "actions", "next_observations")}
    for episode in range(episodes):
        obs, _ = env.reset(seed=1000 + episode)
        for _ in range(20):
            next_obs, _, _, _, _ = env.step(obs)
            for key, value in zip(rows, (obs, obs, next_obs)):
                rows[key].append(value)
            obs = next_obs
    data = {key: np.array(value, np.float32) for key, value in rows.items()}
    data.update(terminations=np.zeros(20 * episodes, np.float32), episode_returns=np.full(episodes, 20.0),
                episode_lengths=np.full(episodes, 20), episode_starts=np.arange(0, 20 * episodes, 20))
    meta = {"env_id": TOY, "expert_mean_return": 20.0, "random_return": evaluate.random_policy_return(TOY, 1)}
    return save_experts(str(folder), TOY, data, meta, name="toy")[0], meta


def test_gail_on_the_toy_task_reaches_most_of_the_expert_in_4000_steps(tmp_path):
    os.environ["PYTHONPATH"] = ROOT  # so that gym.make can import tests.toy_env in the run
    experts, meta = toy_experts(tmp_path)
    assert meta["random_return"] < 8.0  # |a - x| of random actions is 2/3 on average: about 6.7
    run_script(tmp_path, "td3_sac_gail_fixed.py", "--env-id", TOY, "--expert-path", experts, "--total-timesteps", 4000,
               "--learning-starts", 500, "--batch-size", 64, "--hidden-dim", 64, "--disc-hidden-dim", 32,
               "--eval-every", 0, "--eval-episodes", 10, "--torch-threads", 1, "--exp-name", "learns")
    report = json.loads((only_run(tmp_path, "learns") / "eval.json").read_text())
    assert report["random_return"] == meta["random_return"]
    assert report["normalized_return"] >= 0.7, report["normalized_return"]  # (R - R_random) / (R_e - R_random)
