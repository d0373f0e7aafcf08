#!/usr/bin/env bash
# `separable + resample` against the defaults (full covariance, clip + penalty) at the
# paper's budget: PD-LIF, 50,000 generations, seeds 0-2, on the behaviour dataset. The
# defaults' runs are those of docs/train_behaviour.sh (runs/behaviour/pd_lif_s*); this adds
# runs/choices_50k/separable_resample_s*. Resumable. Summarised in docs/training.md.
#   NUMBA_NUM_THREADS=1 bash docs/compare_cma_budget.sh
set -u
B=.venv/bin/blimp-snn
for s in 0 1 2; do
  out=runs/choices_50k/separable_resample_s$s R=
  [ -f $out/done ] && continue
  [ -f $out/checkpoint.npz ] && R=--resume
  $B train --net pd --hidden lif --generations 50000 --seed $s --data runs/data/b_pd --out $out \
    --quiet --covariance separable --bounds resample --checkpoint-every 1000 --test-every 250 \
    $R && touch $out/done
done
