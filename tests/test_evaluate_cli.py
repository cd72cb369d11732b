"""evaluate.py's test protocol and CLI on a real checkpoint, and its answers to bad experts files."""

import json
import os

import numpy as np
import pytest
from conftest import ROOT, assert_input_error, run_checks_only, run_script

from evaluate import InputError, load_experts

ENV = "LunarLanderContinuous-v3"


def test_cli_writes_eval_json_next_to_the_checkpoint(tiny_experts):
    folder = tiny_experts(ENV)
    checkpoint = folder / "a_run" / "model.pt"
    checkpoint.parent.mkdir()
    checkpoint.write_bytes((folder / "experts" / ENV / "model.pt").read_bytes())
    result = run_script(folder, "evaluate.py", "--checkpoint", checkpoint, "--experts", f"experts/{ENV}.json", "--episodes", 3)
    report = json.loads((checkpoint.parent / "eval.json").read_text())
    meta = json.loads((folder / "experts" / f"{ENV}.json").read_text())
    assert report["episodes"] == 3 and len(report["returns"]) == 3
    assert report["expert_mean_return"] == pytest.approx(meta["expert_mean_return"])
    returns = np.array(report["returns"])
    assert report["mean_return"] == pytest.approx(returns.mean())
    assert report["reward_sd"] == pytest.approx(returns.std())
    assert report["expert_surpassing_rate"] == pytest.approx(100 * np.mean(returns > meta["expert_mean_return"]))
    random_return = meta["random_return"]  # the json's R_random, D4RL's floor
    assert report["random_return"] == random_return
    scale = meta["expert_mean_return"] - random_return  # a tiny expert may be no better than random: no scale
    expected = (returns.mean() - random_return) / scale if scale > 0 else float("nan")
    assert report["normalized_return"] == pytest.approx(expected, nan_ok=True)
    assert "P_E" in result.stdout and "reward SD" in result.stdout
    assert len(report["lengths"]) == len(report["terminated"]) == 3 and all(length >= 1 for length in report["lengths"])
    ended = sum(report["terminated"])
    assert f"episodes: {ended} terminated, {3 - ended} truncated at the time limit" in result.stdout
    # the protocol is deterministic: the same checkpoint and seed give the same returns
    run_script(folder, "evaluate.py", "--checkpoint", checkpoint, "--experts", f"experts/{ENV}.json", "--episodes", 3, "--overwrite")
    assert json.loads((checkpoint.parent / "eval.json").read_text())["returns"] == report["returns"]


def test_without_r_random_in_the_experts_json_the_cli_measures_it(tiny_experts, tmp_path):
    import evaluate

    folder = tiny_experts(ENV)
    meta = json.loads((folder / "experts" / f"{ENV}.json").read_text())
    del meta["random_return"]
    (tmp_path / f"{ENV}.json").write_text(json.dumps(meta))
    result = run_script(tmp_path, "evaluate.py", "--checkpoint", folder / "experts" / ENV / "model.pt", "--experts", f"{ENV}.json",
                        "--episodes", 2, "--out", "out")  # fmt: skip
    assert "records no random_return; R_random is measured here" in result.stderr
    report = json.loads((tmp_path / "out" / "eval.json").read_text())
    assert report["random_return"] == evaluate.random_policy_return(ENV, report["seed"])  # the test protocol's seeds
    scale = report["expert_mean_return"] - report["random_return"]
    expected = (report["mean_return"] - report["random_return"]) / scale if scale > 0 else float("nan")
    assert report["normalized_return"] == pytest.approx(expected, nan_ok=True) and "R_random" in result.stdout


def test_a_runs_eval_json_is_kept_unless_asked_and_videos_are_recorded(tmp_path, checkpoint, tiny_experts):
    pytest.importorskip("moviepy")
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.pt").write_bytes(checkpoint.read_bytes())
    (run / "eval.json").write_text('{"mean_return": 1.0}')
    experts = tiny_experts(ENV) / "experts" / f"{ENV}.json"
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", run / "model.pt", "--experts", experts, "--episodes", 1)
    assert_input_error(result, "eval.json exists", "--out", "--overwrite")
    assert (run / "eval.json").read_text() == '{"mean_return": 1.0}'
    run_script(tmp_path, "evaluate.py", "--checkpoint", run / "model.pt", "--experts", experts, "--episodes", 2, "--out", tmp_path / "watch",
               "--capture-video")  # fmt: skip
    assert len(list((tmp_path / "watch" / "videos").glob("*.mp4"))) == 2


def test_the_test_protocol_tells_a_termination_from_the_time_limit(monkeypatch):
    """On the toy env, odd episodes terminate at step 3 and even ones are cut by the 4-step limit."""
    import evaluate

    monkeypatch.syspath_prepend(ROOT)  # so that gym.make can import tests.toy_env
    endings = []
    returns = evaluate.run_test_episodes(lambda obs: np.full(1, 0.5, np.float32), "tests.toy_env:ToyEnding-v0", 1, 4, endings=endings)
    assert endings == [(3, True), (4, False), (3, True), (4, False)]
    assert returns == [1.5, 2.0, 1.5, 2.0]


def write_npz(path, **overrides):
    arrays = dict(observations=np.zeros((4, 8)), actions=np.zeros((4, 2)), next_observations=np.zeros((4, 8)),
                  terminations=np.array([0, 1, 0, 1]), episode_returns=np.array([1.0, 2.0]),
                  episode_lengths=np.array([2, 2]), episode_starts=np.array([0, 2]))  # fmt: skip
    arrays.update(overrides)
    np.savez(path, **{key: value for key, value in arrays.items() if value is not None})
    return path


BAD_FILES = {
    "lacks a key": (dict(actions=None), "no observations and actions under any known names"),
    "lacks the returns and the rewards to sum": (dict(episode_returns=None), "episode_returns"),
    "rewards of the wrong length": (dict(episode_returns=None, rewards=np.ones(3)), "cannot derive episode_returns"),
    "inconsistent shapes": (dict(actions=np.zeros((3, 2))), "inconsistent"),
    "holds NaN": (dict(observations=np.full((4, 8), np.nan)), "NaN"),
    "holds inf": (dict(episode_returns=np.array([1.0, np.inf])), "inf"),
    "lengths do not add up": (dict(episode_lengths=np.array([2, 3])), "episode_lengths"),
    "terminations not 0 or 1": (dict(terminations=np.array([0.0, 7.0, 0.0, 1.0])), "terminations"),
    "complex observations": (dict(observations=np.zeros((4, 8), dtype=complex)), "non-real"),
    "another env's spaces": (dict(observations=np.zeros((4, 11)), next_observations=np.zeros((4, 11))), "dimension"),
    "one transition": (dict(observations=np.zeros((1, 8)), actions=np.zeros((1, 2)), next_observations=np.zeros((1, 8)), terminations=np.ones(1),
                            episode_returns=np.ones(1), episode_lengths=np.ones(1), episode_starts=np.zeros(1)), "at least 2"),
    "an empty episode": (dict(episode_lengths=np.array([0, 4]), episode_starts=np.array([0, 0])), "shorter than 1 step"),
    "a termination mid-episode": (dict(terminations=np.array([1, 0, 0, 1])), "transition 0 terminates, but it is not the last step"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_experts_file_is_rejected(tmp_path, case):
    overrides, word = BAD_FILES[case]
    path = write_npz(tmp_path / "bad.npz", **overrides)
    with pytest.raises(InputError, match=word):
        load_experts(str(path), obs_dim=8, act_dim=2)


def test_good_experts_file_loads(tmp_path):
    data = load_experts(str(write_npz(tmp_path / "good.npz")), obs_dim=8, act_dim=2)
    assert data["episode_returns"].tolist() == [1.0, 2.0]


def test_actions_beyond_the_bounds_are_clipped_to_them_with_a_note(tmp_path, capsys):
    """A tool that stores its policy's unclipped samples: the env acted with the clipped actions."""
    actions = np.array([[0.5, -0.2], [3.0, 0.0], [0.0, -1.5], [1.0, -1.0]])
    path = str(write_npz(tmp_path / "wide.npz", actions=actions))
    assert np.array_equal(load_experts(path, 8, 2)["actions"], actions.astype(np.float32))  # no bounds: as stored
    data = load_experts(path, 8, 2, action_bounds=(np.array([-1.0, -1.0]), np.array([1.0, 1.0])))
    assert np.array_equal(data["actions"], np.clip(actions, -1, 1).astype(np.float32))
    assert "2 of 4 expert actions lie outside the action bounds (by up to 2)" in capsys.readouterr().err
    load_experts(path, 8, 2, action_bounds=(np.full(2, -5.0), np.full(2, 5.0)))
    assert capsys.readouterr().err == ""  # inside the bounds: no note, no change


def test_an_npz_whose_json_states_another_mean_is_refused(tmp_path):
    """Training reads R_e from the data, evaluate.py from the json: the two must agree at every entry point."""
    path = str(write_npz(tmp_path / "side.npz"))
    (tmp_path / "side.json").write_text(json.dumps({"env_id": ENV, "expert_mean_return": 1.5}))
    assert load_experts(path, 8, 2)["episode_returns"].mean() == 1.5
    (tmp_path / "side.json").write_text(json.dumps({"env_id": ENV, "expert_mean_return": 2.0}))
    with pytest.raises(InputError, match="side.json: expert_mean_return 2 is not the mean episode return 1.5 of .*side.npz"):
        load_experts(path, 8, 2)


OTHER_FORMATS = {"pickle": (b"\x80\x04\x95...", "a pickle"), "hdf5": (b"\x89HDF\r\n\x1a\n...", "HDF5"),
                 "text": (b"not an npz", r"it is neither an \.npz \(a zip of named arrays\) nor an HDF5 file$"),
                 "broken zip": (b"PK\x03\x04 cut short", r"cannot read experts file \(BadZipFile: "),
                 "empty": (b"", "cannot read experts file: the file is empty$")}


@pytest.mark.parametrize("kind", ["npy", *OTHER_FORMATS])
def test_an_experts_file_of_another_format_is_named(tmp_path, kind):
    """The refusal says what the file is, from its first bytes; a damaged zip gets numpy's own reason."""
    path = tmp_path / "other.npz"
    if kind == "npy":
        with open(path, "wb") as file:
            np.save(file, np.zeros(3))
    else:
        path.write_bytes(OTHER_FORMATS[kind][0])
    with pytest.raises(InputError, match="single .npy array" if kind == "npy" else OTHER_FORMATS[kind][1]):
        load_experts(str(path))


DERIVABLE = {  # case: (what the file holds instead, the lengths, starts and returns that follow)
    "no episode_starts": (dict(episode_starts=None, episode_lengths=np.array([1, 3], dtype=np.int32), terminations=np.array([1, 0, 0, 1])),
                          [1, 3], [0, 1], [1.0, 2.0]),
    "no episode_lengths": (dict(episode_lengths=None, episode_starts=np.array([0.0, 1.0]), terminations=np.array([1, 0, 0, 1])),
                           [1, 3], [0, 1], [1.0, 2.0]),
    "no episode_returns": (dict(episode_returns=None, rewards=np.array([0.5, 1.5, 2.0, 4.0])), [2, 2], [0, 2], [2.0, 6.0]),
}


@pytest.mark.parametrize("case", list(DERIVABLE))
def test_an_other_tools_file_has_its_missing_episode_arrays_derived(tmp_path, case):
    """Episode starts, lengths and returns each follow from the others, so a file that lacks one loads."""
    overrides, lengths, starts, returns = DERIVABLE[case]
    data = load_experts(str(write_npz(tmp_path / "other.npz", **overrides)), obs_dim=8, act_dim=2)
    assert data["episode_lengths"].tolist() == lengths and data["episode_starts"].tolist() == starts
    assert data["episode_returns"].tolist() == returns


@pytest.fixture
def checkpoint(tiny_experts):
    return tiny_experts(ENV) / "experts" / ENV / "model.pt"


def test_cli_missing_experts_file(tmp_path, checkpoint):
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", checkpoint, "--experts", "nope.json")
    assert_input_error(result, "nope.json", "not found")


def test_cli_unreadable_experts_file(tmp_path, checkpoint):
    (tmp_path / "garbage.npz").write_bytes(b"\x00not a zip file")
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", checkpoint, "--experts", "garbage.npz")
    assert_input_error(result, "garbage.npz", "cannot read")
    (tmp_path / "garbage.json").write_text("{not json")
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", checkpoint, "--experts", "garbage.json")
    assert_input_error(result, "garbage.json", "cannot read")


def test_cli_experts_of_another_env(tmp_path, checkpoint, tiny_experts):
    hopper = tiny_experts("Hopper-v5") / "experts"
    for name in ("Hopper-v5.json", "Hopper-v5.npz"):
        result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", checkpoint, "--experts", hopper / name)
        assert_input_error(result, name)


def test_cli_bad_npz_through_the_cli(tmp_path, checkpoint):
    path = write_npz(tmp_path / "nan.npz", observations=np.full((4, 8), np.nan))
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", checkpoint, "--experts", path)
    assert_input_error(result, "nan.npz", "NaN")


def test_cli_missing_checkpoint(tmp_path):
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", "nope.pt", "--experts", "x.json")
    assert_input_error(result, "nope.pt")


def test_cli_checkpoints_it_cannot_use(tmp_path, checkpoint, tiny_experts):
    """A truncated file, an actor of another shape of network, and args without the env: one line each."""
    import torch

    experts = tiny_experts(ENV) / "experts" / f"{ENV}.json"
    (tmp_path / "truncated.pt").write_bytes(checkpoint.read_bytes()[:1000])
    state = torch.load(checkpoint, weights_only=True)
    torch.save({**state, "actor": {"net.0.weight": torch.zeros(2, 2)}}, tmp_path / "foreign_actor.pt")
    torch.save({**state, "args": {}}, tmp_path / "no_env.pt")
    torch.save({**state, "actor": {**state["actor"], "trunk.2.weight": torch.zeros(256, 64)}}, tmp_path / "unchained.pt")
    torch.save({**state, "actor": {**state["actor"], "mean.bias": torch.full_like(state["actor"]["mean.bias"], float("nan"))}},
               tmp_path / "nan_actor.pt")  # fmt: skip
    cases = [("truncated.pt", ["cannot read"]), ("foreign_actor.pt", ["not this project's"]), ("no_env.pt", ["--env-id"]),
             ("unchained.pt", ["not this project's"]), ("nan_actor.pt", ["not finite"])]  # fmt: skip
    for name, words in cases:
        result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", tmp_path / name, "--experts", experts, "--episodes", 1)
        assert_input_error(result, name, *words)


def test_cli_refuses_a_json_whose_mean_is_not_its_data_s(tmp_path, checkpoint, tiny_experts):
    source = tiny_experts(ENV) / "experts"
    (tmp_path / "side.npz").write_bytes((source / f"{ENV}.npz").read_bytes())
    meta = json.loads((source / f"{ENV}.json").read_text())
    (tmp_path / "side.json").write_text(json.dumps({**meta, "expert_mean_return": meta["expert_mean_return"] + 50.0}))
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", checkpoint, "--experts", "side.json", "--episodes", 1)
    assert_input_error(result, "side.json", "is not the mean episode return")


def test_cli_an_env_id_whose_module_does_not_import(tmp_path, checkpoint):
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", checkpoint, "--experts", "x.json", "--env-id", "nomodule:Thing-v0")
    assert_input_error(result, "--env-id", "nomodule:Thing-v0")


def test_re_evaluating_a_run_keeps_what_its_eval_json_says_about_training(tmp_path, checkpoint, tiny_experts):
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.pt").write_bytes(checkpoint.read_bytes())
    (run / "eval.json").write_text(json.dumps({"run_name": "r", "convergence_episode": 42, "mean_return": -1.0}))
    experts = tiny_experts(ENV) / "experts" / f"{ENV}.json"
    run_script(tmp_path, "evaluate.py", "--checkpoint", run / "model.pt", "--experts", experts, "--episodes", 1, "--overwrite")
    report = json.loads((run / "eval.json").read_text())
    assert report["run_name"] == "r" and report["convergence_episode"] == 42
    assert len(report["returns"]) == 1 and report["mean_return"] == pytest.approx(report["returns"][0])
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    result = run_checks_only(tmp_path, "evaluate.py", "--checkpoint", run / "checkpoint.pt", "--experts", experts)
    assert_input_error(result, "checkpoint.pt", "evaluate its model.pt")


def test_re_evaluating_a_run_carries_the_expert_policy_s_yardstick(tmp_path, checkpoint, tiny_experts):
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.pt").write_bytes(checkpoint.read_bytes())
    experts = tiny_experts(ENV) / "experts" / f"{ENV}.json"
    r_e = json.loads(experts.read_text())["expert_mean_return"]
    yardstick = experts.parent / ENV / "eval.json"
    yardstick.write_text(json.dumps({"seed": 7, "returns": [r_e + 1.0, r_e - 3.0], "expert_mean_return": r_e}))
    run_script(tmp_path, "evaluate.py", "--checkpoint", run / "model.pt", "--experts", experts, "--episodes", 1)
    expert_policy = json.loads((run / "eval.json").read_text())["expert_policy"]
    assert expert_policy["seed"] == 7 and expert_policy["expert_surpassing_rate"] == 50.0
    assert expert_policy["mean_return"] == pytest.approx(r_e - 1.0)


# experts files in the field's other conventions


def transitions(n=5, obs_dim=8, act_dim=2):
    rng = np.random.default_rng(0)
    return {"observations": rng.normal(size=(n, obs_dim)), "actions": rng.uniform(-1, 1, (n, act_dim)), "next_observations": rng.normal(size=(n, obs_dim))}


def test_an_sb3_style_boolean_episode_starts_mask(tmp_path):
    path = tmp_path / "sb3.npz"
    np.savez(path, **transitions(), terminations=np.array([0, 0, 1, 0, 0]), episode_starts=np.array([True, False, False, True, False]),
             rewards=np.array([1.0, 1.0, 1.0, 2.0, 2.0]))  # fmt: skip
    data = load_experts(str(path), 8, 2)
    assert data["episode_starts"].tolist() == [0, 3] and data["episode_lengths"].tolist() == [3, 2]
    assert data["episode_returns"].tolist() == [3.0, 4.0]


def test_d4rl_style_terminals_and_timeouts(tmp_path):
    path = tmp_path / "d4rl.npz"
    np.savez(path, **transitions(6), terminals=np.array([0, 1, 0, 0, 0, 0]), timeouts=np.array([0, 0, 0, 0, 1, 0]),
             rewards=np.arange(6.0))  # fmt: skip
    data = load_experts(str(path), 8, 2)
    # ends after step 1 (terminal) and step 4 (timeout); the last step, which ends nothing, is dropped
    assert data["episode_starts"].tolist() == [0, 2] and data["episode_lengths"].tolist() == [2, 3]
    assert data["terminations"].tolist() == [0, 1, 0, 0, 0] and data["episode_returns"].tolist() == [1.0, 9.0]


def test_an_unfinished_last_episode_stays_out_of_the_expert_mean(tmp_path, capsys):
    """Two whole episodes of return 12.8 and 5 steps cut off mid-episode with reward 1e5 each: R_e stays 12.8."""
    path = tmp_path / "cut_off.npz"
    rewards = np.concatenate([np.full(4, 3.2), np.full(4, 3.2), np.full(5, 1e5)])
    timeouts = np.zeros(13)
    timeouts[[3, 7]] = 1
    np.savez(path, **transitions(13), terminals=np.zeros(13), timeouts=timeouts, rewards=rewards)
    data = load_experts(str(path), 8, 2)
    assert data["episode_returns"] == pytest.approx([12.8, 12.8]) and data["observations"].shape[0] == 8
    note = [line for line in capsys.readouterr().err.splitlines() if "unfinished" in line]
    assert len(note) == 1 and "last 5 step(s)" in note[0]


def test_minari_style_terminations_and_truncations(tmp_path):
    path = tmp_path / "flat_minari.npz"
    np.savez(path, **transitions(), terminations=np.array([0, 0, 1, 0, 0]), truncations=np.array([0, 0, 0, 0, 1]), rewards=np.ones(5))
    data = load_experts(str(path), 8, 2)
    assert data["episode_starts"].tolist() == [0, 3] and data["episode_returns"].tolist() == [3.0, 2.0]


def test_a_dataset_without_episode_boundaries_gets_one_line(tmp_path):
    path = tmp_path / "no_boundaries.npz"
    np.savez(path, **transitions(), terminations=np.zeros(5), rewards=np.ones(5))
    with pytest.raises(InputError, match="no episode boundaries: give episode_starts or episode_lengths, or per-step terminations and truncations"):
        load_experts(str(path), 8, 2)


def test_the_recheck_of_a_shipped_actor_never_writes_over_the_tracked_yardstick(tmp_path):
    shipped = os.path.join(ROOT, "experts", "LunarLanderContinuous-v3")
    before = open(os.path.join(shipped, "eval.json"), "rb").read()
    result = run_script(tmp_path, "evaluate.py", "--checkpoint", os.path.join(shipped, "model.pt"),
                        "--experts", os.path.join(ROOT, "experts", "LunarLanderContinuous-v3.json"), "--episodes", 2)  # fmt: skip
    assert open(os.path.join(shipped, "eval.json"), "rb").read() == before
    report = json.loads((tmp_path / "recheck" / "LunarLanderContinuous-v3" / "eval.json").read_text())
    assert report["episodes"] == 2 and "recheck/LunarLanderContinuous-v3/eval.json" in result.stdout
    run_script(tmp_path, "evaluate.py", "--checkpoint", os.path.join(shipped, "model.pt"),
               "--experts", os.path.join(ROOT, "experts", "LunarLanderContinuous-v3.json"), "--episodes", 2, "--out", tmp_path / "named")  # fmt: skip
    assert json.loads((tmp_path / "named" / "eval.json").read_text())["returns"] == report["returns"]


def test_help_names_the_report_subcommand(capsys):
    import evaluate

    with pytest.raises(SystemExit) as stop:
        evaluate.main(["--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert "--checkpoint" in out and "evaluate.py report --runs" in out
