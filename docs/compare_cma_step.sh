#!/usr/bin/env bash
# The compiled CMA-ES step against EvoTorch's on PD-LIF (the default net): 5,000 generations,
# seeds 0-4, each in float64 and float32. Resumable (a finished run is skipped, an
# interrupted one resumes). Results: runs/cma_step/<precision>_<step>_s<seed>/log.csv;
# summarised in docs/training.md ("CMA-ES step") by docs/summarise_cma_step.py.
set -u
B=.venv/bin/blimp-snn
[ -d runs/data/pd ] || $B dataset pd --count 100 --seed 0 --out runs/data/pd
for s in 0 1 2 3 4; do
  for p in float64 float32; do
    for c in evotorch compiled; do
      out=runs/cma_step/${p}_${c}_s$s
      # finished: the log reached 5,000 (a run stopped by Ctrl-C also writes its controller)
      [ -f $out/log.csv ] && [ "$(tail -1 $out/log.csv | cut -d, -f1)" = 5000 ] && continue
      resume=""
      [ -f $out/checkpoint.npz ] && resume="--resume"
      $B train --net pd --hidden lif --generations 5000 --seed $s --data runs/data/pd \
        --out $out --quiet --test-every 100 --checkpoint-every 500 --precision $p \
        --cma-step $c $resume
    done
  done
done
