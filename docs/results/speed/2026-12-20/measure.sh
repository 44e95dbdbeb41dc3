#!/usr/bin/env bash
# speed table measurements with the study paused (SIGSTOP), resumed at the end
set -u
cd /work/main
export MPLBACKEND=Agg NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1
sid=$(ps -o sid= -p $(pgrep -f "bin/skylane study" | head -1) | tr -d ' ')
pkill -STOP -s $sid
trap 'pkill -CONT -s '$sid EXIT
sleep 2
O=/work/speed/out; mkdir -p $O
date -u > $O/start
for r in 1 2; do .venv/bin/skylane bench --json > $O/bench$r.json 2>/dev/null; done
for r in 1 2; do .venv/bin/python benchmarks/vs_highway_env.py > $O/vs_hw$r.json 2>/dev/null; done
.venv/bin/python benchmarks/bench_learner.py > $O/bench_learner.txt 2>&1
.venv/bin/python /work/speed/train_ab.py > $O/train_ab.json 2>$O/train_ab.err
.venv/bin/python benchmarks/bench_population.py --repeats 2 > $O/population.json 2>$O/population.err
# two workers: whole trainings alone and two side by side, twice each
for r in 1 2; do
  /usr/bin/time -f %e -o $O/alone$r .venv/bin/skylane train --episodes 200 --out /tmp/sc_alone$r --json > /dev/null 2>&1
  /usr/bin/time -f %e -o $O/pairA$r .venv/bin/skylane train --episodes 200 --out /tmp/sc_pa$r --json > /dev/null 2>&1 &
  /usr/bin/time -f %e -o $O/pairB$r .venv/bin/skylane train --episodes 200 --seed 1 --out /tmp/sc_pb$r --json > /dev/null 2>&1 &
  wait
done
date -u > $O/end
