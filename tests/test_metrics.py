"""The metrics (common/metrics.py, reached as evaluate.<name> too) on hand-computed sequences (docs/algorithm.md §7)."""

import math

import numpy as np
import pytest

import evaluate
from common import metrics
from common.metrics import (convergence_episode, expert_surpassing_rate, first_step_at, mean_and_sd, normalized_return,
                            return_at_score, reward_sd)


def test_expert_surpassing_rate_counts_strictly_greater():
    assert expert_surpassing_rate([1, 2, 3, 4], 2.5) == 50.0
    # returns exactly equal to the expert mean do not surpass it
    assert expert_surpassing_rate([5, 5, 5, 6], 5.0) == 25.0
    assert expert_surpassing_rate([5.0] * 10, 5.0) == 0.0
    assert expert_surpassing_rate([-1, -2], -3) == 100.0


def test_reward_sd_is_the_population_sd():
    assert reward_sd([2, 4, 4, 4, 5, 5, 7, 9]) == pytest.approx(2.0)  # sample SD would be 2.138
    assert reward_sd([3.0] * 7) == 0.0


def test_mean_and_sd_population():
    assert mean_and_sd([1, 3]) == (2.0, 1.0)
    mean, sd = mean_and_sd([10.0])
    assert (mean, sd) == (10.0, 0.0)


def test_empty_inputs_are_rejected():
    with pytest.raises(ValueError):
        reward_sd([])
    with pytest.raises(ValueError):
        expert_surpassing_rate([], 1.0)


def test_normalized_return_is_d4rls_score():
    # (R - R_random) / (R_e - R_random)
    assert normalized_return(150.0, 200.0, 100.0) == 0.5
    assert normalized_return(100.0, 200.0, 100.0) == 0.0 and normalized_return(200.0, 200.0, 100.0) == 1.0
    assert normalized_return(50.0, 200.0, 100.0) == -0.5  # worse than random actions
    assert normalized_return(150.0, 200.0, 0.0) == 0.75  # R_random = 0: the share of R_e
    # a negative R_e: a policy worse than the expert scores below 1, one better above it
    assert normalized_return(-571.1, -522.5, -700.0) == pytest.approx(128.9 / 177.5)  # 0.726; -571.1 / -522.5 = 1.093
    assert normalized_return(-400.0, -522.5, -700.0) == pytest.approx(300.0 / 177.5)
    # no scale where the expert is no better than random actions
    assert math.isnan(normalized_return(1.0, 5.0, 5.0)) and math.isnan(normalized_return(1.0, 4.0, 5.0))
    with pytest.raises(ValueError, match="finite"):
        normalized_return(1.0, 5.0, float("nan"))


def test_return_at_score_inverts_the_normalised_return():
    assert return_at_score(0.9, 200.0, 100.0) == 190.0
    assert return_at_score(0.9, -522.5, -700.0) == pytest.approx(-540.25)
    assert normalized_return(return_at_score(0.9, -522.5, -700.0), -522.5, -700.0) == pytest.approx(0.9)


def test_test_report_with_and_without_r_random():
    report = metrics.test_report([100.0, 200.0], 200.0, 100.0)
    assert report["normalized_return"] == 0.5 and report["random_return"] == 100.0 and report["mean_return"] == 150.0
    assert report["expert_surpassing_rate"] == 0.0 and report["reward_sd"] == 50.0
    fallback = metrics.test_report([100.0, 200.0], 200.0)  # a caller without R_random: R_random = 0, recorded as None
    assert fallback["normalized_return"] == 0.75 and fallback["random_return"] is None
    assert math.isnan(metrics.test_report([-600.0], -522.5)["normalized_return"])  # no scale: R_e < 0 = R_random
    assert evaluate.test_report is metrics.test_report  # what the scripts call
    assert evaluate.normalized_return is normalized_return


def test_convergence_all_equal_is_undefined():
    assert convergence_episode([7.0] * 50, window=20) is None  # F == m_W: no improvement
    for value in (0.7, 3.3, 1000.1):  # not exact in binary: the two means may differ by rounding alone
        assert convergence_episode([value] * 2000, window=20) is None and convergence_episode([value] * 50, window=20) is None


def test_convergence_fewer_episodes_than_window():
    assert convergence_episode(list(range(19)), window=20) is None


def test_convergence_no_improvement():
    assert convergence_episode(list(range(100, 0, -1)), window=10) is None


def test_convergence_step_curve():
    # 10 episodes at 0, then 30 at 100, W = 5: m_5 = 0, F = mean(last 5) = 100, tau = 90.
    # m_e = 100 * (e - 10) / 5 for e in 11..15, so m_15 = 100 is the first >= 90 and stays there.
    returns = [0.0] * 10 + [100.0] * 30
    assert convergence_episode(returns, window=5) == 15


def test_convergence_dip_after_converging_moves_it_later():
    # converged at 15 as above, then a dip at episodes 26-27 drags m_e below tau until the dip leaves the window
    returns = [0.0] * 10 + [100.0] * 15 + [0.0] * 2 + [100.0] * 23
    # F = mean(last 5) = 100, tau = 90; m_e < 90 for e = 26..31 (the window holds a dip), m_32 = 100
    trailing = [np.mean(returns[e - 5 : e]) for e in range(5, len(returns) + 1)]
    assert min(trailing[25 - 4 : 31 - 4 + 1]) < 90 and trailing[32 - 5] >= 90
    assert convergence_episode(returns, window=5) == 32


def test_convergence_linear_ramp_by_hand():
    # R_e = e for e = 1..20, W = 4, E = 20: m_e = e - 1.5, m_4 = 2.5, F = mean(R_17..20) = 18.5,
    # tau = 2.5 + 0.9 * 16 = 16.9, first m_e >= 16.9 is e = 19 (m_19 = 17.5)
    assert convergence_episode(list(range(1, 21)), window=4) == 19


def test_convergence_final_window_uses_ten_percent_when_longer():
    # E = 300, W = 20: F is the mean of the last 30 returns, not 20
    returns = [0.0] * 100 + [100.0] * 170 + [40.0] * 30
    # F = 40 -> tau = 36: m_e >= 36 from e = 108 (m = 100 * 8/20 = 40) on, and the final plateau has m = 40
    assert convergence_episode(returns, window=20) == 108


def test_convergence_never_settling_is_undefined():
    # W = 2, E = 30, so F is the mean of the last 3 returns = 66.7 and tau = 60,
    # but the last trailing mean m_30 = mean(100, 0) = 50 is below it: no episode qualifies
    returns = [0.0] * 27 + [100.0, 100.0, 0.0]
    assert convergence_episode(returns, window=2) is None


def test_first_step_at_by_hand():
    steps, returns = [10, 20, 30, 40, 50], [0.0, 2.0, 4.0, 6.0, 1.0]
    # trailing means over 2: 1 (ep 2), 3 (ep 3), 5 (ep 4), 3.5 (ep 5)
    assert first_step_at(steps, returns, 3.0, window=2) == 30
    assert first_step_at(steps, returns, 5.0, window=2) == 40
    assert first_step_at(steps, returns, 5.1, window=2) is None  # never
    assert first_step_at(steps, returns, -1.0, window=2) == 20  # at once: the first full window
    assert first_step_at(steps[:1], returns[:1], 0.0, window=2) is None  # fewer episodes than the window
    with pytest.raises(ValueError):
        first_step_at(steps, returns[:3], 1.0)



def test_the_validation_stream_shares_no_start_with_any_reported_test():
    """Defaults are chosen on seeds 101-103 and their validation stream; reported tests use seeds 1-6 and the test stream."""
    from common.envs import derived_seeds

    reported = {s for seed in range(1, 7) for s in derived_seeds(seed, "test", 100)}
    validation = {s for seed in (101, 102, 103) for s in derived_seeds(seed, "validation", 100)}
    assert len(validation) == 300 and not validation & reported
    assert not validation & {s for seed in (101, 102, 103) for s in derived_seeds(seed, "test", 100)}


def test_test_episodes_reset_from_the_stream_asked_for():
    import gymnasium as gym

    import evaluate
    from common.envs import derived_seeds

    def by_hand(stream):
        env, returns = gym.make("LunarLanderContinuous-v3"), []
        for seed in derived_seeds(5, stream, 2):
            env.reset(seed=seed)
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
                total, done = total + reward, terminated or truncated
            returns.append(total)
        return returns

    zero = lambda obs: np.zeros(2, dtype=np.float32)  # noqa: E731
    validation = evaluate.run_test_episodes(zero, "LunarLanderContinuous-v3", 5, 2, stream="validation")
    assert validation == by_hand("validation") and validation != by_hand("test")


def test_a_long_test_shows_its_progress(monkeypatch, capsys):
    import evaluate

    clock = iter(range(0, 10_000, 11))  # 11 s pass between looks
    monkeypatch.setattr(evaluate.time, "time", lambda: next(clock))
    evaluate.run_test_episodes(lambda obs: np.zeros(2, dtype=np.float32), "LunarLanderContinuous-v3", 1, 3)
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("test: ")]
    assert lines[0].startswith("test: 1/3 episodes, mean return so far") and len(lines) == 2
