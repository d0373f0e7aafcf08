#!/usr/bin/env bash
# The closed-loop evolution behind params/snn_full_*.json (docs/training.md, runs 1 and 6),
# from the imitation nets of docs/train_behaviour.sh. Resumable: re-run after a stop.
#   bash docs/evolve_shipped.sh && .venv/bin/python docs/make_training_report.py --ship
set -eu
B=.venv/bin/blimp-snn
R() { [ -f "$1/checkpoint.npz" ] && echo --resume || true; }
# Run 1: joint PD + I, closed-loop cost only, 120 s flights with 15-25 s holds.
$B evolve --mode snn_full --pd-file runs/behaviour/pd_lif_s0/snn_pd_lif.json \
  --i-file runs/behaviour/i_iwta_s0/snn_i_iwta.json --imitation-weight 0 \
  --flight-s 120 --hold-s 15 25 --generations 1424 --seed 0 --test-every 20 \
  --checkpoint-every 20 --out runs/evolve/cl_only_s0 --quiet $(R runs/evolve/cl_only_s0)
# Run 6: from run 1's pair, 180 s flights with 15-50 s holds (the defaults).
$B evolve --mode snn_full --pd-file runs/evolve/cl_only_s0/snn_pd_lif.json \
  --i-file runs/evolve/cl_only_s0/snn_i_iwta.json --imitation-weight 0 \
  --generations 2000 --seed 1 --test-every 20 --checkpoint-every 20 \
  --out runs/evolve/full_s0 --quiet $(R runs/evolve/full_s0)
