"""Bridges to the multi-agent RL ecosystem, each behind the ``[marl]`` extra (``pip install "skylane[marl]"``).

- ``skylane.integrations.torchrl``: :func:`~skylane.integrations.torchrl.make_torchrl_env`, a TorchRL env of the
  PettingZoo view that passes ``torchrl.envs.utils.check_env_specs``;
- ``skylane.integrations.benchmarl``: a BenchMARL task of any SkylaneConfig (IPPO, MAPPO, QMIX, ... with no glue)
  and the policy adapter that evaluates a trained BenchMARL policy with skylane's own metrics;
- ``skylane.integrations.marl_study``: ``skylane study marl``, IPPO and MAPPO beside BDDQN, DDQN, A3@vmax and the
  oracle.

Nothing here is imported by ``import skylane``; each module imports its library at import time and says which
extra to install when it is absent.
"""
