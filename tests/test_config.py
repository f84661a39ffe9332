"""Config overrides: types are parsed and checked, unknown fields are named."""

import pytest

from hissd.behavior.mappo import MappoConfig
from hissd.config import ConfigError, apply_overrides, load_yaml
from hissd.methods import build
from hissd.methods.hissd import HissdConfig


def test_overrides_are_parsed_and_cast():
    config = apply_overrides(MappoConfig(), ["lr=1e-4", "hidden=64", "init_from=null",
                                             "target_win_rate=0.9", "map=5m"])  # fmt: skip
    assert config.lr == 1e-4 and isinstance(config.lr, float)
    assert config.hidden == 64 and config.init_from is None
    assert config.target_win_rate == 0.9 and config.map == "5m"


@pytest.mark.parametrize(
    ("override", "message"),
    [("hiden=64", "unknown config field 'hiden'"), ("hidden=1.5", "'hidden': expected int"),
     ("hidden", "expected key=value"), ("lr=fast", "'lr': expected float")],
)  # fmt: skip
def test_bad_overrides_name_the_field(override, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides(MappoConfig(), [override])


@pytest.mark.parametrize("override", ["hidden=256,256", "hidden=[256, 256]", "hidden=256, 256"])
def test_tuple_fields_take_a_list_or_a_comma_separated_one(override):
    """``hidden=256,256`` is two layers of 256, not the one-string tuple ``('256,256',)``
    that a network would only reject at its first call."""
    from hissd.methods.td3bc import Td3BcConfig

    assert apply_overrides(Td3BcConfig(), [override]).hidden == (256, 256)
    assert apply_overrides(Td3BcConfig(), ["hidden=64"]).hidden == (64,)


@pytest.mark.parametrize("override", ["hidden=256,wide", "hidden=[1.5]"])
def test_tuple_elements_are_cast_to_their_type(override):
    from hissd.methods.td3bc import Td3BcConfig

    with pytest.raises(ConfigError, match="'hidden': expected int"):
        apply_overrides(Td3BcConfig(), [override])


def test_presets_route_overrides_to_trainer_or_method(tmp_path):
    method, train = build("hissd", "small", ["updates=7", "beta=0.5"])
    assert train.updates == 7 and method.config.beta == 0.5 and method.config.dim == 32
    with pytest.raises(ConfigError, match="unknown config 'huge'"):
        build("hissd", "huge")
    path = tmp_path / "hissd.yaml"
    path.write_text("dim: 128\nalpha: 3\n")
    loaded = load_yaml(HissdConfig, path)
    assert loaded.dim == 128 and loaded.alpha == 3.0


@pytest.mark.parametrize("name", ["hissd", "bc-t", "odis"])
def test_paper_preset_uses_the_papers_weight_decay_per_task_set(name):
    # the paper's appendix: 1e-3 on stalker-zealot, 1e-4 elsewhere
    for task_set, decay in [("stalker-zealot", 1e-3), ("marine-hard", 1e-4), ("marine-easy", 1e-4)]:
        method, train = build(name, "paper", task_set=task_set)
        assert train.task_set == task_set and method.config.weight_decay == decay
    method, _ = build(name, "paper", ["task_set=stalker-zealot"])  # a trainer override
    assert method.config.weight_decay == 1e-3
    method, _ = build(name, "paper", ["weight_decay=0.01"], task_set="stalker-zealot")
    assert method.config.weight_decay == 0.01  # an explicit override wins
    method, _ = build(name, "small", task_set="stalker-zealot")  # the paper preset only
    assert method.config.weight_decay == 1e-4


def test_small_hissd_on_stalker_zealot_accumulates_its_gradient_over_micro_batches():
    """Its 101-step horizons: the same gradient (tests/methods/test_hissd_padding.py) in
    4 slices of the 8 episodes per task, about 1.3x faster; the other task sets and the
    methods without the field are unchanged."""
    method, train = build("hissd", "small", task_set="stalker-zealot")
    assert method.config.microbatches == 4 and train.batch_per_task % 4 == 0
    variant, _ = build("hissd-no-planning", "small", task_set="stalker-zealot")
    assert variant.config.microbatches == 4
    assert build("hissd", "small", task_set="marine-hard")[0].config.microbatches == 1
    assert not hasattr(build("bc-t", "small", task_set="stalker-zealot")[0].config, "microbatches")
