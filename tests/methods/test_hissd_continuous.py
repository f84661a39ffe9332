"""HiSSD on MaMuJoCo (hissd-mujoco): the method's losses are its terms (checked by hand in
tests/methods/test_losses.py) on its own networks' outputs; every term falls on a fixed
tiny batch; an acting agent's data action moves the loss, the disabled agent's does not;
an agent acts from its own features only; the paper preset holds the paper's values;
`hissd train --method hissd-mujoco` runs end to end. (The tests every MaMuJoCo method
passes, hissd-mujoco included: tests/methods/test_continuous_methods.py.)"""

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hissd.config import ConfigError
from hissd.mamujoco.sampler import TransitionSampler
from hissd.methods import build
from hissd.methods.hissd_mujoco import features
from hissd.methods.hissd_mujoco_nets import ValueNet

NAME = "hissd-mujoco"


# ---------------------------------------------------------------- the method's losses
def two_tasks():
    """The complete task beside back-thigh (agent 0 disabled): one short episode each."""
    from conftest import _random_mujoco_dataset

    return [_random_mujoco_dataset("halfcheetah-complete", episodes=1, steps=20),
            _random_mujoco_dataset("halfcheetah-back-thigh", episodes=1, steps=20, seed=1)]


@functools.cache
def setup(overrides: tuple[str, ...] = ()):
    """``(method, batch, state, jitted losses)`` at the tiny preset, on a fixed batch."""
    sampler = TransitionSampler(two_tasks(), 16)
    batch = sampler.sample_tasks(sampler.data, jax.random.PRNGKey(0))
    method, _ = build(NAME, "tiny", overrides)
    state = jax.jit(method.init)(jax.random.PRNGKey(1), batch)
    return method, batch, state, jax.jit(method.losses)


def task_means(x, mask):
    """The mean over tasks of each task's masked mean, in NumPy."""
    x, mask = np.asarray(x), np.broadcast_to(np.asarray(mask), np.shape(x))
    return np.mean([x[i][mask[i] > 0].mean() for i in range(x.shape[0])])


def test_the_losses_are_the_equations_on_the_networks_outputs():
    method, batch, state, losses = setup()
    c, net = method.config, ValueNet(method.config, 6)
    got = losses(state, batch, jax.random.PRNGKey(2))
    reward, not_done = np.asarray(batch.reward), 1.0 - np.asarray(batch.terminated)
    v = np.asarray(net.apply(state.value, features(batch), batch.state))
    next_v = np.asarray(net.apply(state.value_target, features(batch, following=True),
                                  batch.next_state))  # fmt: skip
    u = reward + c.gamma * not_done * next_v - v
    value = np.where(u < 0, 1 - c.expectile, c.expectile) * u**2
    np.testing.assert_allclose(got["value_loss"], task_means(value, 1.0), rtol=1e-5)
    # the planner: the predictor's errors weighted by exp(A / alpha), A read through Vbar(l)
    planner, target = state.planner, state.value_target
    skills = method.skill_encoder.apply(planner["skill_encoder"], features(batch))
    next_state, next_local = method.predictor(batch).apply(planner["predictor"], skills)
    local_value = np.asarray(net.apply(target, next_local, batch.next_state,
                                       method=ValueNet.total))  # fmt: skip
    local_target = net.apply(target, features(batch, following=True), method=ValueNet.embed)
    scale = np.asarray(batch.next_state).reshape(-1, 17).std(0)
    np.testing.assert_allclose(state.state_scale, scale, rtol=1e-5)
    weight = np.minimum(np.exp((reward + c.gamma * not_done * local_value - v) / c.alpha), 100)
    error = (((np.asarray(next_state) - np.asarray(batch.next_state)) / scale) ** 2).mean(-1)
    error += ((np.asarray(next_local) - np.asarray(local_target)) ** 2).mean((-2, -1))
    np.testing.assert_allclose(got["planner_loss"], task_means(weight * error, 1.0), rtol=1e-5)
    # behaviour cloning: the policy's own actions against the data's, acting agents only
    acted = method.policy.act(method.policy_params(state), batch.obs, batch.feature_mask[:, None],
                              None)  # fmt: skip
    mask = np.asarray(batch.action_mask)[:, None]
    bc = (np.asarray(acted) - np.asarray(batch.actions)) ** 2
    np.testing.assert_allclose(got["bc_loss"], task_means(bc, mask), rtol=1e-5)
    np.testing.assert_allclose(got["controller_loss"],
                               got["bc_loss"] + c.beta * got["infonce"], rtol=1e-5)
    # two tasks of 16 queries: InfoNCE near log(1 + 16) at initialisation, never below 0
    assert 0 < float(got["infonce"]) < 3 * np.log(17)


def test_every_term_falls_on_a_fixed_batch():
    method, batch, state, _ = setup(("lr=0.003",))
    update = jax.jit(method.update)
    key = jax.random.PRNGKey(2)
    history = []
    for _ in range(60):
        state, metrics = update(state, batch, key)
        history.append(jax.device_get(metrics))
    for term in ("value_loss", "state_error", "local_error", "bc_loss", "infonce", "loss"):
        values = np.array([float(m[term]) for m in history])
        assert np.all(np.isfinite(values)), term
        assert values[-5:].mean() < 0.7 * values[:5].mean(), term
    assert int(state.step) == 60


def test_an_acting_agents_data_action_moves_the_loss_and_the_disabled_agents_does_not():
    _, batch, state, losses = setup()
    key = jax.random.PRNGKey(2)
    base = losses(state, batch, key)
    disabled = np.zeros(batch.actions.shape, np.float32)
    disabled[1, :, 0] = 1.0  # back-thigh's agent 0
    assert np.array_equal(np.asarray(batch.action_mask) == 0, disabled[:, 0] > 0)
    for mask, moves in ((disabled, False), (np.roll(disabled, 1, axis=2), True)):
        altered = batch.replace(actions=batch.actions + 0.5 * mask)
        got = losses(state, altered, key)
        if moves:
            assert abs(float(got["bc_loss"]) - float(base["bc_loss"])) > 1e-4
        else:
            for term, value in base.items():
                np.testing.assert_array_equal(got[term], value, err_msg=term)


def test_an_agent_acts_from_its_own_features_only():
    method, batch, state, _ = setup()
    params, policy = method.policy_params(state), method.policy
    obs, mask = batch.obs[0], batch.feature_mask[0]  # [B, K, F], [K, F]
    actions = policy.act(params, obs, mask, None)
    changed = obs.at[:, 2].add(jax.random.normal(jax.random.PRNGKey(5), obs[:, 2].shape))
    moved = policy.act(params, changed, mask, None)
    others = np.arange(obs.shape[1]) != 2
    np.testing.assert_array_equal(moved[:, others], actions[:, others])
    assert not np.allclose(moved[:, 2], actions[:, 2])
    assert actions.shape == (*obs.shape[:2], 1) and float(jnp.abs(actions).max()) < 1


# ---------------------------------------------------------------- registry and CLI
def test_the_paper_preset_holds_the_papers_mamujoco_values():
    method, config = build(NAME, "paper")
    c = method.config
    assert (c.hidden, c.dim, c.lr, c.gamma, c.target_rate) == ((256, 256), 256, 5e-4, 0.99, 0.005)
    assert (c.alpha, c.beta, c.expectile, c.w_max) == (10.0, 2.0, 0.9, 100.0)
    assert (config.batch_per_task, config.updates) == (128, 1_000_000)
    # the small preset: the baselines' updates and sizes, for side-by-side runs
    small = [build(name, "small") for name in (NAME, "bc", "iql")]
    assert len({(cfg.updates, cfg.batch_per_task, m.config.hidden) for m, cfg in small}) == 1
    with pytest.raises(ConfigError, match="'hissd-mujoco' trains on mamujoco task sets"):
        build(NAME, "tiny", task_set="marine-hard")


def test_hissd_train_on_halfcheetah_end_to_end(tmp_path, capsys):
    from hissd.cli import main
    from hissd.runs import METRICS, SUMMARY

    data, run, steps = tmp_path / "data", tmp_path / "run", 10
    assert main(["data", "collect", "--task-set", "halfcheetah", "--quality", "random",
                 "--episodes", "2", "--episode-limit", str(steps), "--out", str(data)]) == 0
    assert main(["train", "--task-set", "halfcheetah", "--method", NAME, "--config", "tiny",
                 "--quality", "random", "--data", str(data), "--out", str(run),
                 f"eval_episode_limit={steps}"]) == 0  # fmt: skip
    summary = json.loads((run / SUMMARY).read_text())
    assert summary["method"] == NAME and summary["updates"] == 20
    assert len(summary["final"]) == 7  # the five source tasks and the two unseen
    for result in summary["final"].values():
        assert result["metric"] == "return" and np.isfinite(result["mean_return"])
    metrics = [json.loads(line) for line in (run / METRICS).open()]
    assert {"value_loss", "planner_loss", "bc_loss", "infonce"} <= set(metrics[-1])
    # the checkpoint plays again
    assert main(["evaluate", "--checkpoint", str(run), "--maps", "halfcheetah-back-shin",
                 "--episodes", "2", "--episode-limit", "5", "--out", str(tmp_path / "ev")]) == 0
    record = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert record["tasks"]["halfcheetah-back-shin"]["metric"] == "return"
