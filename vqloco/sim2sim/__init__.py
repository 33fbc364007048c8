"""Sim-to-sim: an exported policy in native MuJoCo, scored like in training, next to its MJX numbers.

* :mod:`vqloco.sim2sim.native`: the native MuJoCo test bed (all collisions, default solver, 1 ms steps,
  latency, observation noise, torque-speed limit, randomization);
* :mod:`vqloco.sim2sim.rollout`: the exported policy (vqloco.deploy, never JAX) driving it on clips or
  commands;
* :mod:`vqloco.sim2sim.metrics`: the training env's reward tables and fall tests on the recorded states;
* :mod:`vqloco.sim2sim.compare`: ``vqloco sim2sim``, the native numbers beside the same policy's MJX ones.
"""
