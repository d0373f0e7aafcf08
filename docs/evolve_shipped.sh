#!/usr/bin/env bash
# The closed-loop evolution runs of docs/training.md. Resumable: re-run after a stop; then
#   .venv/bin/python docs/make_training_report.py --ship
#   NUMBA_NUM_THREADS=1 bash docs/evolve_shipped.sh    (when other jobs share the cores)
# Run 65 made the shipped snn_full PD net (params/snn_full_pd_lif.json, beside the designed
# integral net params/snn_full_i_rlif.json; runs 47, 44 and 15 made the pairs before it).
# The shipped pd_snn_i integral net is a design, not a run (blimp-snn design --net i
# --e-sat 0.3: params/pd_snn_i_rlif.json); run 23 made the one before it, run 10 the one
# before that. Runs 1 and 6 made earlier snn_full pairs; the others are
# experiments (docs/training.md). Runs 1-11 start from the imitation nets in
# docs/training_runs/evolve_start/ (seed 0 of docs/train_behaviour.sh at 8,673 / 5,371
# generations, the state those runs were in when this work began).
set -eu
B=.venv/bin/blimp-snn
S=docs/training_runs/evolve_start
R() { [ -f "$1/checkpoint.npz" ] && echo --resume || true; }
ev() {  # out seed generations pd_file i_file mode identity_weight [extra...]
  local out=$1 seed=$2 gens=$3 pd=$4 i=$5 mode=$6 w=$7
  shift 7
  local pdarg= last=
  # a finished run is left as it is: runs made from a start file that has moved since (runs
  # 55, 56, 65-69 from params/snn_full_pd_lif.json, which held run 47's net then) would
  # refuse a resume under the new path
  last=$(tail -n 1 "$out/log.csv" 2>/dev/null | cut -d, -f1)
  if [ -n "$last" ] && [ "$last" -ge "$gens" ] 2>/dev/null; then
    echo "$out: finished ($last generations)"
    return 0
  fi
  [ -n "$pd" ] && pdarg="--pd-file $pd"
  $B evolve --mode "$mode" $pdarg --i-file "$i" --imitation-weight 0 --behaviour-weight "$w" \
    --generations "$gens" --seed "$seed" --test-every 20 --checkpoint-every 20 --out "$out" \
    --quiet "$@" $(R "$out")
}
E=runs/evolve
mkdir -p runs/design  # (design writes into an existing folder only)
# Run 1: joint PD + I, closed-loop cost only, 120 s flights with 15-25 s holds.
ev $E/cl_only_s0 0 1424 $S/snn_pd_lif.json $S/snn_i_iwta.json snn_full 0 --flight-s 120 --hold-s 15 25
# Run 6: from run 1's pair, 180 s flights with 15-50 s holds (the defaults): snn_full.
ev $E/full_s0 1 2000 $E/cl_only_s0/snn_pd_lif.json $E/cl_only_s0/snn_i_iwta.json snn_full 0
# Runs 7-9, 11: with the identity cost (training/probes.py). Run 7 was made with its v1
# (commit dc9b545), runs 8-10 with v2 (ef86ec2), run 11 with v3 (3c77b65); on the current
# code every run uses v3.
ev $E/beh_w1_s0 0 2000 $S/snn_pd_lif.json $S/snn_i_iwta.json snn_full 1
ev $E/beh2_w1_s0 1 2500 $E/beh_w1_s0/snn_pd_lif.json $E/beh_w1_s0/snn_i_iwta.json snn_full 1
ev $E/beh3_w1_s0 2 3000 $E/beh2_w1_s0/snn_pd_lif.json $E/beh2_w1_s0/snn_i_iwta.json snn_full 1
ev $E/beh3v3_w1_s0 3 3000 $E/beh2_w1_s0/snn_pd_lif.json $E/beh2_w1_s0/snn_i_iwta.json snn_full 1
# Run 10: the integral net beside the classic PD: pd_snn_i.
ev $E/pdi_beh_w1_s0 0 2000 "" $S/snn_i_iwta.json pd_snn_i 1
# Runs 12 and 13: the 50,000-generation imitation PD net beside run 10's integral net,
# the PD net alone (I frozen) and both jointly, stopped by hand at 2,031 / 1,786 of 3,000
# generations (test cost 0.62 / 0.51 m against the PID's 0.29: no D term to tune).
I10=docs/training_runs/evolve_pdi_beh_w1_s0/snn_i_iwta.json  # run 10's net
ev $E/pdfz_s0 0 2031 params/snn_pd_lif.json $I10 snn_full 1 --freeze i
ev $E/jt50_s1 1 1786 params/snn_pd_lif.json $I10 snn_full 1
# Runs 14 and 15: the designed PD start (training/design.py: a P and a D path; every PD
# net above had no derivative action) beside run 10's integral net. Run 14 evolves the
# PD net alone (I frozen), run 15 both nets jointly: the shipped snn_full pair. Runs 12-15
# were made with identity cost v3 (commit e5da74b); on the current code every run uses
# the current version (training/probes.py VERSION).
D=runs/design/pd_lif_d17.json
[ -f $D ] || $B design --out $D
ev $E/des_fz_s0 0 2000 $D $I10 snn_full 1 --freeze i
ev $E/des_jt_s1 1 2000 $D $I10 snn_full 1
# Runs 16-20: identity cost v5 (the integral net's largest moving-mean fall is charged).
# 16 and 19 continue the snn_full pair (from run 15's, then 16's); 17, 18 and 20 evolve a
# pd_snn_i integral net beside the classic PD, from run 10's net (17: weight 1; 18: 0.3,
# the shipped pd_snn_i) and from run 16's (20).
ev $E/des_jt2_s2 2 1500 $E/des_jt_s1/snn_pd_lif.json $E/des_jt_s1/snn_i_iwta.json snn_full 1
ev $E/pdi_v5_s1 1 1500 "" $I10 pd_snn_i 1
ev $E/pdi_v5w03_s2 2 1500 "" $I10 pd_snn_i 0.3
ev $E/des_jt3_s3 3 1500 $E/des_jt2_s2/snn_pd_lif.json $E/des_jt2_s2/snn_i_iwta.json snn_full 1
ev $E/pdi_from16_s4 4 1500 "" $E/des_jt2_s2/snn_i_iwta.json pd_snn_i 1
# Runs 21 and 22: the snn_full pair with a lighter identity weight (0.3), from run 15's
# and from run 16's pair (v5). Run 23: pd_snn_i from run 10's net, weight 0.3, with
# identity cost v6 (no output at e = 0: run 18's net had learnt a +0.38 V bias).
ev $E/des_w03_s5 5 1500 $E/des_jt_s1/snn_pd_lif.json $E/des_jt_s1/snn_i_iwta.json snn_full 0.3
ev $E/des16_w03_s6 6 1500 $E/des_jt2_s2/snn_pd_lif.json $E/des_jt2_s2/snn_i_iwta.json snn_full 0.3
ev $E/pdi_v6w03_s7 7 1500 "" $I10 pd_snn_i 0.3
# Runs 24 and 25: the snn_full pair from run 15's, weight 0.3, identity cost v6 (runs 21
# and 22's PD nets had learnt a +0.23-0.27 V bias at e = 0), seeds 8 and 9.
ev $E/des_v6_s8 8 1500 $E/des_jt_s1/snn_pd_lif.json $E/des_jt_s1/snn_i_iwta.json snn_full 0.3
ev $E/des_v6_s9 9 1500 $E/des_jt_s1/snn_pd_lif.json $E/des_jt_s1/snn_i_iwta.json snn_full 0.3
# Runs 26 and 27: run 16's integral net (the one that passes every integral check) frozen,
# the PD net evolved beside it (v6, weight 1): from run 16's PD net and from the designed start.
ev $E/fz16_s10 10 2000 $E/des_jt2_s2/snn_pd_lif.json $E/des_jt2_s2/snn_i_iwta.json snn_full 1 --freeze i
ev $E/fz16d_s11 11 2000 $D $E/des_jt2_s2/snn_i_iwta.json snn_full 1 --freeze i
# Runs 28 and 29: from run 16's pair with its integral net's decoder weights x1.15 (the
# smallest hand scale that flew -10 g, docs/training.md), v6, weights 1 and 0.3.
I115=runs/design/i16_dec115.json
[ -f $I115 ] || .venv/bin/python -c "
import sys, numpy as np
from blimp_snn_core.netfile import ControllerFile as C
c = C.load(sys.argv[1]); p = c.spec.unflatten(c.values.copy())
p['dec_w'][...] = np.clip(p['dec_w'] * 1.15, -1, 1)
C(c.net, c.spec, c.spec.flatten(p), c.dt, {'scaled': 1.15}).save(sys.argv[2])" \
  $E/des_jt2_s2/snn_i_iwta.json $I115
ev $E/d115_s12 12 1200 $E/des_jt2_s2/snn_pd_lif.json $I115 snn_full 1
ev $E/d115_s13 13 1200 $E/des_jt2_s2/snn_pd_lif.json $I115 snn_full 0.3
# Runs 37-39: the designed integral start (blimp-snn design --net i: rate encoders count e,
# tau_syn = 1 holds the count, a centred staircase reads it out, two limiter neurons clamp
# it) beside the designed PD start with derivative levels that brake over most of a 1 m
# step. Run 37 evolves the PD net alone (I frozen whole), run 38 the PD net and the
# integral net's readout (its counting blocks frozen: --freeze-blocks integrator), run 39
# the readout beside the classic PD (pd_snn_i). Earlier variants of the integral design,
# not replayed (docs/training.md): runs 30-33 without the limiters (wound up; stopped at
# 320-900 generations), runs 34-36 with the limiters but uncentred thresholds (a 0.18 V
# first step; the -10 g blimp fell back onto the floor after take-off).
DL=runs/design/i_rlif.json
DA=runs/design/pd_lif_dA.json
[ -f $DL ] || $B design --net i --out $DL
[ -f $DA ] || $B design --d-levels 0.05,0.15,0.3,0.5,0.75 --out $DA
ev $E/dsc_fz_s37 37 2000 $DA $DL snn_full 1 --freeze i
ev $E/dsc_fb_s38 38 2000 $DA $DL snn_full 1 --freeze-blocks integrator
ev $E/pdc_fb_s39 39 2000 "" $DL pd_snn_i 1 --freeze-blocks integrator
# Runs 40-42: runs 37-39 again with half of the flights starting on the floor (--takeoff
# 0.5): no run before flew a take-off, which validation and a real flight start with
# (run 38's readout learnt one that drops the blimp back onto the floor for 3 s).
ev $E/dto_fz_s40 40 2000 $DA $DL snn_full 1 --freeze i --takeoff 0.5
ev $E/dto_fb_s41 41 2000 $DA $DL snn_full 1 --freeze-blocks integrator --takeoff 0.5
ev $E/pdto_fb_s42 42 2000 "" $DL pd_snn_i 1 --freeze-blocks integrator --takeoff 0.5
# Runs 43 and 44: the designed PD start with 8 P and 6 D levels (braking to 0.95 m: the
# designed pairs above left the PD range on the held-down release) beside the designed
# integral net (frozen), take-off flights. Run 44 is the shipped snn_full pair
# (params/snn_full_*.json); run 43 (seed 43) passes 18 of 20.
D6=runs/design/pd_lif_d6.json
[ -f $D6 ] || $B design --p-levels 0.025,0.075,0.125,0.2,0.3,0.45,0.65,0.9 \
  --d-levels 0.05,0.15,0.3,0.5,0.7,0.95 --out $D6
ev $E/d6_fz_s43 43 1500 $D6 $DL snn_full 1 --freeze i --takeoff 0.5
ev $E/d6_fz_s44 44 1500 $D6 $DL snn_full 1 --freeze i --takeoff 0.5
# Run 45: the recipe of runs 43 and 44 with seed 45 (how much the seed matters).
ev $E/d6_fz_s45 45 1500 $D6 $DL snn_full 1 --freeze i --takeoff 0.5
# Runs 46-48: the level-coded integral net (blimp-snn design --net i --e-sat 0.3: it
# integrates Ki x clip(e, +-0.3 m), conditional integration; training/design.py), in its
# first level placement (--uncentred: counts 1-2 cm errors 1.5x), frozen
# beside the designed PD start (runs 46, 47: seeds 46 and 47 of run 44's recipe), and its
# readout evolved beside the classic PD (run 48, pd_snn_i).
DC=runs/design/i_rlif_clip03.json
[ -f $DC ] || $B design --net i --e-sat 0.3 --uncentred --out $DC  # the first placement
ev $E/d6c_fz_s46 46 1500 $D6 $DC snn_full 1 --freeze i --takeoff 0.5
ev $E/d6c_fz_s47 47 1500 $D6 $DC snn_full 1 --freeze i --takeoff 0.5
ev $E/pdc_clip_fb_s48 48 1500 "" $DC pd_snn_i 1 --freeze-blocks integrator --takeoff 0.5
# Runs 49 and 50: run 44's PD net beside the level-coded integral net (frozen), 500
# generations, seeds 49 and 50 (the pair of the two, unevolved, is in the report too).
P44=docs/training_runs/evolve_d6_fz_s44/snn_pd_lif.json
ev $E/c44_fz_s49 49 500 $P44 $DC snn_full 1 --freeze i --takeoff 0.5
ev $E/c44_fz_s50 50 500 $P44 $DC snn_full 1 --freeze i --takeoff 0.5
# Runs 51 and 52: run 47's recipe beside the centred level code (the shipped pd_snn_i's
# net), seeds 51 and 52; the batched kernel's contact count now as metrics.contact's.
DL2=runs/design/i_levels.json
[ -f $DL2 ] || $B design --net i --e-sat 0.3 --out $DL2
ev $E/d6l_fz_s51 51 1500 $D6 $DL2 snn_full 1 --freeze i --takeoff 0.5
ev $E/d6l_fz_s52 52 1500 $D6 $DL2 snn_full 1 --freeze i --takeoff 0.5
# Runs 53 and 54: run 51 with 16 randomised flights a generation instead of 8 (does a
# less noisy fitness make the recipe seed-robust?), seeds 53 and 54.
ev $E/d6l16_fz_s53 53 1500 $D6 $DL2 snn_full 1 --freeze i --takeoff 0.5 --blimps 16
ev $E/d6l16_fz_s54 54 1500 $D6 $DL2 snn_full 1 --freeze i --takeoff 0.5 --blimps 16
# Runs 55 and 56: run 47's pair (the shipped snn_full) evolved on, a quarter of the
# flights held on the floor 40-120 s and let go (--held): a review found it climbing to
# the ceiling on release after 45 s or more held (its PD net holds at most -2.4 V below
# -1 m, the integral's clamp +3.3 V; validate's held-down 100 s case since). Evolving the
# PD net there bent it lopsided (run 56: 16 of 21).
# (Runs 55-60 were started from the shipped files in params/, run 47's pair, by those
# paths: a resume checks them.)
# Since run 65 ships, params/snn_full_pd_lif.json holds run 65's PD net; run 47's (the same
# bytes those runs started from) is kept in docs/training_runs/evolve_d6c_fz_s47/. A fresh
# replay from it computes the same runs; a finished run is skipped (ev), and an unfinished
# one made under the old path would be refused (a run's identity holds its start's path).
P47=docs/training_runs/evolve_d6c_fz_s47/snn_pd_lif.json
I47=params/snn_full_i_rlif.json
ev $E/held47_s55 55 1000 $P47 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25
ev $E/held47_s56 56 1000 $P47 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25
# Runs 57 and 58: run 47's recipe from a start whose last P level (1.1 m) stands for
# errors up to 1.5 m (--p-top: Kp x 1.5 = 4.5 V held beyond it, above the clamp), with
# held flights, seeds 57 and 58.
D6T=runs/design/pd_lif_d6t.json
[ -f $D6T ] || $B design --p-levels 0.025,0.075,0.125,0.2,0.3,0.45,0.75,1.1 \
  --d-levels 0.05,0.15,0.3,0.5,0.7,0.95 --p-top 1.5 --out $D6T
ev $E/d6t_held_s57 57 1500 $D6T $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25
ev $E/d6t_held_s58 58 1500 $D6T $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25
# Run 59: run 57's recipe with seed 59; run 60: run 58's PD net evolved on, 600
# generations with 16 flights a generation (the take-off hop of run 58's 1 in 5 seeds).
ev $E/d6t_held_s59 59 1500 $D6T $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25
ev $E/d58_b16_s60 60 600 $E/d6t_held_s58/snn_pd_lif.json $I47 snn_full 1 --freeze i \
  --takeoff 0.5 --held 0.25 --blimps 16
# Runs 61 and 62: run 58's recipe (the --p-top 1.5 start, held flights) with the PD held
# map's odd-symmetry hinge (--pd-odd 1, training/probes.pd_odd_cost): runs 57-59 bent the
# map lopsided the other way (run 58: -4.65 V at -1 m, +1.59 V at +1 m), and heavy blimps
# sat back on the floor after take-off. Seeds 61 and 62.
ev $E/d6t_odd_s61 61 1500 $D6T $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 --pd-odd 1
ev $E/d6t_odd_s62 62 1500 $D6T $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 --pd-odd 1
# Runs 63 and 64: runs 61-62's recipe with heavier blimps drawn (--buoyancy-g -15 5: runs
# 61-62 sat back on the floor after take-off on the -10 g case, the default range's edge,
# in 5 of 5 seeds); run 65: run 47's pair evolved on with held flights, the odd hinge and
# the wider range (run 56's recipe, which bent run 47's PD net lopsided, plus both).
ev $E/d6t_oddw_s63 63 1500 $D6T $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5
ev $E/d6t_oddw_s64 64 1500 $D6T $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5
ev $E/held47_oddw_s65 65 1000 $P47 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5
# Runs 66 and 67: run 65's recipe with seeds 66 and 67 (how much the seed matters); runs 68
# and 69: the same with setpoint steps of up to 1.4 m (--step-m 0.3 1.4: run 65 touched the
# floor on probe_beyond.py's 1.4 m down-steps with a light blimp or a slow servo).
ev $E/held47_oddw_s66 66 1000 $P47 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5
ev $E/held47_oddw_s67 67 1000 $P47 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5
ev $E/held47_oddws_s68 68 1000 $P47 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5 --step-m 0.3 1.4
ev $E/held47_oddws_s69 69 1000 $P47 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5 --step-m 0.3 1.4
# Runs 70 and 71: run 65's PD net (shipped) evolved on, 600 generations, with up to 3
# extra samples of lidar delay (--extra-delay 0 3: every snn_full pair holds a limit cycle
# with 3-4 ticks of loop latency, docs/probe_edges.py); run 72: run 65's recipe from run
# 47's net with the same delays.
S65=docs/training_runs/evolve_held47_oddw_s65/snn_pd_lif.json
ev $E/d65_delay_s70 70 600 $S65 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5 --extra-delay 0 3
ev $E/d65_delay_s71 71 600 $S65 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5 --extra-delay 0 3
ev $E/held47_oddwd_s72 72 1000 $P47 $I47 snn_full 1 --freeze i --takeoff 0.5 --held 0.25 \
  --pd-odd 1 --buoyancy-g -15 5 --extra-delay 0 3
# Runs 73 and 74: run 71's PD net (latency fixed, heavy take-offs sink back) evolved on with
# three quarters of the flights taking off and blimps down to -20 g, the delays kept.
S71=docs/training_runs/evolve_d65_delay_s71/snn_pd_lif.json
ev $E/d71_tk_s73 73 600 $S71 $I47 snn_full 1 --freeze i --takeoff 0.75 --held 0.25 \
  --pd-odd 1 --buoyancy-g -20 5 --extra-delay 0 3
ev $E/d71_tk_s74 74 600 $S71 $I47 snn_full 1 --freeze i --takeoff 0.75 --held 0.25 \
  --pd-odd 1 --buoyancy-g -20 5 --extra-delay 0 3
