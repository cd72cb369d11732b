"""The adaptive controller on constructed inputs (docs/algorithm.md §6)."""

import math

import numpy as np
import pytest
import torch

from td3_sac_gail_adaptive import learning_progress, learning_signal, next_exploration_weight

DEFAULTS = dict(target_progress=0.1, adaptation_rate=0.05, max_change=0.01, min_weight=0.0, max_weight=0.5)


def step(weight, progress, target_progress, **bounds):
    """One update of the paper's rule: g_t from the progress, then w_{t+1}."""
    return next_exploration_weight(weight, learning_signal(progress, target_progress), **bounds)


def test_stalled_progress_raises_the_weight():
    assert step(0.1, 0.0, **DEFAULTS) == pytest.approx(0.11)  # eta * tanh(1) = 0.038 -> bound 0.01


def test_regression_raises_the_weight():
    assert step(0.1, -2.0, **DEFAULTS) > 0.1


def test_progress_above_target_lowers_the_weight():
    assert step(0.1, 0.5, **DEFAULTS) == pytest.approx(0.09)


def test_progress_at_target_keeps_the_weight():
    assert step(0.2, 0.1, **DEFAULTS) == pytest.approx(0.2)


@pytest.mark.parametrize("progress", np.linspace(-3, 3, 25))
@pytest.mark.parametrize("weight", [0.0, 0.005, 0.1, 0.495, 0.5])
def test_step_and_bounds_hold(weight, progress):
    new = step(weight, progress, **DEFAULTS)
    assert abs(new - weight) <= 0.01 + 1e-12
    assert 0.0 <= new <= 0.5


def test_bounds_clip_at_both_ends():
    assert step(0.5, -5.0, **DEFAULTS) == 0.5
    assert step(0.0, 5.0, **DEFAULTS) == 0.0
    assert step(0.3, 0.0, **{**DEFAULTS, "max_weight": 0.305}) == 0.305


def test_inf_removes_the_step_bound():
    unbounded = {**DEFAULTS, "max_change": math.inf}
    # the change is then eta * g = 0.05 * tanh((0.1 - p) / 0.1)
    assert step(0.1, 0.0, **unbounded) == pytest.approx(0.1 + 0.05 * math.tanh(1.0))
    assert step(0.1, 1.0, **unbounded) == pytest.approx(0.1 + 0.05 * math.tanh(-9.0))
    assert step(0.49, -1.0, **unbounded) == 0.5  # the bounds still hold


@pytest.mark.parametrize("bad", [dict(progress=math.nan), dict(target_progress=0.0), dict(target_progress=math.inf),
                                 dict(gap=math.nan), dict(gap=math.inf)])
def test_learning_signal_rejects_what_it_cannot_read(bad):
    arguments = {"progress": 0.0, "target_progress": 0.1, **bad}
    with pytest.raises(ValueError, match="learning_signal needs"):
        learning_signal(**arguments)


def test_learning_signal_direction_and_range():
    assert learning_signal(0.0, 0.1) == pytest.approx(math.tanh(1.0))
    assert learning_signal(0.1, 0.1) == 0.0
    assert learning_signal(1.0, 0.1) < 0 < learning_signal(-1.0, 0.1)
    assert learning_signal(100.0, 0.1) == pytest.approx(math.tanh(-999.0))  # saturates at -1, never below


def test_learning_progress_sign():
    previous = torch.tensor([0.0, 1.0, 0.0, 1.0])
    assert learning_progress(previous + 1.0, previous) > 0
    assert learning_progress(previous - 1.0, previous) < 0
    assert learning_progress(previous, previous) == 0.0


def test_learning_progress_by_hand():
    # recent mean 3, previous mean 1, pooled [2, 4, 0, 2] has population std sqrt(2)
    assert learning_progress(np.array([2.0, 4.0]), np.array([0.0, 2.0])) == pytest.approx(2 / math.sqrt(2), rel=1e-6)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 250.0])
@pytest.mark.parametrize("shift", [-100.0, 0.0, 7.0])
def test_learning_progress_does_not_depend_on_the_signal_scale(scale, shift):
    rng = np.random.default_rng(0)
    previous, recent = rng.normal(0.0, 1.0, 1000), rng.normal(0.3, 1.0, 1000)
    reference = learning_progress(recent, previous)
    # exact up to the + 1e-8 in the denominator, which is 1e-5 of a std of 1e-3
    assert learning_progress(recent * scale + shift, previous * scale + shift) == pytest.approx(reference, rel=1e-4)


def test_learning_progress_of_constant_windows_is_finite():
    assert learning_progress(np.ones(10), np.ones(10)) == 0.0


def test_the_teaching_diff_holds_only_the_controller():
    """Shared logic changed in one script only would show up as lines removed from the fixed script."""
    import difflib
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    fixed, adaptive = (open(os.path.join(root, f"td3_sac_gail_{name}.py")).read().splitlines() for name in ("fixed", "adaptive"))
    diff = [line for line in difflib.unified_diff(fixed, adaptive, lineterm="", n=0) if line[:1] in "+-" and line[:3] not in ("+++", "---")]
    removed = [line for line in diff if line.startswith("-")]
    # the fixed script's own words: its docstring's sentence on w and its examples, the Args doc of w, the comment on w
    assert len(removed) <= 10, removed
    assert len(diff) <= 120  # the paper's controller and the gap rule with its inputs
    added = "\n".join(line for line in diff if line.startswith("+"))
    for name in ("def learning_progress", "def next_exploration_weight", "def imitation_gap", "adapt_window", "max_weight_change"):
        assert name in added


@pytest.mark.parametrize("recent, previous", [([], [1.0, 2.0]), ([1.0], []), ([1.0, np.nan], [0.0, 1.0]), ([np.inf], [0.0])])
def test_learning_progress_rejects_empty_or_non_finite_windows(recent, previous):
    with pytest.raises(ValueError, match="non-empty windows of finite"):
        learning_progress(np.array(recent), np.array(previous))


def test_a_nan_progress_is_rejected_rather_than_moving_the_weight():
    with pytest.raises(ValueError, match="NaN"):
        step(0.1, math.nan, **DEFAULTS)
    # an infinite progress is a saturated signal, g = -1 or +1, so w moves by the step bound
    assert step(0.1, math.inf, **DEFAULTS) == pytest.approx(0.09)
    assert step(0.1, -math.inf, **DEFAULTS) == pytest.approx(0.11)


def test_learning_progress_is_scale_safe_and_flattens_its_windows():
    # squares of 1e200 overflow float64; the ratio does not depend on the scale, so it is 2 here too
    assert learning_progress([1e200, 1e200], [-1e200, -1e200]) == pytest.approx(2.0)
    assert learning_progress(np.ones((3, 1)), np.zeros(3)) == pytest.approx(2.0)  # (K, 1) against (K,)
    assert learning_progress(2.0, 0.0) == pytest.approx(2.0)  # one value per window


@pytest.mark.parametrize("bad", [dict(weight=math.nan), dict(weight=math.inf), dict(max_change=math.nan),
                                 dict(adaptation_rate=math.nan), dict(adaptation_rate=math.inf), dict(target_progress=0.0),
                                 dict(min_weight=0.6, max_weight=0.5), dict(min_weight=math.nan)])  # fmt: skip
def test_next_exploration_weight_rejects_arguments_it_cannot_step_with(bad):
    arguments = {**DEFAULTS, "weight": 0.1, **bad}
    with pytest.raises(ValueError):
        step(arguments.pop("weight"), 0.0, **arguments)


def test_next_exploration_weight_of_numpy_inputs_is_a_json_number():
    """w goes into episodes.csv, config and checkpoints: numpy scalars in must give a plain float out."""
    import json

    weight = step(np.float32(0.1), np.float64(0.0), **DEFAULTS)
    assert json.loads(json.dumps(weight)) == pytest.approx(0.11)
