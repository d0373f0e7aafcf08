#!/usr/bin/env bash
# The imitation runs behind the shipped nets (docs/training.md): the paper's budget
# (50,000 generations, 50 individuals) on the `behaviour` datasets, 3 seeds each of the
# paper's pair (PD LIF, integral IWTA-LIF). Two chains, one per core; resumable: re-run it
# after a stop and every run continues bit-identically from its checkpoint.
#   bash docs/train_behaviour.sh [GENERATIONS]
set -u
G=${1:-50000}
B=.venv/bin/blimp-snn
for k in pd i; do
  [ -f runs/data/b_$k/meta.json ] || $B dataset $k --count 100 --seed 0 --out runs/data/b_$k
done
run() {  # net hidden seed
  local out=runs/behaviour/$1_$2_s$3 R=
  [ -f $out/checkpoint.npz ] && R=--resume
  [ -f $out/done ] && return 0
  $B train --net $1 --hidden $2 --generations $G --seed $3 --data runs/data/b_$1 --out $out \
    --quiet --checkpoint-every 1000 --test-every 250 $R && touch $out/done
}
( for s in 0 1 2; do run pd lif $s; done; echo PD DONE ) &
( for s in 0 1 2; do run i iwta $s; done; echo I DONE ) &
wait
