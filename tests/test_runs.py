"""The run-directory module: logs that survive an interruption, and where data lives."""

import json

import pytest

from hissd.data import DatasetNotFoundError, dataset_path, load_source_datasets
from hissd.errors import HissdError
from hissd.runs import (
    CHECKPOINT,
    append_jsonl,
    checkpoint_record_path,
    last_step,
    read_jsonl,
    resume_step,
    truncate_logs,
)


def test_a_log_cut_mid_line_reads_up_to_the_cut(tmp_path):
    log = tmp_path / "metrics.jsonl"
    for step in (1, 2):
        append_jsonl(log, {"step": step})
    with open(log, "a") as f:
        f.write('{"step": 3, "lo')  # the process died while appending
    assert read_jsonl(log) == [{"step": 1}, {"step": 2}]


def test_a_bad_line_before_the_last_is_an_error(tmp_path):
    log = tmp_path / "metrics.jsonl"
    log.write_text('{"step": 1}\nnot json\n{"step": 3}\n')
    with pytest.raises(HissdError, match=r"metrics\.jsonl: line 2 is not JSON"):
        read_jsonl(log)


def test_truncate_keeps_the_lines_up_to_the_checkpoint(tmp_path):
    for name in ("metrics.jsonl", "evaluations.jsonl"):
        for update in range(1, 6):
            append_jsonl(tmp_path / name, {"update": update})
    truncate_logs(tmp_path, 3, key="update")
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["update"] for line in lines] == [1, 2, 3]
    assert read_jsonl(tmp_path / "evaluations.jsonl")[-1] == {"update": 3}


def test_a_killed_run_resumes_from_its_checkpoint_not_its_last_log_line(tmp_path):
    """A sweep's progress bar starts a resumed run at its checkpoint (60,000), not at the
    updates the killed run logged after it (61,500), which the resume redoes."""
    assert resume_step(tmp_path) == 0
    for step in range(59_000, 62_000, 500):
        append_jsonl(tmp_path / "metrics.jsonl", {"step": step})
    assert resume_step(tmp_path) == 0  # logs alone: nothing to resume from
    (tmp_path / CHECKPOINT).write_bytes(b"")
    checkpoint_record_path(tmp_path).write_text(json.dumps({"step": 60_000}))
    assert (last_step(tmp_path), resume_step(tmp_path)) == (61_500, 60_000)
    checkpoint_record_path(tmp_path).write_text('{"step": ')  # cut while written
    assert resume_step(tmp_path) == 0


def test_a_missing_source_dataset_names_the_file_and_the_command(tmp_path):
    expected = str(dataset_path(tmp_path, "3m", "expert"))
    with pytest.raises(DatasetNotFoundError) as error:
        load_source_datasets("marine-easy", "expert", tmp_path)
    message = str(error.value)
    assert message.startswith(expected) and "\n" not in message
    assert "hissd data collect --task-set marine-easy --quality expert" in message


def test_a_checkpoint_of_the_earlier_state_layout_is_refused_by_name(tmp_path):
    import numpy as np

    from hissd.runs import CHECKPOINT, CheckpointMismatchError, load_checkpoint, save_checkpoint

    state = {"params": np.zeros(3, np.float32)}
    save_checkpoint(tmp_path, state, 7, {"method": "bc-t"})
    restored, step = load_checkpoint(tmp_path, state, {"method": "bc-t"})
    assert step == 7 and np.array_equal(restored["params"], state["params"])
    record = tmp_path / CHECKPOINT.replace(".msgpack", ".json")
    meta = json.loads(record.read_text())
    del meta["state_format"]  # as written before the optimiser state was one flat vector
    record.write_text(json.dumps(meta))
    with pytest.raises(CheckpointMismatchError, match=r"checkpoint\.json: field 'state_format'"):
        load_checkpoint(tmp_path, state, {"method": "bc-t"})


def test_a_missing_field_means_the_same_on_resume_as_in_reports():
    """A field a record lacks (written before the field existed) is the variant's value
    for a registered variant, whether a checkpoint is resumed, a sweep reuses a run, or a
    report tells settings apart."""
    from hissd.methods import build, recorded_defaults
    from hissd.runs import config_differences, jsonable_config
    from hissd.training import config_defaults

    method, _ = build("hissd-no-planning", "tiny")
    defaults = config_defaults(method)
    assert defaults == recorded_defaults("hissd-no-planning")
    assert defaults["method_config"]["planning"] is False
    record = jsonable_config(method.config)
    older = {k: v for k, v in record.items() if k != "planning"}
    assert config_differences(older, record, defaults["method_config"]) == []
    # with the class's defaults the same record would read as HiSSD with its planner
    assert config_differences(older, record, jsonable_config(type(method.config)())) == [
        "planning"]


def test_an_unreadable_checkpoint_record_is_refused_by_name(tmp_path):
    import numpy as np

    from hissd.runs import CHECKPOINT, checkpoint_wall, load_checkpoint, save_checkpoint

    state = {"params": np.zeros(3, np.float32)}
    save_checkpoint(tmp_path, state, 7, {"method": "bc-t"}, wall_s=12.5)
    assert checkpoint_wall(tmp_path) == 12.5
    (tmp_path / CHECKPOINT).with_suffix(".json").write_text('{"method": "bc')
    for read in (lambda: checkpoint_wall(tmp_path),
                 lambda: load_checkpoint(tmp_path, state, {"method": "bc-t"})):  # fmt: skip
        with pytest.raises(HissdError, match=r"checkpoint\.json: cannot read the checkpoint"):
            read()


def test_runs_at_two_settings_get_labels_that_name_their_method():
    """The report tells a method's settings apart by label; the plots and the summary
    table read the method back from it (one colour per method, ablations left out)."""
    from hissd.runs import RunResult, distinguish_settings, method_of

    def run(path, updates):
        return RunResult(path, "bc-t", "marine-hard", "expert", 0, {}, {}, None, updates,
                         settings={"method_config": {"lr": 1e-3},
                                   "train_config": {"updates": updates}})

    told = distinguish_settings([run("a", 20), run("b", 200), run("c", 200)])
    assert [r.method for r in told] == ["bc-t (updates=20)", "bc-t (updates=200)",
                                        "bc-t (updates=200)"]
    assert {method_of(r.method) for r in told} == {"bc-t"} == {r.variant_of for r in told}
    assert method_of("hissd-no-planning") == "hissd-no-planning"
    # one setting: the runs keep their name
    assert [r.method for r in distinguish_settings([run("a", 20), run("b", 20)])] == ["bc-t"] * 2
