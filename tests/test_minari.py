"""Minari, Farama's standard for expert and offline data: a dataset made with minari's own DataCollector
trains a GAIL script, our npz goes to Minari and back unchanged, and bad ids get one line. No hub download:
everything lives in a temporary local Minari root."""

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from conftest import ROOT, TINY_EXPERT_FLAGS, assert_input_error

minari = pytest.importorskip("minari")
pytest.importorskip("jax")  # minari[create]: the DataCollector
LL = "LunarLanderContinuous-v3"


def run(cwd, root, *args, check=True):
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "MINARI_DATASETS_PATH": str(root)}
    result = subprocess.run([sys.executable, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600, env=env)
    if check:
        assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """Three random LunarLander episodes recorded with DataCollector as test/ll-random-v0."""
    root = tmp_path_factory.mktemp("minari_root")
    code = (
        "import gymnasium as gym\nfrom minari import DataCollector\n"
        f"env = DataCollector(gym.make('{LL}'))\n"
        "for seed in range(3):\n    env.reset(seed=seed)\n    done = False\n"
        "    while not done:\n        _, _, terminated, truncated, _ = env.step(env.action_space.sample())\n        done = terminated or truncated\n"
        "env.create_dataset(dataset_id='test/ll-random-v0', algorithm_name='random')\n"
    )  # fmt: skip
    run(root, root, "-c", code)
    return root


def test_a_datacollector_dataset_trains_a_gail_script_by_id_and_by_path(collected, tmp_path):
    for name, spec in (("by_id", "test/ll-random-v0"), ("by_path", collected / "test" / "ll-random-v0")):
        run(tmp_path, collected, os.path.join(ROOT, "td3_sac_gail_fixed.py"), "--env-id", LL, "--expert-path", spec, "--exp-name", name,
            "--total-timesteps", 300, "--learning-starts", 100, "--batch-size", 32, "--eval-episodes", 1, "--eval-every", 0, "--torch-threads", 1)  # fmt: skip
        (run_dir,) = (tmp_path / "runs").glob(f"*__{name}__*")
        report = json.loads((run_dir / "eval.json").read_text())
        assert report["episodes"] == 1 and report["expert_policy"] is None  # a Minari dataset ships no expert actor


def test_the_minari_reader_gives_the_collected_transitions(collected, monkeypatch):
    from common.expert_data import load_minari_experts

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(collected))
    data = load_minari_experts("test/ll-random-v0", 8, 2, LL)
    dataset = minari.load_dataset("test/ll-random-v0")
    episodes = list(dataset.iterate_episodes())
    assert data["episode_lengths"].tolist() == [len(e.actions) for e in episodes]
    np.testing.assert_allclose(data["episode_returns"], [e.rewards.sum() for e in episodes], rtol=1e-6)
    first = episodes[0]
    np.testing.assert_allclose(data["observations"][: len(first.actions)], first.observations[:-1])
    np.testing.assert_allclose(data["next_observations"][: len(first.actions)], first.observations[1:])
    assert data["terminations"][len(first.actions) - 1] == float(first.terminations[-1])


def test_our_experts_go_to_minari_and_back_unchanged(tmp_path):
    from common.expert_data import EXPERT_KEYS, load_experts, load_minari_experts

    root = tmp_path / "root"
    run(tmp_path, root, os.path.join(ROOT, "generate_experts.py"), "--env-id", LL, *TINY_EXPERT_FLAGS, "--minari-dataset-id", "ours/ll-tiny-v0")
    npz = load_experts(str(tmp_path / "experts" / f"{LL}.npz"), 8, 2, LL)
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        back = load_minari_experts("ours/ll-tiny-v0", 8, 2, LL)
        dataset = minari.load_dataset("ours/ll-tiny-v0")
    finally:
        del os.environ["MINARI_DATASETS_PATH"]
    for key in EXPERT_KEYS:
        np.testing.assert_allclose(back[key], npz[key], rtol=1e-6, err_msg=key)
    provenance = json.loads(dataset.storage.metadata["description"])
    assert provenance["expert_mean_return"] == pytest.approx(npz["episode_returns"].mean()) and "generate_experts.py" in provenance["command"]
    assert dataset.spec.env_spec.id == LL
    # the same id again is refused before any training, unless --overwrite
    again = run(tmp_path, root, os.path.join(ROOT, "generate_experts.py"), "--env-id", LL, *TINY_EXPERT_FLAGS, "--minari-dataset-id",
                "ours/ll-tiny-v0", "--output-dir", "elsewhere", check=False)  # fmt: skip
    assert_input_error(again, "--minari-dataset-id ours/ll-tiny-v0", "--overwrite")


def test_bad_minari_input_gets_one_line(collected, tmp_path):
    script = os.path.join(ROOT, "td3_sac_gail_fixed.py")
    unknown = run(tmp_path, collected, script, "--env-id", LL, "--expert-path", "test/missing-v0", check=False)
    assert_input_error(unknown, "test/missing-v0", "no Minari dataset of that id in the local root")
    other_env = run(tmp_path, collected, script, "--env-id", "Hopper-v5", "--expert-path", "test/ll-random-v0", check=False)
    assert_input_error(other_env, f"recorded on {LL}, not Hopper-v5")
    # without the minari package: the install command, in one line
    blocked = ("import os, sys, runpy; sys.modules['minari'] = None; sys.argv = sys.argv[1:]; "
               "sys.path.insert(0, os.path.dirname(sys.argv[0])); runpy.run_path(sys.argv[0], run_name='__main__')")
    missing = run(tmp_path, collected, "-c", blocked, script, "--env-id", LL, "--expert-path", "test/ll-random-v0", check=False)
    assert_input_error(missing, "minari package", "requirements-extras.txt")


def test_a_shipped_set_exports_to_minari_with_rewards_replayed_from_its_episodes(tmp_path):
    """The shipped npz holds no rewards: export-minari replays each episode from its recorded seed with its
    actions, which must give back every stored observation, and the rewards must sum to the stored returns."""
    from common.expert_data import EXPERT_KEYS, load_experts, load_minari_experts

    root = tmp_path / "root"
    run(ROOT, root, os.path.join(ROOT, "generate_experts.py"), "export-minari", "--env-id", LL, "--dataset-id", "shipped/ll-v0")
    shipped = load_experts(os.path.join(ROOT, "experts", f"{LL}.npz"), 8, 2, LL)
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        back = load_minari_experts("shipped/ll-v0", 8, 2, LL)
        episodes = list(minari.load_dataset("shipped/ll-v0").iterate_episodes())
    finally:
        del os.environ["MINARI_DATASETS_PATH"]
    for key in EXPERT_KEYS:
        np.testing.assert_allclose(back[key], shipped[key], rtol=1e-6, err_msg=key)
    np.testing.assert_allclose([episode.rewards.sum() for episode in episodes], shipped["episode_returns"], rtol=1e-9)
    # a stored observation that the env does not give back: refused, nothing exported
    tampered = tmp_path / "experts"
    tampered.mkdir()
    with np.load(os.path.join(ROOT, "experts", f"{LL}.npz")) as npz:
        arrays = {key: npz[key].copy() for key in npz.files}
    arrays["observations"][5, 0] += 1e-3
    np.savez(tampered / f"{LL}.npz", **arrays)
    (tampered / f"{LL}.json").write_text(open(os.path.join(ROOT, "experts", f"{LL}.json")).read())
    refused = run(tmp_path, root, os.path.join(ROOT, "generate_experts.py"), "export-minari", "--env-id", LL, "--experts-dir", tampered,
                  "--dataset-id", "tampered/ll-v0", check=False)  # fmt: skip
    assert_input_error(refused, "does not replay to its stored observations")
