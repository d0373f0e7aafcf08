#!/usr/bin/env bash
# Bound handling and covariance choice on PD-LIF: 3000 generations, seeds 0-2 each.
# Results: runs/choices/<variant>_s<seed>/log.csv; summarised in docs/training.md.
set -u
B=.venv/bin/blimp-snn
for s in 0 1 2; do
  for v in "full clip" "separable clip" "separable resample"; do
    set -- $v
    out=runs/choices/$1_$2_s$s
    [ -f $out/snn_pd_lif.json ] && continue
    $B train --net pd --hidden lif --generations 3000 --seed $s --data runs/data/pd --out $out \
      --quiet --covariance $1 --bounds $2 --test-every 100 --checkpoint-every 3000
  done
done
