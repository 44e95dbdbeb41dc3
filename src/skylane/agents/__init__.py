"""skylane's learning agents (SPEC.md section 7): BDQN, BDDQN and the DDQN baseline, their training,
checkpoints and evaluation.

- :func:`train` trains ``config.agent.algo`` on the batched env core and writes metrics, TensorBoard logs, the
  resolved config and resumable checkpoints;
- :func:`load_policy` gives a checkpoint's greedy policy;
- :func:`evaluate` runs any policy (learned or skylane.baselines) on evaluation episodes never used in
  training.
"""

from skylane.agents.checkpoint import CheckpointError
from skylane.agents.evaluate import EvalResult, GreedyPolicy, evaluate, evaluation_seed, load_policy
from skylane.agents.learner import Learner
from skylane.agents.train import TrainingRun, TrainResult, train

__all__ = [
    "CheckpointError",
    "EvalResult",
    "GreedyPolicy",
    "Learner",
    "TrainResult",
    "TrainingRun",
    "evaluate",
    "evaluation_seed",
    "load_policy",
    "train",
]
