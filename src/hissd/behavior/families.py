"""Behaviour-policy families: which set of data makers a SMAX dataset comes from.

The paper's source datasets come from policies learnt task by task, so the play differs
from task to task, which is what makes unseen tasks hard for plain imitation. Two named
families of the eight SMAX source maps' behaviour policies live side by side under
``behavior_policies/<family>/<map>/``:

- ``independent``: each map's policy learnt on that map alone, from random weights: no
  ``--init-from``, no curriculum, no other map's policy in its history; the default
  (:data:`DEFAULT_FAMILY`) since all eight maps have one;
- ``shared``: the earlier policies, most of them one policy fine-tuned across maps
  (5m_vs_6m's MAT expert made 3m's, 5m's and 9m_vs_10m's; 2s3z's made 2s4z's, whose made
  3s5z's), kept so that the results trained on their data stay reproducible.

Every exported map records its checkpoints' whole initialisation history
(``"initialisation"`` in ``behavior.json``: the runs, oldest first, each with the map it
learnt on, its learner, its environment steps and the checkpoint it started from), which
the dataset cards and every training run's record repeat. MaMuJoCo's SAC policies are not
in a family: they stay at ``behavior_policies/<task>/``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from hissd.errors import HissdError

# The committed behaviour policies, installed with the package (defined here, a light
# module the command line reads at start-up, rather than beside the policies' loaders)
DEFAULT_POLICY_DIR = Path(__file__).resolve().parent.parent / "behavior_policies"

FAMILIES = {
    "independent": "each map's behaviour policy learnt on that map alone, from random weights",
    "shared": "the earlier behaviour policies, most fine-tuned from another map's policy",
}
# The default of `hissd data collect`, `hissd sweep`, `hissd train` and the demo: the
# independent family, complete since 9m_vs_10m's MAT from scratch met its target (12.6 M
# steps). tests/behavior/test_families.py checks that the family still holds every map.
DEFAULT_FAMILY = "independent"
# The commands that make a family's policies, for the error that says one is missing.
_MAKES = {
    "independent": "scripts/train_behavior_independent.sh, then `hissd behavior export --run "
                   "RUN --family independent`",
    "shared": "`hissd behavior export --run RUN --family shared`",
}  # fmt: skip


def check_family(family: str) -> str:
    """``family`` if it is one of :data:`FAMILIES`, else a one-line error."""
    if family not in FAMILIES:
        raise HissdError(f"unknown behaviour family {family!r}: expected one of "
                         f"{', '.join(FAMILIES)}")  # fmt: skip
    return family


def family_policy_dir(family: str, root: str | Path | None = None) -> Path:
    """``<root>/<family>``: where a family's maps live (``root``: the committed
    ``behavior_policies/`` of the package by default)."""
    return Path(root or DEFAULT_POLICY_DIR) / check_family(family)


def family_data_dir(family: str, root: str | Path = "data") -> Path:
    """``<root>/<family>``: the default directory of a family's datasets, so the two
    families' files of one map never overwrite each other."""
    return Path(root) / check_family(family)


def require_family_policies(family: str, maps: Iterable[str],
                            root: str | Path | None = None) -> Path:  # fmt: skip
    """The family's policy directory, once every one of ``maps`` has an exported expert
    there; a one-line error naming the first missing map and what makes it otherwise."""
    policy_dir = family_policy_dir(family, root)
    for name in maps:
        expert = policy_dir / name / "expert.msgpack"
        if not expert.exists():
            raise HissdError(f"{expert}: the {family!r} behaviour family has no policy for "
                             f"{name} yet; make it with {_MAKES[family]}")  # fmt: skip
    return policy_dir


def family_of(policy_dir: str | Path) -> str:
    """The family a map's policy directory belongs to (``.../<family>/<map>``), or ``""``
    for one outside any family (a user's own export directory)."""
    parent = Path(policy_dir).resolve().parent.name
    return parent if parent in FAMILIES else ""


# ------------------------------------------------------------------------ initialisation
def run_step(map_name: str, run: str, learner: str, env_steps: int,
             init_from: str | None) -> dict:  # fmt: skip
    """One run of an initialisation history: the map it learnt on, its name, learner and
    environment steps, and the checkpoint it started from (``RUN/ckpt_N.msgpack``; None:
    random weights)."""
    return {"map": map_name, "run": run, "learner": learner, "env_steps": int(env_steps),
            "init_from": init_from}  # fmt: skip


def is_from_scratch(history: Sequence[dict], map_name: str) -> bool:
    """Whether a checkpoint's history is one run on ``map_name`` from random weights."""
    return (len(history) == 1 and history[0]["init_from"] is None
            and history[0]["map"] == map_name)  # fmt: skip


def describe_initialisation(history: Sequence[dict]) -> str:
    """The history in words, e.g. ``from scratch`` or ``from scratch on 5m_vs_6m
    (ppo_5m_vs_6m_mava: PPO, MAT, 9.96 M steps), then on 3m from
    ppo_5m_vs_6m_mava/ckpt_00608.msgpack (ppo_3m_mat: PPO, MAT, 1.05 M steps)``."""
    if not history:
        return "not recorded"

    def run(step: dict) -> str:
        return f"{step['run']}: {step['learner']}, {step['env_steps'] / 1e6:.2f} M steps"

    first = history[0]
    if len(history) == 1 and first["init_from"] is None:
        return f"from scratch ({run(first)})"
    text = (f"from scratch on {first['map']} ({run(first)})" if first["init_from"] is None
            else f"on {first['map']} from {first['init_from']} ({run(first)}; earlier "
                 "history not recorded)")  # fmt: skip
    for step in history[1:]:
        text += f", then on {step['map']} from {step['init_from']} ({run(step)})"
    return text


def initialisation_of(meta: dict, quality: str) -> list[dict]:
    """A map's ``behavior.json`` history of its ``quality`` checkpoint (``expert`` or
    ``medium``), ``[]`` when the export predates the record."""
    return list((meta.get("initialisation") or {}).get(quality) or [])


def known_history(run_name: str, roots: Sequence[Path]) -> list[dict] | None:
    """The recorded history that ends with run ``run_name``, from any exported map's
    ``behavior.json`` under ``roots`` (a run fine-tuned from a committed policy's run
    inherits that run's history), or None."""
    for root in roots:
        for path in sorted(Path(root).glob("*/*/behavior.json")):
            meta = json.loads(path.read_text())
            for quality in ("expert", "medium"):
                history = initialisation_of(meta, quality)
                for i, step in enumerate(history):
                    if step["run"] == run_name:
                        return history[: i + 1]
    return None
