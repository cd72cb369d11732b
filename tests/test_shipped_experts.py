"""The experts shipped in experts/: they load, match their json, and fit their environment."""

import glob
import json
import os

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import ROOT

from evaluate import deterministic_policy, load_experts

SHIPPED = sorted(glob.glob(os.path.join(ROOT, "experts", "*.json")))


def within_bounds(actions, space) -> bool:
    return bool(np.all(actions >= space.low - 1e-6) and np.all(actions <= space.high + 1e-6))


def test_every_shipped_json_has_its_data():
    assert SHIPPED, "no experts/*.json found"
    for path in SHIPPED:
        assert os.path.exists(path[: -len(".json")] + ".npz"), path


@pytest.mark.parametrize("json_path", SHIPPED, ids=[os.path.basename(p)[: -len(".json")] for p in SHIPPED])
def test_shipped_dataset_matches_its_json_and_env(json_path):
    meta = json.loads(open(json_path).read())
    env = gym.make(meta["env_id"])
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    data = load_experts(json_path[: -len(".json")] + ".npz", obs_dim, act_dim)
    assert os.path.getsize(json_path[: -len(".json")] + ".npz") <= 5 * 2**20
    assert 10 <= len(data["episode_returns"]) <= 25
    assert len(data["episode_returns"]) == meta["num_expert_episodes"] == len(meta["selected"])
    assert len(data["observations"]) == meta["num_transitions"] == data["episode_lengths"].sum()
    assert data["episode_returns"].tolist() == pytest.approx(meta["selected_returns"])
    assert meta["expert_mean_return"] == pytest.approx(data["episode_returns"].mean())
    assert meta["expert_return_sd"] == pytest.approx(data["episode_returns"].std())
    assert within_bounds(data["actions"], env.action_space)
    # every selected episode is one of its seed's recorded rollouts
    rollouts = {s["seed"]: s["rollout_returns"] for s in meta["per_seed"]}
    for chosen in meta["selected"]:
        assert rollouts[chosen["seed"]][chosen["episode"]] == pytest.approx(chosen["return"])
    assert len(meta["seeds"]) == len(meta["per_seed"])
    # the shipped actor fits the env and acts within its bounds
    checkpoint = torch.load(os.path.join(json_path[: -len(".json")], "model.pt"), weights_only=True)
    assert checkpoint["args"]["env_id"] == meta["env_id"] and checkpoint["args"]["seed"] == meta["best_seed"]
    action = deterministic_policy(checkpoint["actor"])(data["observations"][:5])
    assert action.shape == (5, act_dim)
    assert within_bounds(action, env.action_space)


@pytest.mark.parametrize("json_path", [p for p in SHIPPED if p.endswith("-medium.json")])
def test_a_medium_set_returns_40_to_60_percent_of_its_envs_shipped_set(json_path):
    """The medium sets of docs/experts.md: beatable experts, their D4RL score against the full set's within 0.4-0.6."""
    medium = json.loads(open(json_path).read())
    full = json.loads(open(os.path.join(ROOT, "experts", f"{medium['env_id']}.json")).read())
    score = (medium["expert_mean_return"] - full["random_return"]) / (full["expert_mean_return"] - full["random_return"])
    assert 0.4 <= score <= 0.6, f"{os.path.basename(json_path)}: {100 * score:.0f} % of the shipped set's"
