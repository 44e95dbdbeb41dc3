"""skylane's learning agents (docs/MODEL.md section 7): BDQN, BDDQN and the DDQN baseline, their training,
checkpoints and evaluation.

- :mod:`.algorithm` is the seam between the training loop and an algorithm (``act``, ``observe``, ``update``,
  ``state_dict``, ``policy``); :mod:`.dqn` is the DQN family, read top to bottom;

- :func:`train` trains ``config.agent.algo`` on the batched env core and writes metrics, TensorBoard logs, the
  resolved config and resumable checkpoints; :func:`train_population` trains several such runs in lockstep in one
  process (:mod:`.population`);
- :func:`load_policy` gives a checkpoint's greedy policy, :func:`save_policy` writes it alone (weights only);
- :func:`evaluate` runs any policy (learned or skylane.baselines) on evaluation episodes never used in
  training.
"""

import importlib
from typing import Any

# Resolved on first use (PEP 562), so that `import skylane.agents` (and `skylane --help`) does not pay for torch.
_EXPORTS = {
    "CheckpointError": "skylane.agents.checkpoint",
    "EvalResult": "skylane.agents.evaluation",
    "Algorithm": "skylane.agents.algorithm",
    "DQN": "skylane.agents.dqn",
    "GreedyPolicy": "skylane.agents.dqn",
    "evaluate": "skylane.agents.evaluation",
    "evaluation_seed": "skylane.agents.evaluation",
    "load_policy": "skylane.agents.evaluation",
    "save_policy": "skylane.agents.evaluation",
    "Learner": "skylane.agents.dqn",
    "make_algorithm": "skylane.agents.algorithm",
    "TrainingRun": "skylane.agents.training",
    "TrainResult": "skylane.agents.training",
    "train": "skylane.agents.training",
    "train_population": "skylane.agents.population",
}


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'skylane.agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


__all__ = [
    "DQN",
    "Algorithm",
    "CheckpointError",
    "EvalResult",
    "GreedyPolicy",
    "Learner",
    "TrainResult",
    "TrainingRun",
    "evaluate",
    "evaluation_seed",
    "load_policy",
    "make_algorithm",
    "save_policy",
    "train",
    "train_population",
]
