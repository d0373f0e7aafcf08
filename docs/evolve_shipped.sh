#!/usr/bin/env bash
# The closed-loop evolution behind the shipped params/snn_full_*.json (runs 7 -> 8 -> 9) and
# params/pd_snn_i_iwta.json (run 10), docs/training.md. They start from the imitation nets in
# docs/training_runs/evolve_start/ (seed 0 of docs/train_behaviour.sh at 8,673 / 5,371
# generations, the state those runs were in when this chain began). Resumable: re-run after
# a stop. Then: .venv/bin/python docs/make_training_report.py --ship
#   NUMBA_NUM_THREADS=1 bash docs/evolve_shipped.sh    (when other jobs share the cores)
set -eu
B=.venv/bin/blimp-snn
S=docs/training_runs/evolve_start
R() { [ -f "$1/checkpoint.npz" ] && echo --resume || true; }
ev() {  # out seed generations pd_file i_file [mode]
  local mode=${6:-snn_full} pd=
  [ "$mode" = snn_full ] && pd="--pd-file $4"
  $B evolve --mode "$mode" $pd --i-file "$5" --imitation-weight 0 --behaviour-weight 1 \
    --generations "$3" --seed "$2" --test-every 20 --checkpoint-every 20 --out "$1" --quiet $(R "$1")
}
# Run 7 was made with identity cost v1 (commit dc9b545, no slope term); this script, on
# the current code, runs it with v2.
ev runs/evolve/beh_w1_s0 0 2000 $S/snn_pd_lif.json $S/snn_i_iwta.json      # run 7
ev runs/evolve/beh2_w1_s0 1 2500 runs/evolve/beh_w1_s0/snn_pd_lif.json \
  runs/evolve/beh_w1_s0/snn_i_iwta.json                                     # run 8
ev runs/evolve/beh3_w1_s0 2 3000 runs/evolve/beh2_w1_s0/snn_pd_lif.json \
  runs/evolve/beh2_w1_s0/snn_i_iwta.json                                    # run 9: snn_full
ev runs/evolve/pdi_beh_w1_s0 0 2000 "" $S/snn_i_iwta.json pd_snn_i          # run 10: pd_snn_i
# Runs 1-6 (the earlier experiments): see git history of this file (commit c8ca55b).
