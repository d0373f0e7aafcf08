#!/usr/bin/env bash
# The training runs behind params/snn_*.json and docs/training.md (one seed each, seed 0).
# Equal budget for the Table II comparison, then the defaults (PD LIF, I IWTA-LIF) extended;
# --resume continues bit-identically, so an extended run equals a longer run.
# Run from the repository root: bash docs/train_shipped.sh   (resumable: re-run after a stop)
set -u
B=.venv/bin/blimp-snn
for k in pd i; do
  [ -f runs/data/$k/meta.json ] || $B dataset $k --count 100 --seed 0 --out runs/data/$k
done
run() {  # net hidden generations
  local out=runs/ship/$1_$2 R=
  [ -f $out/checkpoint.npz ] && R=--resume
  $B train --net $1 --hidden $2 --generations $3 --seed 0 --data runs/data/$1 --out $out \
    --quiet --checkpoint-every 1000 --test-every 100 $R
}
for h in lif iwta rlif riwta; do run pd $h 10000; done
for h in lif iwta rlif riwta; do run i $h 10000; done
run pd lif 30000
run i iwta 30000

# Extra seeds for the defaults (the paper trained 30 seeds per type and kept the best by
# test loss; here 3 seeds at the equal budget). make_training_report.py ships the best.
for s in 1 2; do
  for nh in "pd lif" "i iwta"; do
    set -- $nh
    out=runs/ship/$1_$2_s$s R=
    [ -f $out/checkpoint.npz ] && R=--resume
    $B train --net $1 --hidden $2 --generations 10000 --seed $s --data runs/data/$1 --out $out \
      --quiet --checkpoint-every 1000 --test-every 100 $R
  done
done
echo SEEDS DONE
