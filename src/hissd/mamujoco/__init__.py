"""MaMuJoCo (gymnasium-robotics' multi-agent MuJoCo), everything the benchmark owns: the
HalfCheetah tasks and their environment (:mod:`~hissd.mamujoco.env`), continuous
episodes in our HDF5 format (:mod:`~hissd.mamujoco.data`), the task-balanced transition
sampler (:mod:`~hissd.mamujoco.sampler`), the policy interface and reference policies
(:mod:`~hissd.mamujoco.policy`), evaluation (:mod:`~hissd.mamujoco.evaluation`), and the
data makers: the SAC learner (:mod:`~hissd.mamujoco.sac`), its export
(:mod:`~hissd.mamujoco.export`) and the collector (:mod:`~hissd.mamujoco.collect`). The
rest of the package reaches it through :data:`hissd.benchmarks.BENCHMARKS`
(:mod:`hissd.benchmarks.mamujoco`); its methods are ``hissd.methods.*_mujoco``, ``td3bc``
and ``iql``.
"""
