"""skylane train, 150 episodes BDDQN: the hand-written gradient and autograd, alternated; metrics.csv compared."""
import filecmp, json, sys, tempfile, time
import torch
torch.set_num_threads(1)
from skylane.agents import train
from skylane.agents import dqn
from skylane.config import SkylaneConfig

orig = dqn.Learner.__init__
def run(autograd, out):
    def init(self, *a, **k):
        k.setdefault("autograd", autograd)
        orig(self, *a, **k)
    dqn.Learner.__init__ = init
    try:
        t = time.perf_counter()
        train(SkylaneConfig(), 150, out, progress=False)
        return time.perf_counter() - t
    finally:
        dqn.Learner.__init__ = orig
res = {"hand": [], "autograd": []}
with tempfile.TemporaryDirectory() as d:
    for r in range(2):
        for key in res:
            res[key].append(run(key == "autograd", f"{d}/{key}{r}"))
    res["metrics_identical"] = all(filecmp.cmp(f"{d}/hand{r}/metrics.csv", f"{d}/autograd{r}/metrics.csv", shallow=False) for r in range(2))
print(json.dumps(res))
