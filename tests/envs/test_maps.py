"""Map names and task sets: sizes, built-in maps, and the errors for unknown names."""

import pytest

from hissd.envs import TASK_SETS, UnknownMapError, UnknownTaskSetError, get_map, get_task_set
from hissd.envs.maps import MARINE, STALKER, ZEALOT


@pytest.mark.parametrize(
    ("name", "allies", "enemies", "obs", "state", "actions"),
    [
        ("3m", 3, 3, 75, 72, 8),
        ("5m_vs_6m", 5, 6, 140, 132, 11),
        ("20m_vs_22m", 20, 22, 13 * 41 + 10, 12 * 42, 27),
        ("2s4z", 6, 6, 13 * 11 + 10, 12 * 12, 11),
        ("1s3z_vs_2s3z", 4, 5, 13 * 8 + 10, 12 * 9, 10),
    ],
)
def test_sizes_follow_the_smax_layout(name, allies, enemies, obs, state, actions):
    spec = get_map(name)
    assert (spec.num_allies, spec.num_enemies) == (allies, enemies)
    assert (spec.obs_size, spec.state_size, spec.num_actions) == (obs, state, actions)


def test_stalkers_come_before_zealots():
    assert get_map("2s4z").ally_types == (STALKER,) * 2 + (ZEALOT,) * 4
    assert get_map("1s3z_vs_2s3z").enemy_types == (STALKER,) * 2 + (ZEALOT,) * 3
    assert set(get_map("13m_vs_15m").unit_types) == {MARINE}


def test_builtin_maps_keep_their_own_definition():
    from jaxmarl.environments.smax.smax_env import MAP_NAME_TO_SCENARIO

    for name in ("3m", "2s3z", "3s5z", "5m_vs_6m", "3s_vs_5z", "6h_vs_8z"):
        spec = get_map(name)
        scenario = MAP_NAME_TO_SCENARIO[name]
        assert spec.builtin
        assert spec.unit_types == tuple(int(t) for t in scenario.unit_types)
        assert spec.num_allies == scenario.num_allies


@pytest.mark.parametrize("name", ["3x", "m3", "0m", "3m_vs_", "2s3z_vs_3m", "", "10m_vs_11"])
def test_unknown_map_fails_with_one_line_listing_forms(name):
    with pytest.raises(UnknownMapError) as err:
        get_map(name)
    message = str(err.value)
    assert "\n" not in message
    assert repr(name) in message
    for form in ("Nm", "Nm_vs_Mm", "XsYz", "XsYz_vs_AsBz"):
        assert form in message


def test_unknown_task_set_lists_known_sets():
    with pytest.raises(UnknownTaskSetError, match="marine-easy, marine-hard, stalker-zealot"):
        get_task_set("marine-medium")


def test_task_sets_match_the_spec():
    assert get_task_set("marine-hard").source == ("3m", "5m_vs_6m", "9m_vs_10m")
    assert len(get_task_set("marine-hard").unseen) == 9
    assert get_task_set("marine-easy").source == ("3m", "5m", "10m")
    assert get_task_set("stalker-zealot").source == ("2s3z", "2s4z", "3s5z")
    assert len(get_task_set("stalker-zealot").unseen) == 10
    for task_set in TASK_SETS.values():
        assert not set(task_set.source) & set(task_set.unseen)
        if task_set.benchmark != "smax":
            continue  # MaMuJoCo tasks: tests/envs/test_mamujoco.py
        kinds = {frozenset(m.unit_types) for m in task_set.maps()}
        assert len(kinds) == 1  # one unit mix per set, different counts
    assert get_task_set("marine-hard").max_allies == 13
    assert get_task_set("marine-hard").max_enemies == 15


def test_importing_the_environments_keeps_pythons_streams(monkeypatch):
    """jaxmarl resets sys.stdout/sys.stderr to the process's originals when imported; the
    package restores whatever streams were in place (a notebook's, pytest's capture)."""
    import importlib
    import io
    import sys

    import hissd.envs

    out, err = io.StringIO(), io.StringIO()
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(sys, "stderr", err)
    for name in [m for m in sys.modules if m == "jaxmarl" or m.startswith("jaxmarl.")]:
        monkeypatch.delitem(sys.modules, name)
    importlib.reload(hissd.envs)
    assert sys.stdout is out and sys.stderr is err


def test_the_environments_import_smax_alone_and_leave_jaxmarl_importable():
    """``hissd.envs`` imports SMAX's modules without jaxmarl's other environments (seconds
    of every process's start); a later ``import jaxmarl`` is jaxmarl's own, ``make``
    included, and shares the SMAX modules already imported."""
    import subprocess
    import sys

    script = (
        "import sys\n"
        "import hissd.envs\n"
        "loaded = {m for m in sys.modules if m.startswith('jaxmarl')}\n"
        "assert 'jaxmarl.environments.smax' in loaded, loaded\n"
        "assert 'jaxmarl' not in loaded and 'jaxmarl.environments' not in loaded, loaded\n"
        "assert not any(m.startswith(('jaxmarl.environments.mpe', 'jaxmarl.environments.storm'))"
        " for m in loaded), loaded\n"
        "smax = sys.modules['jaxmarl.environments.smax']\n"
        "import jaxmarl\n"
        "from jaxmarl.environments import HeuristicEnemySMAX\n"
        "assert callable(jaxmarl.make) and HeuristicEnemySMAX is smax.HeuristicEnemySMAX\n"
    )
    subprocess.run([sys.executable, "-c", script], check=True, capture_output=True)
