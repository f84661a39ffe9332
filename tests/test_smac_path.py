"""The SMAC path: training on the authors' ODIS tree, one layout per run, and the
StarCraft II evaluation's one-line errors. StarCraft II cannot be installed here, so no
test plays it (the README says that path is untested in CI)."""

import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from hissd.benchmarks import load_training_datasets
from hissd.cli import main
from hissd.data import DatasetInfo, EpisodeData, LayoutMismatchError, write_dataset
from hissd.data.catalog import parse_data_option
from hissd.data.sampler import MultiTaskSampler
from hissd.envs import get_map
from hissd.envs.smac_maps import SmacMapSpec, get_smac_map
from hissd.layouts import PYMARL_LAYOUT


def episodes(n: int, k: int, obs: int, state: int, actions: int, t: int = 4) -> EpisodeData:
    """``n`` zero episodes of ``t - 1`` transitions that keep the episode convention."""
    filled = np.zeros((n, t, 1), np.int64)
    filled[:, : t - 1] = 1
    return EpisodeData(
        obs=np.zeros((n, t, k, obs), np.float32), state=np.zeros((n, t, state), np.float32),
        actions=np.zeros((n, t, k, 1), np.int64),
        avail_actions=np.ones((n, t, k, actions), np.int32),
        reward=np.zeros((n, t, 1), np.float32), terminated=np.zeros((n, t, 1), np.uint8),
        filled=filled, won=np.zeros(n, bool), episode_return=np.zeros(n, np.float32),
        episode_length=np.full(n, t - 1, np.int32),
    )  # fmt: skip


def smax_data(name: str) -> EpisodeData:
    spec = get_map(name)
    return episodes(2, spec.num_allies, spec.obs_size, spec.state_size, spec.num_actions)


def smac_data(name: str) -> EpisodeData:
    spec = get_smac_map(name)
    return episodes(2, spec.num_allies, spec.obs_size, spec.state_size, spec.num_actions)


def one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("hissd: error: ") and "\n" not in err, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err
    return err


def test_the_data_option_names_a_format():
    assert parse_data_option("pymarl:/data/odis") == ("pymarl", "/data/odis")
    assert parse_data_option("data") == ("hissd", "data")
    assert parse_data_option("hissd:d") == ("hissd", "d")


def test_one_training_run_takes_one_observation_layout(tmp_path):
    write_dataset(tmp_path / "3m" / "expert.h5", smax_data("3m"), DatasetInfo("3m", "expert"))
    converted = tmp_path / "5m" / "expert.h5"  # the authors' 5m data in our files
    write_dataset(converted, smac_data("5m"),
                  DatasetInfo("5m", "expert", layout=PYMARL_LAYOUT))  # fmt: skip
    with pytest.raises(LayoutMismatchError) as error:
        load_training_datasets("marine-easy", "expert", tmp_path, tasks=("3m", "5m"))
    message = str(error.value)
    assert message.startswith(f"{converted}: field 'layout': expected 'smax-unit-list-v1'")
    assert "\n" not in message and PYMARL_LAYOUT in message
    # files of one layout load, each with the map of its layout
    ((spec, _),) = load_training_datasets("marine-easy", "expert", tmp_path, tasks=("5m",))
    assert isinstance(spec, SmacMapSpec) and spec.obs_size == 50

    # the sampler refuses mixed layouts, and SMAC maps whose tokens differ in width
    with pytest.raises(LayoutMismatchError, match="one training run takes one observation"):
        MultiTaskSampler([(get_map("3m"), smax_data("3m")),
                          (get_smac_map("5m"), smac_data("5m"))], 1)  # fmt: skip
    with pytest.raises(LayoutMismatchError, match="widths"):
        MultiTaskSampler([(get_smac_map("3m"), smac_data("3m")),
                          (get_smac_map("2s3z"), smac_data("2s3z"))], 1)  # fmt: skip


def test_a_smac_run_refuses_smax_evaluation():
    from hissd.methods import build
    from hissd.training import train

    method, config = build("bc-t", "tiny", data_format="pymarl")
    assert method.config.lr > 0
    with pytest.raises(LayoutMismatchError, match="cannot act in SMAX"):
        train(method, config, "unused", datasets=[(get_smac_map("3m"), smac_data("3m"))],
              evaluate_tasks=["3m"])  # fmt: skip
    hissd, _ = build("hissd", "tiny", data_format="pymarl")
    assert hissd.config.reward_scale == 1.0  # SMAC rewards are on the paper's scale


def fake_run(directory: Path, layout: str | None) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    record = {"method": "bc-t", "method_config": {}, "train_config": {}, "tasks": ["3m"]}
    (directory / "config.json").write_text(json.dumps(
        record if layout is None else {**record, "layout": layout}))
    return directory


def test_layout_mismatches_between_runs_and_environments_are_one_line(tmp_path, capsys):
    smac_run = fake_run(tmp_path / "smac", PYMARL_LAYOUT)
    assert main(["evaluate", "--checkpoint", str(smac_run)]) == 2
    one_line_error(capsys, f"{smac_run / 'config.json'}: field 'layout'", "--env smac")
    smax_run = fake_run(tmp_path / "smax", None)
    assert main(["evaluate", "--env", "smac", "--checkpoint", str(smax_run)]) == 2
    one_line_error(capsys, "expected 'pymarl-smac', got 'smax-unit-list-v1'")
    assert main(["evaluate", "--env", "smac"]) == 2
    one_line_error(capsys, "--checkpoint RUN")


def test_a_missing_smac_or_starcraft_ii_is_one_line(tmp_path, capsys, monkeypatch):
    run = fake_run(tmp_path / "smac", PYMARL_LAYOUT)
    monkeypatch.setitem(sys.modules, "smac", None)  # not installed: import fails
    assert main(["evaluate", "--env", "smac", "--checkpoint", str(run), "--maps", "3m"]) == 2
    one_line_error(capsys, "needs the SMAC package", "pip install", "[smac]")
    # smac importable, the game absent
    fake = types.ModuleType("smac.env")
    fake.StarCraft2Env = object
    monkeypatch.setitem(sys.modules, "smac", types.ModuleType("smac"))
    monkeypatch.setitem(sys.modules, "smac.env", fake)
    monkeypatch.setenv("SC2PATH", str(tmp_path / "StarCraftII"))
    assert main(["evaluate", "--env", "smac", "--checkpoint", str(run), "--maps", "3m"]) == 2
    one_line_error(capsys, f"StarCraft II is not installed at {tmp_path / 'StarCraftII'}")
    (tmp_path / "StarCraftII" / "Versions").mkdir(parents=True)
    assert main(["evaluate", "--env", "smac", "--checkpoint", str(run), "--maps", "3m"]) == 2
    one_line_error(capsys, "no map file for 3m")


def test_hissd_trains_on_the_authors_odis_tree(tmp_path, capsys):
    """A tiny HiSSD run on the real 3m sample through ``--data pymarl:``: one update,
    a checkpoint, SMAX evaluation skipped and said so."""
    from conftest import odis_sample

    root = odis_sample("3m", "medium").parents[1]
    out = tmp_path / "run"
    assert main(["train", "--method", "hissd", "--config", "tiny", "--data", f"pymarl:{root}",
                 "--maps", "3m", "--quality", "medium", "--out", str(out),
                 "updates=1", "checkpoint_every=1"]) == 0  # fmt: skip
    assert "evaluation skipped" in " ".join(capsys.readouterr().out.split())
    assert (out / "checkpoint.msgpack").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["layout"] == PYMARL_LAYOUT and summary["tasks"] == ["3m"]
    assert summary["final"] == {} and "StarCraft II" in summary["evaluation"]
    assert summary["train_config"]["data_format"] == "pymarl"
    # the authors' files record no checksum: the run names its data by the arrays' sha256
    from hissd.data.pymarl import read_pymarl_dir
    from hissd.training import dataset_checksums

    data, _ = read_pymarl_dir(odis_sample("3m", "medium"))
    assert summary["datasets"] == dataset_checksums([(get_smac_map("3m"), data)])
    metrics = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert np.isfinite(metrics[-1]["loss"]) and metrics[-1]["step"] == 1
    # its policy loads for StarCraft II, and is refused for SMAX
    assert main(["evaluate", "--checkpoint", str(out)]) == 2
    one_line_error(capsys, "field 'layout'")
