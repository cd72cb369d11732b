"""The metrics (docs/algorithm.md §7): pure functions of plain sequences.

evaluate.py (the test protocol and its command line) and common/report.py (the tables and plots) both use
them; the training scripts reach them as evaluate.<name>."""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np


def _as_returns(returns: Sequence[float]) -> np.ndarray:
    values = np.asarray(returns, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("need at least one return")
    if not np.all(np.isfinite(values)):
        raise ValueError("returns must be finite")
    return values


def expert_surpassing_rate(returns: Sequence[float], expert_mean_return: float) -> float:
    """P_E = 100 * #{R_i > R_e} / N. A return equal to the expert mean does not surpass it."""
    values = _as_returns(returns)
    if not math.isfinite(expert_mean_return):
        raise ValueError("the expert mean return must be finite")
    return 100.0 * float(np.count_nonzero(values > expert_mean_return)) / values.size


def reward_sd(returns: Sequence[float]) -> float:
    """Population SD of the test returns: sigma_R^2 = (1/N) sum (R_i - mean)^2."""
    return float(np.std(_as_returns(returns), ddof=0))


def mean_and_sd(values: Sequence[float]) -> tuple[float, float]:
    """mu and the population sigma across seeds (paper section III-M)."""
    values = _as_returns(values)
    return float(values.mean()), float(values.std(ddof=0))


def convergence_episode(returns: Sequence[float], window: int = 20) -> Optional[int]:
    """The first (1-based) episode e >= W from which the trailing mean m_e stays above
    tau = m_W + 0.9 (F - m_W), F being the mean of the last max(W, ceil(0.1 E)) returns.
    None when E < W, when there is no improvement (F <= m_W), or when no such e exists."""
    if window < 1:
        raise ValueError("window must be >= 1")
    values = np.asarray(returns, dtype=np.float64).reshape(-1)
    num_episodes = values.size
    if num_episodes < window:
        return None
    if not np.all(np.isfinite(values)):
        raise ValueError("returns must be finite")
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    trailing_mean = (cumulative[window:] - cumulative[:-window]) / window  # m_e for e = W..E
    final_level = values[-max(window, math.ceil(0.1 * num_episodes)) :].mean()  # F
    start_level = trailing_mean[0]  # m_W
    if final_level - start_level <= 1e-9 * max(1.0, float(np.abs(values).max())):  # no improvement, rounding included
        return None
    threshold = start_level + 0.9 * (final_level - start_level)  # tau
    below = np.flatnonzero(trailing_mean < threshold)
    if below.size == 0:
        return window
    if below[-1] == trailing_mean.size - 1:
        return None
    return int(below[-1] + 1 + window)  # index into m is e - W


def first_step_at(steps: Sequence[int], returns: Sequence[float], level: float, window: int = 20) -> Optional[int]:
    """The env step of the first episode at which the trailing mean of the last `window` training returns
    reaches `level` (time to expert, with level the return of normalised score 0.9). None when it never
    does, or with fewer than `window` episodes."""
    if window < 1:
        raise ValueError("window must be >= 1")
    values = np.asarray(returns, dtype=np.float64).reshape(-1)
    if len(steps) != values.size:
        raise ValueError("steps and returns must have the same length")
    if values.size < window:
        return None
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    trailing_mean = (cumulative[window:] - cumulative[:-window]) / window  # m_e for e = W..E
    reached = np.flatnonzero(trailing_mean >= level)
    return None if reached.size == 0 else int(steps[reached[0] + window - 1])


def normalized_return(mean_return: float, expert_mean_return: float, random_return: float) -> float:
    """D4RL's score (R - R_random) / (R_e - R_random): 0 for uniform random actions, 1 for the expert mean,
    whatever the sign of R_e. NaN where R_e <= R_random (an expert no better than random sets no scale)."""
    values = [float(mean_return), float(expert_mean_return), float(random_return)]
    if not all(math.isfinite(value) for value in values):
        raise ValueError("the returns must be finite")
    mean_return, expert_mean_return, random_return = values
    if expert_mean_return <= random_return:
        return float("nan")
    return (mean_return - random_return) / (expert_mean_return - random_return)


def return_at_score(score: float, expert_mean_return: float, random_return: float) -> float:
    """The return whose normalised score is `score`: R_random + score (R_e - R_random)."""
    return random_return + score * (expert_mean_return - random_return)


def test_report(returns: Sequence[float], expert_mean_return: float, random_return: Optional[float] = None) -> dict:
    """The numbers every eval.json holds. Without R_random (a caller that holds none), the normalised
    return takes R_random = 0, that is mean / R_e; `random_return` records which was used (None there)."""
    mean_return = float(np.mean(returns))
    floor = 0.0 if random_return is None else random_return
    return {
        "expert_surpassing_rate": expert_surpassing_rate(returns, expert_mean_return),
        "normalized_return": normalized_return(mean_return, expert_mean_return, floor),
        "mean_return": mean_return,
        "reward_sd": reward_sd(returns),
        "expert_mean_return": float(expert_mean_return),
        "random_return": None if random_return is None else float(random_return),
        "episodes": len(returns),
        "returns": [float(r) for r in returns],
    }
