#!/bin/bash
# Table I's deployed tier re-run on the current loop, in a worktree, so that main's table keeps one
# loop's cells until every row is done. Resumable (each run's deployed.json). From main's root:
#   git worktree add /work/wt/t17 HEAD && mkdir -p /work/wt/t17/bin
#   cp target/release/examples/deploy /work/wt/t17/bin/          # built from this tree
#   cp py/vlpr_bridge/python/vlpr_bridge/_native*.so /work/wt/t17/py/vlpr_bridge/python/vlpr_bridge/
#   (in /work/wt/t17: move every docs/table1/runs/*/result.json's deployed_cells to
#    docs/table1/superseded/deployed-s16/NAME.json and delete the key)
#   bash docs/session17/deployed17.sh
# When every row is done, copy the runs' result.json back to main and re-aggregate.
# Run it on a quiet machine (about 80 minutes alone): beside builds and training, the daemons stall
# and the twins end episodes in Timeout, which table1 now re-runs (3 attempts) instead of counting.
cd /work/wt/t17
export PYTHONPATH=/work/wt/t17/py/vlpr_bridge/python RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
/work/main/.venv/bin/python -m vlpr_bridge.table1 --tier deployed --budget 100000 --seeds 3 --out docs/table1 --difficulty easy --obs local \
  --methods proposed,wo_mllm,sac_standard,sac_replay,oracle,td3,ddpg,ppo --deploy-bin bin/deploy --deploy-jobs 10
echo "rc=$?"
