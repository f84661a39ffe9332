"""docs/extending.md's steps, on the page's own code: its example method, registered with
its own line, trains through the trainer, is saved, loaded back from its run directory
and acts on a map it never saw, with valid actions only."""

import re
from pathlib import Path

import jax
import numpy as np
import pytest

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", PAGE.read_text(), re.S)


@pytest.fixture
def registered(monkeypatch):
    """The page's method (first block) registered by the page's line (second block)."""
    import hissd.methods as methods

    method_code, register_line = _python_blocks()[:2]
    namespace: dict = {}
    exec(compile(method_code, str(PAGE), "exec"), namespace)  # the page's code, verbatim
    added: dict = {}
    exec(register_line, {**namespace, "METHODS": added, "MethodEntry": methods.MethodEntry})
    for name, entry in added.items():  # into the one registry everything reads, undone after
        monkeypatch.setitem(methods.METHODS, name, entry)
    return namespace


def _heuristic_dataset(name: str, episodes: int = 6):
    """``(spec, EpisodeData)`` of SMAX's heuristic on ``name``: it attacks far more often
    than it moves, an action-type distribution far from the prior's uniform start."""
    from hissd.behavior.collect import episodes_to_data
    from hissd.envs import SmaxTask
    from hissd.policy import HeuristicPolicy
    from hissd.rollout import make_episode_rollout

    task = SmaxTask(name)
    rollout = jax.jit(make_episode_rollout(HeuristicPolicy(task.spec), task, episodes))
    return task.spec, episodes_to_data(jax.device_get(rollout(None, jax.random.PRNGKey(0))))


def test_the_pages_method_trains_saves_loads_and_acts_on_an_unseen_map(registered, tmp_path):
    from hissd.evaluation import evaluate
    from hissd.methods import METHODS, build
    from hissd.trained import load_trained_policy
    from hissd.training import train

    assert METHODS["action-prior"].benchmark == "smax"
    method, config = build("action-prior", "tiny", ["updates=30", "lr=0.1"],
                           task_set="marine-easy")  # fmt: skip
    assert method.config.lr == 0.1  # the preset's values and overrides reach its config
    datasets = [_heuristic_dataset("3m"), _heuristic_dataset("4m")]
    summary = train(method, config, tmp_path / "run", datasets=datasets, evaluate_tasks=["3m"],
                    progress=False)  # fmt: skip
    assert summary["final"]["3m"]["episodes"] == config.eval_episodes
    losses = [float(line.split('"loss": ')[1].split(",")[0])
              for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert losses[-1] < losses[0]  # it fits the data's action types
    loaded, params, record = load_trained_policy(tmp_path / "run")
    assert record["method"] == "action-prior"
    # the trained prior, not the uniform start: the heuristic's attacks are the likeliest
    assert float(params["attack"]) > float(np.max(params["moves"]))
    result = evaluate(loaded.policy, params, "12m", episodes=2)  # a map it never saw
    assert result.episodes == 2 and result.invalid_actions == 0

