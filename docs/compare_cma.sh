#!/usr/bin/env bash
# Bound handling and covariance choice on PD-LIF: 3000 generations, seeds 0-2 each.
# Results: runs/choices/<variant>_s<seed>/log.csv; summarised in docs/training.md.
# Resumable: an interrupted run continues from its checkpoint (bit-identical on one
# machine); a finished one is marked done and skipped (an interrupted run also writes
# its best-so-far net file, so that file does not mean finished).
set -u
B=.venv/bin/blimp-snn
for s in 0 1 2; do
  for v in "full clip" "separable clip" "separable resample"; do
    set -- $v
    out=runs/choices/$1_$2_s$s R=
    [ -f $out/done ] && continue
    [ -f $out/checkpoint.npz ] && R=--resume
    $B train --net pd --hidden lif --generations 3000 --seed $s --data runs/data/pd --out $out \
      --quiet --covariance $1 --bounds $2 --test-every 100 --checkpoint-every 500 $R \
      && touch $out/done
  done
done
