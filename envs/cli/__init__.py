"""The application layer of :mod:`envs`: the environment's commands and its studies.

It sits above the environment: these modules import :mod:`envs` (the PettingZoo environment, its policies)
and the model, and nothing outside a ``cli`` package imports them (``tests/test_layers.py`` checks it).

- :mod:`envs.cli.commands`: ``swarm-search swarm-mc``, ``scaling`` and ``study``;
- :mod:`envs.cli.experiments`: Monte Carlo of N drones through the environment (the modes, the scaling study);
- :mod:`envs.cli.study`: the moving-target and several-targets studies;
- :mod:`envs.cli.diagnosis`: where a fused team loses time against independent drones (the fusion-tail study).
"""
