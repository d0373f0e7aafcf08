#!/usr/bin/env bash
# Bound handling and covariance choice on PD-LIF: 3000 generations, seeds 0-2 each.
# Results: runs/choices/<variant>_s<seed>/log.csv; summarised in docs/training.md.
# Resumable: an interrupted run continues from its checkpoint (bit-identical on one
# machine; Ctrl-C stops the script too); a finished one is marked done and skipped (an
# interrupted run also writes its best-so-far net file, so that file does not mean
# finished). A resume keeps the checkpoint interval its run was started with (a resume
# must share the run's config; runs of this script before 2026-12-17 used 3000).
set -u
B=.venv/bin/blimp-snn
every() {  # the checkpoint interval of the run in $1, else 500
  [ -f "$1/checkpoint.npz" ] || { echo 500; return; }
  .venv/bin/python -c 'import json, sys, numpy as np
print(json.loads(str(np.load(sys.argv[1])["meta"]))["config"]["checkpoint_every"])' \
    "$1/checkpoint.npz"
}
for s in 0 1 2; do
  for v in "full clip" "separable clip" "separable resample"; do
    set -- $v
    out=runs/choices/$1_$2_s$s R=
    [ -f $out/done ] && continue
    [ -f $out/checkpoint.npz ] && R=--resume
    $B train --net pd --hidden lif --generations 3000 --seed $s --data runs/data/pd --out $out \
      --quiet --covariance $1 --bounds $2 --test-every 100 --checkpoint-every "$(every $out)" $R
    rc=$?
    [ $rc -eq 0 ] && touch $out/done
    [ $rc -eq 130 ] && exit 130
  done
done
