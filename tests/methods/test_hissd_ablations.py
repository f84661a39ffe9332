"""Each ablation of the paper's Table 3 changes only its own term: the removed term is
absent from the gradient (the parameters only it feeds do not move; weight decay 0, so a
zero gradient leaves a parameter exactly as it was) and the other terms equal full HiSSD's
on the same state, batch and key."""

import jax
import numpy as np
import pytest

# with tests/methods/test_all_methods.py's HiSSD tests: each variant is compiled once
pytestmark = pytest.mark.xdist_group("hissd-family")


def one_update(name: str):
    """``(state, new state, metrics)`` of the first update of the variant ``name``, in the
    tiny training that test_all_methods checks (conftest._tiny_training: the same key,
    batch and initial parameters for every variant; no weight decay)."""
    from conftest import _tiny_training

    _, _, states, metrics = _tiny_training(name)
    return states[0], states[1], metrics[0]


# the contrastive gradient is added after these terms are computed
UNCHANGED_BY_THE_CONTRASTIVE_TERM = [
    "value_loss", "planner_loss", "bc_loss", "state_error", "local_error", "planner_weight",
    "action_accuracy",
]


def same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b),
                                                    strict=True))  # fmt: skip


def assert_terms_equal(name, terms):
    _, _, full = one_update("hissd")
    _, _, variant = one_update(name)
    for term in terms:
        np.testing.assert_allclose(variant[term], full[term], rtol=1e-5, atol=1e-7, err_msg=term)


def test_the_variants_start_from_full_hissds_state():
    full, _, _ = one_update("hissd")
    for name in ("hissd-no-planning", "hissd-no-prediction", "hissd-half-negative",
                 "hissd-l2-loss", "hissd-no-specific"):  # fmt: skip
        state, _, _ = one_update(name)
        assert same(state.value, full.value) and same(state.planner, full.planner)
        assert same(state.controller["task_encoder"], full.controller["task_encoder"])


def test_no_planning_drops_the_planner_objective_only():
    state, new, metrics = one_update("hissd-no-planning")
    assert metrics["planner_loss"] == 0 and "state_error" not in metrics
    assert same(new.planner["predictor"], state.planner["predictor"])  # nothing feeds it
    assert not same(new.planner["skill_encoder"], state.planner["skill_encoder"])  # BC does
    assert_terms_equal("hissd-no-planning", ["value_loss", "infonce"])


def test_no_prediction_drops_the_state_term_only():
    state, new, metrics = one_update("hissd-no-prediction")
    _, full_new, _ = one_update("hissd")
    for head in ("ally_state", "enemy_state"):  # fed by the state term alone
        params = lambda s, head=head: s.planner["predictor"]["params"][head]
        assert same(params(new), params(state))
        assert not same(params(full_new), params(state))
    assert not same(new.planner["predictor"]["params"]["local_information"],
                    state.planner["predictor"]["params"]["local_information"])  # fmt: skip
    # the state error is still measured (logged), only not optimised
    assert_terms_equal("hissd-no-prediction", ["value_loss", "state_error", "local_error",
                                               "planner_weight", "infonce"])  # fmt: skip
    assert metrics["planner_loss"] < one_update("hissd")[2]["planner_loss"]


def test_half_negative_changes_only_the_contrastive_term():
    _, _, metrics = one_update("hissd-half-negative")
    assert_terms_equal("hissd-half-negative", UNCHANGED_BY_THE_CONTRASTIVE_TERM)
    # fewer negatives: a smaller InfoNCE denominator on the same queries and positives
    assert 0 < metrics["infonce"] < one_update("hissd")[2]["infonce"]


def test_l2_loss_changes_only_the_contrastive_term_and_trains_its_predictor():
    state, new, metrics = one_update("hissd-l2-loss")
    full, _, _ = one_update("hissd")
    assert "byol_predictor" not in full.controller  # only the l2 variant has the head
    assert not same(new.controller["byol_predictor"], state.controller["byol_predictor"])
    assert 0 < metrics["infonce"] < 4  # 2 - 2 cos, averaged
    assert_terms_equal("hissd-l2-loss", UNCHANGED_BY_THE_CONTRASTIVE_TERM)


def test_no_specific_drops_the_task_skill_and_the_contrastive_term():
    state, new, metrics = one_update("hissd-no-specific")
    assert metrics["infonce"] == 0
    # no gradient reaches the task encoder: neither InfoNCE nor the decoder uses z
    assert same(new.controller["task_encoder"], state.controller["task_encoder"])
    assert_terms_equal("hissd-no-specific", ["value_loss", "planner_loss", "state_error",
                                             "local_error", "planner_weight"])  # fmt: skip
