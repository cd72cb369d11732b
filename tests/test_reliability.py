"""Interruption, resume, determinism, the NaN guard and bad checkpoints, on real runs."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch
from conftest import ROOT, assert_input_error, csv_rows, only_run, run_checks_only, run_script

import td3_sac_gail_fixed as fixed
from common import experiment
from common.files import InputError

GAIL_RUN = ("--env-id", "Hopper-v5", "--total-timesteps", 900, "--learning-starts", 100, "--batch-size", 64,
            "--eval-episodes", 0, "--torch-threads", 1, "--seed", 3)  # fmt: skip


def interrupt_when(command, cwd, ready):
    """Start `command`, send SIGINT once `ready()` holds, and return the finished process."""
    process = subprocess.Popen([sys.executable, *command], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while process.poll() is None and not ready(process) and time.time() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, "the run ended before it could be interrupted"
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    return process.returncode, stdout, stderr


def catches_sigterm(pid: int) -> bool:
    """Whether the process has its own SIGTERM handler: the scripts install one as their training loop starts."""
    with open(f"/proc/{pid}/status") as status:
        caught = next(int(line.split()[1], 16) for line in status if line.startswith("SigCgt:"))
    return bool(caught & 1 << (signal.SIGTERM - 1))


def training_for(seconds: float):
    """Ready `seconds` after the run's loop has begun, however long its set-up took on this machine."""
    began = []
    def ready(process):
        if not began and catches_sigterm(process.pid):
            began.append(time.time())
        return bool(began) and time.time() - began[0] > seconds
    return ready


def learning_has_started(run_glob):
    def ready(process):
        files = list(run_glob())
        if not files:
            return False
        rows = csv_rows(files[0])
        return len(rows) > 1 and int(rows[-1][1]) > 300
    return ready


def test_sigint_then_resume_matches_an_uninterrupted_run(tiny_experts):
    folder = tiny_experts("Hopper-v5")
    flags = (*GAIL_RUN, "--adapt-window", 50, "--eval-every", 200, "--eval-every-episodes", 1)
    run_script(folder, "td3_sac_gail_adaptive.py", *flags, "--exp-name", "straight")
    straight = only_run(folder, "straight")

    script = os.path.join(ROOT, "td3_sac_gail_adaptive.py")
    code, _, stderr = interrupt_when([script, *map(str, flags), "--exp-name", "cut"], folder,
                                     learning_has_started(lambda: (folder / "runs").glob("*__cut__*/episodes.csv")))  # fmt: skip
    cut = only_run(folder, "cut")
    assert code == 130 and f"--resume {os.path.join('runs', cut.name)}" in stderr
    stopped_at = torch.load(cut / "checkpoint.pt", weights_only=False)["global_step"]
    assert 300 < stopped_at < 900 and not (cut / "model.pt").exists()

    run_script(folder, "td3_sac_gail_adaptive.py", "--resume", cut)
    assert csv_rows(cut / "episodes.csv") == csv_rows(straight / "episodes.csv")  # no episode duplicated or dropped
    assert csv_rows(cut / "evals.csv") == csv_rows(straight / "evals.csv")  # nor a periodic test
    assert [int(row[0]) for row in csv_rows(cut / "evals.csv")[1:]] == [200, 400, 600, 800]
    final_cut, final_straight = (torch.load(d / "checkpoint.pt", weights_only=False) for d in (cut, straight))
    assert final_cut["global_step"] == final_straight["global_step"] == 900
    assert final_cut["episode"] == final_straight["episode"]
    assert final_cut["exploration_weight"] == final_straight["exploration_weight"]
    for key in ("actor", "qf", "discriminator"):
        for name, value in final_straight[key].items():
            assert torch.equal(value, final_cut[key][name]), (key, name)


@pytest.mark.parametrize("script", ["td3_sac.py", "td3_sac_gail_fixed.py", "td3_sac_gail_adaptive.py"])
def test_a_run_continued_from_its_final_mid_episode_checkpoint_matches_a_longer_run(tiny_experts, script):
    """The budget ends mid-episode; a larger --total-timesteps continues that episode, not a new one, so the
    episodes and the replay buffer are those of one run as long."""
    folder = tiny_experts("Hopper-v5")
    flags = ("--env-id", "Hopper-v5", "--learning-starts", 100, "--batch-size", 32, "--eval-episodes", 0, "--eval-every", 0,
             "--torch-threads", 1, "--seed", 2, *(("--adapt-window", 50) if "adaptive" in script else ()))
    names = [f"{name}_{script[:-3]}" for name in ("short", "long")]
    run_script(folder, script, *flags, "--total-timesteps", 450, "--exp-name", names[1])
    run_script(folder, script, *flags, "--total-timesteps", 307, "--exp-name", names[0])
    short, long = only_run(folder, names[0]), only_run(folder, names[1])
    assert torch.load(short / "checkpoint.pt", weights_only=False)["episode_tape"]["actions"], "307 should end mid-episode"
    run_script(folder, script, "--resume", short, "--total-timesteps", 450)
    assert csv_rows(short / "episodes.csv") == csv_rows(long / "episodes.csv")
    buffers = [torch.load(run / "checkpoint.pt", weights_only=False)["replay_buffer"] for run in (short, long)]
    assert all(torch.equal(buffers[0][key], buffers[1][key]) for key in ("obs", "actions", "next_obs", "terminations"))


def test_the_first_ctrl_c_stops_mid_episode_and_the_run_resumes_exactly(tiny_experts):
    """HalfCheetah's episodes last 1000 steps: the stop comes at the next step, not at the episode's end."""
    folder = tiny_experts("HalfCheetah-v5")
    flags = ("--env-id", "HalfCheetah-v5", "--total-timesteps", 1200, "--learning-starts", 100, "--batch-size", 32,
             "--eval-episodes", 0, "--eval-every", 0, "--torch-threads", 1)
    run_script(folder, "td3_sac_gail_fixed.py", *flags, "--exp-name", "cheetah_straight")
    script = os.path.join(ROOT, "td3_sac_gail_fixed.py")
    code, _, stderr = interrupt_when([script, *map(str, flags), "--exp-name", "cheetah_cut"], folder, training_for(0.3))
    cut = only_run(folder, "cheetah_cut")
    checkpoint = torch.load(cut / "checkpoint.pt", weights_only=False)
    assert code == 130 and "press Ctrl-C again to stop at once" in stderr and f"python {script} --resume" in stderr
    assert checkpoint["global_step"] < 1000 and checkpoint["episode_tape"]["actions"]  # mid-episode
    run_script(folder, "td3_sac_gail_fixed.py", "--resume", cut)
    assert csv_rows(cut / "episodes.csv") == csv_rows(only_run(folder, "cheetah_straight") / "episodes.csv")
    straight = torch.load(only_run(folder, "cheetah_straight") / "model.pt", weights_only=False)["actor"]
    resumed = torch.load(cut / "model.pt", weights_only=False)["actor"]
    assert all(torch.equal(straight[key], resumed[key]) for key in straight)


def test_a_second_ctrl_c_stops_at_once():
    saved = dict(experiment._stop)
    try:
        experiment._stop["requested"] = False
        experiment.request_stop(signal.SIGINT, None)
        assert experiment.stop_requested()
        with pytest.raises(KeyboardInterrupt):
            experiment.request_stop(signal.SIGINT, None)
    finally:
        experiment._stop.update(saved)


STOP_AT_ONCE = ("import runpy, sys; import common.experiment as e; catch = e.catch_stop_signals; "
                "e.catch_stop_signals = lambda on=True, **k: (catch(on, **k), e._stop.update(requested=on)); "
                "sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')")  # a stop asked for as training starts


@pytest.mark.parametrize("script", ["td3_sac_gail_fixed.py", "ppo_gail.py"])
def test_a_stop_asked_for_is_never_dropped_however_close_the_budget(tiny_experts, script):
    """A stop at the first step of a 50-step budget, with no episode end before it: the run stops, exit 130,
    with a checkpoint and no final test, rather than finishing as if no stop had come."""
    folder = tiny_experts("HalfCheetah-v5")
    short = ("--num-steps", 64, "--num-minibatches", 2, "--update-epochs", 1) if script == "ppo_gail.py" else ("--learning-starts", 100)
    flags = ("--env-id", "HalfCheetah-v5", "--total-timesteps", 50, *short, "--eval-episodes", 1, "--torch-threads", 1, "--exp-name", f"stop_now_{script[:-3]}")
    result = subprocess.run([sys.executable, "-c", STOP_AT_ONCE, os.path.join(ROOT, script), *map(str, flags)],
                            cwd=folder, capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": ROOT})
    run_dir = only_run(folder, f"stop_now_{script[:-3]}")
    assert result.returncode == 130, result.stderr
    assert (run_dir / "checkpoint.pt").exists() and not (run_dir / "eval.json").exists()


def test_same_seed_gives_identical_episodes(tiny_experts):
    folder = tiny_experts("Hopper-v5")
    for name in ("same_a", "same_b"):
        run_script(folder, "td3_sac_gail_fixed.py", *GAIL_RUN, "--total-timesteps", 500, "--exp-name", name)
    rows_a, rows_b = (csv_rows(only_run(folder, name) / "episodes.csv") for name in ("same_a", "same_b"))
    assert len(rows_a) > 3 and rows_a == rows_b


def test_generate_experts_sigint_then_rerun_matches_an_uninterrupted_run(tmp_path):
    flags = ["--env-id", "Hopper-v5", "--num-seeds", 1, "--total-timesteps", 900, "--learning-starts", 100,
             "--batch-size", 64, "--rollout-episodes", 1, "--num-expert-episodes", 1, "--torch-threads", 1]  # fmt: skip
    straight_dir, cut_dir = tmp_path / "straight", tmp_path / "cut"
    straight_dir.mkdir(), cut_dir.mkdir()
    run_script(straight_dir, "generate_experts.py", *flags)
    seed_dir = cut_dir / "runs" / "experts" / "Hopper-v5" / "seed_1"
    code, _, stderr = interrupt_when([os.path.join(ROOT, "generate_experts.py"), *map(str, flags)], cut_dir,
                                     learning_has_started(lambda: seed_dir.glob("episodes.csv")))  # fmt: skip
    assert code == 130 and "Rerun the same command" in stderr
    assert not (cut_dir / "experts").exists()
    run_script(cut_dir, "generate_experts.py", *flags)
    straight_seed = straight_dir / "runs" / "experts" / "Hopper-v5" / "seed_1"
    assert csv_rows(seed_dir / "episodes.csv") == csv_rows(straight_seed / "episodes.csv")
    a, b = (torch.load(d / "checkpoint.pt", weights_only=False) for d in (seed_dir, straight_seed))
    assert a["global_step"] == b["global_step"] == 900
    for name, value in b["actor"].items():
        assert torch.equal(value, a["actor"][name]), name


@pytest.fixture(scope="module")
def finished_run(tiny_experts):
    folder = tiny_experts("Hopper-v5")
    run_script(folder, "td3_sac_gail_fixed.py", *GAIL_RUN, "--total-timesteps", 300, "--exp-name", "finished")
    return folder, only_run(folder, "finished")


def test_resume_refuses_the_other_scripts_checkpoint(finished_run):
    folder, run_dir = finished_run
    result = run_checks_only(folder, "td3_sac_gail_adaptive.py", "--resume", run_dir)
    assert_input_error(result, "td3_sac_gail_fixed.py", "not td3_sac_gail_adaptive.py")


def test_resume_refuses_another_env(finished_run):
    folder, run_dir = finished_run
    result = run_checks_only(folder, "td3_sac_gail_fixed.py", "--resume", run_dir, "--env-id", "Walker2d-v5")
    assert_input_error(result, "--env-id Walker2d-v5", "Hopper-v5")


def test_resume_refuses_another_format(finished_run, tmp_path):
    folder, run_dir = finished_run
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    checkpoint["format"] = 999
    other = tmp_path / "old_run"
    other.mkdir()
    torch.save(checkpoint, other / "checkpoint.pt")
    result = run_checks_only(folder, "td3_sac_gail_fixed.py", "--resume", other)
    assert_input_error(result, "format 999")


def test_resume_refuses_changed_learning_settings_and_takes_a_longer_schedule(finished_run, tmp_path):
    folder, run_dir = finished_run
    result = run_checks_only(folder, "td3_sac_gail_fixed.py", "--resume", run_dir, "--alpha", 0.5, "--batch-size", 32)
    assert_input_error(result, "--alpha, --batch-size", "keeps its own settings")
    copy = tmp_path / "longer"
    shutil.copytree(run_dir, copy)
    config, current = json.loads((copy / "config.json").read_text()), experiment.code_version() or "unknown"
    assert config["code_version"] == [current]
    (copy / "config.json").write_text(json.dumps({**config, "code_version": ["0" * 40]}))  # as if trained on other code
    run_script(folder, "td3_sac_gail_fixed.py", "--resume", copy, "--total-timesteps", 500, "--batch-size", 64)  # 64: as stored
    rows = csv_rows(copy / "episodes.csv")
    assert rows[0][0] == "episode" and [int(row[0]) for row in rows[1:]] == list(range(1, len(rows)))
    assert torch.load(copy / "checkpoint.pt", weights_only=False)["global_step"] == 500
    config = json.loads((copy / "config.json").read_text())
    assert config["total_timesteps"] == 500 and config["code_version"] == ["0" * 40, current]
    del config["code_version"]  # a run started before config.json had the record: what started it is unknown
    (copy / "config.json").write_text(json.dumps(config))
    run_script(folder, "td3_sac_gail_fixed.py", "--resume", copy, "--total-timesteps", 600, "--batch-size", 64)
    assert json.loads((copy / "config.json").read_text())["code_version"] == ["unknown", current]


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_code_version_names_the_commit_and_marks_uncommitted_code(tmp_path):
    assert experiment.code_version(str(tmp_path)) is None  # not a git checkout

    def git(*command):
        return subprocess.run(["git", "-C", tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", *command],
                              check=True, capture_output=True, text=True).stdout.strip()  # fmt: skip
    git("init", "-q")
    (tmp_path / "train.py").write_text("x = 1\n")
    (tmp_path / "README.md").write_text("notes\n")
    git("add", ".")
    git("commit", "-qm", "first")
    commit = git("rev-parse", "HEAD")
    assert experiment.code_version(str(tmp_path)) == commit
    (tmp_path / "README.md").write_text("more notes\n")  # not code
    assert experiment.code_version(str(tmp_path)) == commit
    (tmp_path / "train.py").write_text("x = 2\n")
    assert experiment.code_version(str(tmp_path)) == commit + "+uncommitted"


@pytest.mark.parametrize("damage", ["missing", "empty", "short"])
def test_resume_refuses_an_episodes_csv_that_lost_rows(finished_run, tmp_path, damage):
    folder, run_dir = finished_run
    copy = tmp_path / "damaged"
    shutil.copytree(run_dir, copy)
    rows = csv_rows(copy / "episodes.csv")
    if damage == "missing":
        os.remove(copy / "episodes.csv")
    else:
        (copy / "episodes.csv").write_text("" if damage == "empty" else "\n".join(",".join(row) for row in rows[:-1]) + "\n")
    result = run_checks_only(folder, "td3_sac_gail_fixed.py", "--resume", copy)
    assert_input_error(result, "episodes.csv", "cannot continue")


def test_resume_refuses_a_folder_that_is_not_a_run(tmp_path):
    result = run_checks_only(tmp_path, "td3_sac_gail_fixed.py", "--resume", tmp_path)
    assert_input_error(result, "--resume", "not a run folder")
    (tmp_path / "checkpoint.pt").write_bytes(b"garbage")
    result = run_checks_only(tmp_path, "td3_sac_gail_fixed.py", "--resume", tmp_path)
    assert_input_error(result, "cannot read")
    assert (tmp_path / "checkpoint.pt").read_bytes() == b"garbage"


def in_process_args(**overrides):
    return fixed.Args(**{"env_id": "Hopper-v5", "total_timesteps": 700, "learning_starts": 100, "batch_size": 64,
                         "eval_episodes": 0, "torch_threads": 1, "checkpoint_every": 100, **overrides})  # fmt: skip


@pytest.fixture
def in_experts_folder(tiny_experts, monkeypatch):
    monkeypatch.chdir(tiny_experts("Hopper-v5"))
    yield
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def test_nan_guard_names_the_quantity_and_keeps_the_last_good_checkpoint(in_experts_folder, monkeypatch):
    real_reward, calls = fixed.imitation_reward, []

    def poisoned(logits, reward_type):  # NaN rewards from the 400th update on
        calls.append(1)
        rewards = real_reward(logits, reward_type)
        return rewards * float("nan") if len(calls) >= 400 else rewards

    monkeypatch.setattr(fixed, "imitation_reward", poisoned)
    with pytest.raises(fixed.NonFiniteError, match=r"rewards/imitation is not finite at step 500; the last good checkpoint is"):
        fixed.main(in_process_args(exp_name="nan"))
    (run_dir,) = [d for d in os.listdir("runs") if "__nan__" in d]
    checkpoint = torch.load(os.path.join("runs", run_dir, "checkpoint.pt"), weights_only=False)
    assert 100 <= checkpoint["global_step"] < 500
    assert all(torch.isfinite(v).all() for v in checkpoint["actor"].values())


def test_full_disk_keeps_the_previous_checkpoint(in_experts_folder, monkeypatch):
    real_save, saves = torch.save, []

    def fill_disk_on_third_save(obj, path, *args, **kwargs):
        saves.append(path)
        if len(saves) == 3:
            with open(path, "wb") as file:  # a partial write, then the disk is full
                file.write(b"partial")
            raise OSError(28, "No space left on device")
        return real_save(obj, path, *args, **kwargs)

    monkeypatch.setattr(torch, "save", fill_disk_on_third_save)
    with pytest.raises(InputError, match=r"checkpoint.pt: cannot write the checkpoint \(No space left on device\); the previous one is intact"):
        fixed.main(in_process_args(exp_name="disk"))
    (run_dir,) = [d for d in os.listdir("runs") if "__disk__" in d]
    assert not os.path.exists(os.path.join("runs", run_dir, "checkpoint.pt.tmp"))
    checkpoint = torch.load(os.path.join("runs", run_dir, "checkpoint.pt"), weights_only=False)
    assert checkpoint["global_step"] >= 200  # the second checkpoint survived the third's failure


@pytest.mark.parametrize("script", ["td3_sac_gail_fixed", "td3_sac_gail_adaptive", "td3_sac"])
def test_the_soft_update_leaves_the_targets_without_autograd_history(script):
    """Recorded by autograd, theta^- would gain a grad_fn per update and chain every step onto the last
    (a leak of a few KB per step, found as RSS growing through a 200k-step run)."""
    module = __import__(script)
    env = module.make_env("Hopper-v5")
    qf, qf_target = module.TwinCritic(env, 8), module.TwinCritic(env, 8)
    qf_target.requires_grad_(False)
    before = [p.clone() for p in qf_target.parameters()]
    for _ in range(3):
        module.soft_update(list(qf_target.parameters()), list(qf.parameters()), 0.5)
    for target, start, source in zip(qf_target.parameters(), before, qf.parameters()):
        assert target.grad_fn is None and target.is_leaf and not target.requires_grad
        torch.testing.assert_close(target, source.detach() + (start - source.detach()) * 0.125)


def test_a_write_that_fails_any_way_leaves_the_previous_file_and_no_tmp(tmp_path):
    """torch.save reports a full disk as a RuntimeError, not an OSError; a stop mid-write is re-raised."""
    from common.files import atomic_write

    path = tmp_path / "checkpoint.pt"
    path.write_bytes(b"previous")

    def fails_with(error):
        def write(tmp_path_):
            with open(tmp_path_, "wb") as file:
                file.write(b"partial")
            raise error

        return write

    with pytest.raises(InputError, match="cannot write the checkpoint .*unexpected pos.*the previous one is intact"):
        atomic_write(str(path), fails_with(RuntimeError("[enforce fail at inline_container.cc] unexpected pos 704 vs 598")), "the checkpoint")
    with pytest.raises(KeyboardInterrupt):
        atomic_write(str(path), fails_with(KeyboardInterrupt()), "the checkpoint")
    assert path.read_bytes() == b"previous" and not (tmp_path / "checkpoint.pt.tmp").exists()


def test_a_stop_while_a_resume_trims_its_logs_leaves_the_run_resumable(tmp_path):
    """The resume rewrites episodes.csv to the checkpoint's rows; a stop in the middle must not lose them."""
    from common.experiment import RunLogs

    header = ["episode", "global_step", "return"]
    rows = [header] + [[i, 10 * i, float(i)] for i in range(1, 6)]
    (tmp_path / "episodes.csv").write_text("".join(",".join(map(str, row)) + "\n" for row in rows))
    before = (tmp_path / "episodes.csv").read_text()

    class StopsWhenWritten:
        def __str__(self):
            raise KeyboardInterrupt

    real_read = __import__("common.experiment", fromlist=["_read_rows"])._read_rows
    with pytest.MonkeyPatch.context() as patch:  # the third kept row is where the stop lands
        patch.setattr("common.experiment._read_rows", lambda path: [row if i != 3 else [StopsWhenWritten()] for i, row in enumerate(real_read(path))])
        with pytest.raises(KeyboardInterrupt):
            RunLogs(str(tmp_path), header, {"episode": 4, "global_step": 40})
    assert (tmp_path / "episodes.csv").read_text() == before
    logs = RunLogs(str(tmp_path), header, {"episode": 4, "global_step": 40})  # the rerun continues from the checkpoint
    logs.episode([5, 50, 5.0])
    logs.flush()
    assert (tmp_path / "episodes.csv").read_text() == before


def test_a_second_process_writing_the_same_run_folder_is_refused(tmp_path):
    """A rerun while the first process still runs (a sweep's orphaned worker) must not share its logs."""
    from common.experiment import lock_run_dir

    holder = subprocess.Popen([sys.executable, "-c", f"import sys, time; sys.path.insert(0, {str(ROOT)!r}); from common.experiment import lock_run_dir; "
                               f"lock_run_dir({str(tmp_path)!r}); print('locked', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(InputError, match=f"another process \\(pid {holder.pid}\\) is writing this run"):
            lock_run_dir(str(tmp_path))
    finally:
        holder.kill()
        holder.wait()
    lock_run_dir(str(tmp_path))  # free once it has gone
    lock_run_dir(str(tmp_path))  # and a process may reopen a folder it holds
