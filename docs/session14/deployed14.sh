#!/bin/bash
# Session 14: Table I's deployed tier re-run on the current loop, in the worktree /work/wt/t14 (resumable).
cd /work/wt/t14
export PYTHONPATH=/work/wt/t14/py/vlpr_bridge/python RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
/work/main/.venv/bin/python -m vlpr_bridge.table1 --tier deployed --budget 100000 --seeds 3 --out docs/table1 --difficulty easy --obs local \
  --methods proposed,wo_mllm,sac_standard,sac_replay,oracle,td3,ddpg,ppo --deploy-bin bin/deploy --deploy-jobs 10
echo "rc=$?"
