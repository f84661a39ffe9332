"""The method-agnostic trainer: an interrupted run resumes to the same parameters."""

import json

import pytest

from hissd.methods.hissd import Hissd, HissdConfig
from hissd.training import CHECKPOINT, CheckpointMismatchError, TrainConfig, train

TINY = HissdConfig(dim=16, mlp_dim=32, contrastive_samples=8)
RUN = TrainConfig(updates=4, batch_per_task=2, checkpoint_every=2, log_every=1)


class Interrupted(Exception):
    pass


def test_resume_reproduces_the_uninterrupted_run(tmp_path, random_dataset):
    datasets = [random_dataset("3m"), random_dataset("4m")]
    method = Hissd(TINY)
    train(method, RUN, datasets, tmp_path / "full", progress=False, evaluate_tasks=[])

    def kill_at_2(step):
        if step == 2:
            raise Interrupted

    with pytest.raises(Interrupted):
        train(method, RUN, datasets, tmp_path / "cut", progress=False, evaluate_tasks=[],
              on_checkpoint=kill_at_2)  # fmt: skip
    assert json.loads((tmp_path / "cut" / "checkpoint.json").read_text())["step"] == 2
    train(method, RUN, datasets, tmp_path / "cut", resume=True, progress=False, evaluate_tasks=[])

    full = (tmp_path / "full" / CHECKPOINT).read_bytes()
    assert (tmp_path / "cut" / CHECKPOINT).read_bytes() == full
    metrics = lambda run: [json.loads(x) for x in (tmp_path / run / "metrics.jsonl").open()]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(metrics("cut")) == strip(metrics("full"))
    assert [m["step"] for m in metrics("cut")] == [1, 2, 3, 4]

    # a checkpoint of another config is refused with the differing field named
    other = Hissd(HissdConfig(dim=16, mlp_dim=32, contrastive_samples=8, beta=0.5))
    with pytest.raises(CheckpointMismatchError, match="beta"):
        train(other, RUN, datasets, tmp_path / "full", resume=True, progress=False,
              evaluate_tasks=[])  # fmt: skip
