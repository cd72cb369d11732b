"""GPU correctness by construction, checked on the CPU: every tensor a training script creates is made on
the run's device, except where the code says why not. (benchmarks/gpu_check.sh runs the scripts on a GPU.)"""

import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FACTORIES = {"zeros", "ones", "full", "empty", "rand", "randn", "randint", "arange", "tensor", "as_tensor", "linspace", "eye"}
# (function or class, factory): made on the CPU on purpose
CPU_ON_PURPOSE = {
    ("ReplayMemory.sample", "randint"),  # indexes the CPU numpy views; the batch moves to the device after
    ("score_windows", "arange"),  # the same, for the controller's windows
    ("learning_progress", "as_tensor"),  # the controller's pure functions: as_tensor keeps its input's device
    ("imitation_gap", "as_tensor"),
    ("Actor.__init__", "tensor"),  # registered buffers: the module's .to(device) moves them
    ("VectorizedLinear.__init__", "empty"),  # parameters, moved the same way
    ("Actor.__init__", "zeros"),  # ppo_gail.py: the log-std parameter and the observation-statistics buffers
    ("Actor.__init__", "ones"),
    ("Actor.__init__", "as_tensor"),  # ppo_gail.py: the action bounds, before they become buffers
    ("sync_obs_stats", "as_tensor"),  # copied into the actor's buffers, on its device, by copy_
}


def factory_calls(path):
    tree = ast.parse(open(path).read())
    found = []

    def visit(node, scope):
        for child in ast.iter_child_nodes(node):
            name = scope
            if isinstance(child, (ast.FunctionDef, ast.ClassDef)):
                name = f"{scope}.{child.name}" if scope and not scope.startswith("main") else child.name
            if isinstance(child, ast.Call) and isinstance(child.func, ast.Attribute) and child.func.attr in FACTORIES:
                if isinstance(child.func.value, ast.Name) and child.func.value.id == "torch":
                    found.append((scope, child.func.attr, any(k.arg == "device" for k in child.keywords), child.lineno))
            visit(child, name)

    visit(tree, "")
    return found


@pytest.mark.parametrize("script", ["td3_sac.py", "td3_sac_gail_fixed.py", "td3_sac_gail_adaptive.py", "ppo_gail.py", "common/experiment.py",
                                    "common/replay.py"])
def test_every_tensor_is_made_on_the_runs_device(script):
    calls = factory_calls(os.path.join(ROOT, script))
    assert calls, "the scan found no factory call at all"
    stray = [(scope, name, line) for scope, name, on_device, line in calls if not on_device and (scope, name) not in CPU_ON_PURPOSE]
    assert not stray, f"{script}: tensors made without device=: {stray}"


def test_the_scan_finds_a_tensor_made_on_the_cpu(tmp_path):
    path = tmp_path / "bad.py"
    path.write_text("import torch\n\ndef main(device):\n    a = torch.zeros(3, device=device)\n    b = torch.zeros(3)\n")
    assert [(s, n, d) for s, n, d, _ in factory_calls(path)] == [("main", "zeros", True), ("main", "zeros", False)]


def test_a_cpu_checkpoint_resumed_on_a_gpu_reseeds_the_gpu_generator(monkeypatch, capsys):
    """A CPU checkpoint holds no CUDA state. Resumed on a GPU, the device generator must not stay at the run's
    seed, where the first segment started: it is reseeded from the saved CPU state, a different seed at each
    checkpoint, with a note on the device change. (The CUDA calls are recorded, not made.)"""
    import torch

    from common import experiment

    seeds = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(torch.cuda, "manual_seed_all", seeds.append)
    monkeypatch.setattr(torch.cuda, "set_rng_state_all", lambda states: pytest.fail("no CUDA state was saved"))
    saved = []
    for step in range(2):
        torch.manual_seed(1)
        torch.rand(step + 1)  # the CPU stream at two different points of a run
        saved.append({"python": __import__("random").getstate(), "numpy": __import__("numpy").random.get_state(),
                      "torch": torch.get_rng_state(), "cuda": []})
    seeds.clear()  # torch.manual_seed seeds the (recorded) GPUs too
    for rng in saved:
        experiment.restore_rng_state(rng)
    assert len(seeds) == 2 and seeds[0] != seeds[1] and 1 not in seeds
    assert capsys.readouterr().err.count("saved with 0 GPU(s) and this run has 1") == 2


@pytest.mark.parametrize("script", ["td3_sac", "td3_sac_gail_fixed", "td3_sac_gail_adaptive"])
def test_the_cpu_replay_sample_is_the_plain_indexed_batch(script):
    """The pinned, non-blocking copy is the CUDA path only: on the CPU a batch is exactly the indexed rows."""
    import importlib

    import numpy as np
    import torch

    buffer = importlib.import_module(script).ReplayBuffer(3, 2, 50, torch.device("cpu"))
    rng = np.random.default_rng(0)
    with_reward = "rewards" in buffer.KEYS  # the RL rung stores r; the GAIL rungs score R^I at sample time
    for _ in range(40):
        buffer.add(rng.normal(size=3), rng.normal(size=2), rng.normal(size=3), *((rng.normal(),) if with_reward else ()), False)
    torch.manual_seed(7)
    batch = buffer.sample(16)
    torch.manual_seed(7)
    idx = torch.randint(40, (16,))
    expected = [torch.from_numpy(getattr(buffer, key)[idx.numpy()]) for key in buffer.KEYS]
    assert all(b.device.type == "cpu" and not b.is_pinned() and torch.equal(b, e) for b, e in zip(batch, expected))


def test_the_actor_diagnosis_reads_a_model_and_reports_both_policies(tiny_experts):
    import math
    import sys

    import torch

    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import diagnose_actor

    model = tiny_experts("LunarLanderContinuous-v3") / "experts" / "LunarLanderContinuous-v3" / "model.pt"
    threads = torch.get_num_threads()
    report = diagnose_actor.main(diagnose_actor.Args(checkpoint=str(model), episodes=1, samples=4))
    torch.set_num_threads(threads)
    assert all(math.isfinite(report[key]) for key in ("deterministic_return", "stochastic_return", "mean_log_std"))
    assert 0 <= report["saturated_share"] <= 1 and report["sample_mean_vs_tanh_mean"] >= 0
