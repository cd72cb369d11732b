"""The diff ladder RL -> GAIL -> adaptive GAIL: each rung adds one idea, and what the rungs share is the
same code, line for line."""

import ast
import difflib
import os
import re
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUNGS = ("td3_sac.py", "td3_sac_gail_fixed.py", "td3_sac_gail_adaptive.py")


def source(name):
    with open(os.path.join(ROOT, name)) as file:
        return file.read()


def changed_lines(old, new):
    diff = difflib.unified_diff(source(old).splitlines(), source(new).splitlines(), lineterm="", n=0)
    return [line for line in diff if line[:1] in "+-" and line[:3] not in ("+++", "---")]


def definitions(name):
    """Every top-level function and class of a script, as source text."""
    text = source(name)
    return {node.name: ast.get_source_segment(text, node) for node in ast.parse(text).body if isinstance(node, (ast.FunctionDef, ast.ClassDef))}


@pytest.mark.parametrize("shared", ["Actor", "VectorizedLinear", "TwinCritic", "soft_update", "explore", "smoothed",
                                    "critic_loss"])
def test_the_networks_and_the_rollout_are_the_same_code_on_every_rung(shared):
    first, *others = (definitions(name)[shared] for name in RUNGS)
    assert all(other == first for other in others)


def test_the_two_gail_rungs_share_everything_but_the_controller():
    fixed, adaptive = definitions("td3_sac_gail_fixed.py"), definitions("td3_sac_gail_adaptive.py")
    for name in set(fixed) - {"Args", "main", "check_args"}:
        assert fixed[name] == adaptive[name], name
    assert set(adaptive) - set(fixed) == {"learning_progress", "imitation_gap", "learning_signal",
                                          "next_exploration_weight", "score_windows", "adapt"}


def test_what_gail_adds_to_the_rl_learner():
    diff = changed_lines("td3_sac.py", "td3_sac_gail_fixed.py")
    added = "\n".join(line for line in diff if line.startswith("+"))
    removed = "\n".join(line for line in diff if line.startswith("-"))
    for gail in ("class Discriminator", "def imitation_reward", "def exploration_reward", "def update_discriminator",
                 "load_expert_data", "absorbing_transition", "rewards_exploration", "with_absorbing_indicator"):
        assert gail in added, gail
    # what GAIL takes away: the environment's reward in the buffer and the target; alpha is handled alike
    for rl in ('KEYS = ("obs", "actions", "next_obs", "rewards", "terminations")',
               "rb.add(obs, action, next_obs, reward, terminated)"):
        assert rl in removed, rl
    assert "args.autotune" not in added + removed and "log_alpha = " not in added + removed
    assert len(diff) <= 200, len(diff)  # GAIL stays a small diff on the RL rung


def test_the_readme_states_the_ladder_diffs_as_they_are():
    """The README's "(N changed lines)" beside each diff command is GNU diff's count of < and > lines."""
    if shutil.which("diff") is None:
        pytest.skip("no diff program")
    stated = re.findall(r"^diff (\S+) (\S+) .*?\((\d+) changed lines", source("README.md"), flags=re.MULTILINE)
    assert len(stated) == 2, stated
    for old, new, count in stated:
        out = subprocess.run(["diff", os.path.join(ROOT, old), os.path.join(ROOT, new)], capture_output=True, text=True).stdout
        assert sum(line.startswith(("<", ">")) for line in out.splitlines()) == int(count), (old, new)


@pytest.mark.parametrize("rung, most_lines", zip(RUNGS, (350, 480, 560)))
def test_each_rung_stays_a_short_readable_file(rung, most_lines):
    """Each rung holds the method and a handful of plumbing calls: a line budget, lines of at most 120
    characters, and no formatter escapes."""
    lines = source(rung).splitlines()
    assert len(lines) <= most_lines, len(lines)
    assert [n for n, line in enumerate(lines, 1) if len(line) > 120] == []
    assert "fmt: skip" not in source(rung)
