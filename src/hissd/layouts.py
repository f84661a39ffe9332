"""The observation layouts a dataset or a run may be in, by name: a leaf module (it imports
nothing), so that the environments, the data readers and the benchmarks all name them
without importing one another.

- :data:`SMAX_LAYOUT`: SMAX's unit list, which :mod:`hissd.envs.tokens` splits into entity
  tokens (our files of SMAX play);
- :data:`PYMARL_LAYOUT` (= :data:`SMAC_LAYOUT`): SMAC's observations as PyMARL records
  them (the authors' ODIS/HiSSD data), tokenised by :mod:`hissd.envs.smac_layout`;
- :data:`MAMUJOCO_LAYOUT`: MaMuJoCo's per-agent observations padded to the task set's
  widest (:mod:`hissd.mamujoco.env`).
"""

SMAX_LAYOUT = "smax-unit-list-v1"
PYMARL_LAYOUT = "pymarl-smac"
SMAC_LAYOUT = PYMARL_LAYOUT  # the dataset cards' name of SMAC's observation layout
MAMUJOCO_LAYOUT = "mamujoco-padded-v1"
