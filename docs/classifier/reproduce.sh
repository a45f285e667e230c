#!/usr/bin/env bash
# Every figure of docs/classifier/README.md, from scratch (about six hours on 2 cores).
# Run from an empty working folder: bash /path/to/docs/classifier/reproduce.sh
set -euo pipefail
DOCS="$(cd "$(dirname "$0")" && pwd)"

# 1. Data: two independently written simulated-operator families, training sets at four
#    input rates with timestamp jitter and dropped samples, and held-out test sets.
for r in 50 100 150 250; do
  qp-bimanual generate-data --family a --operators 30 --minutes 3 --seed $((100 + r)) \
    --rate $r --jitter 0.1 --drop 0.03 --noise-scale 0 3 --out A_train_$r
  qp-bimanual generate-data --family b --operators 30 --minutes 3 --seed $((200 + r)) \
    --rate $r --jitter 0.1 --drop 0.03 --out B_train_$r
done
qp-bimanual generate-data --family a --operators 20 --minutes 3 --seed 2 --rate 100 \
  --jitter 0.1 --drop 0.03 --noise-scale 0 3 --out A_test
qp-bimanual generate-data --family b --operators 20 --minutes 3 --seed 3 --rate 100 \
  --jitter 0.1 --drop 0.03 --out B_test
# family C: held out from every model but the shipped one
for r in 50 100 150 250; do
  qp-bimanual generate-data --family c --operators 30 --minutes 3 \
    --seed $((300 + r)) --rate $r --jitter 0.1 --drop 0.03 --out C_train_$r
done
qp-bimanual generate-data --family c --operators 20 --minutes 3 --seed 4 --rate 100 \
  --jitter 0.1 --drop 0.03 --out C_test

# 2. Scenario recordings for seeds no model saw (breakfast seed 101 does not fit the
#    operator's workspace and stops with a clear error).
mkdir -p scen
for s in 100 101 102; do
  for n in trash_bin open_bottle plates cups breakfast; do
    qp-bimanual run $n --headless --seed $s --log scen/${n}_$s.csv > /dev/null || true
  done
done

# 3. Models. First round (the reference cross-family models, trained before the
#    sympathetic-movement augmentation existed, hence --sympathetic 0): family A only,
#    family B only, both. Second round: all three families (the shipped model).
A="A_train_50 A_train_100 A_train_150 A_train_250"
B="B_train_50 B_train_100 B_train_150 B_train_250"
C="C_train_50 C_train_100 C_train_150 C_train_250"
qp-bimanual train --data $A --out model_A.npz --loss ce --epochs 30 --augment 1 --sympathetic 0
qp-bimanual train --data $B --out model_B.npz --loss ce --epochs 30 --augment 1 --sympathetic 0
qp-bimanual train --data $A $B --out model_AB.npz --loss ce --epochs 25 --augment 1 --sympathetic 0
qp-bimanual train --data $A $B $C --out model_ABC.npz --loss ce --epochs 15 --augment 1

# 4. Evaluations (JSON beside this script).
qp-bimanual evaluate-classifier --model model_A.npz B_test --sweep --json "$DOCS/cross_A_to_B.json" \
  --plots "$DOCS/plots_A_to_B"
qp-bimanual evaluate-classifier --model model_B.npz A_test --sweep --json "$DOCS/cross_B_to_A.json" \
  --plots "$DOCS/plots_B_to_A"
qp-bimanual evaluate-classifier --model model_AB.npz A_test --sweep --json "$DOCS/AB_on_A.json"
qp-bimanual evaluate-classifier --model model_AB.npz B_test --sweep --json "$DOCS/AB_on_B.json" \
  --plots "$DOCS/plots_AB_on_B"
qp-bimanual evaluate-classifier --model model_AB.npz C_test --json "$DOCS/AB_on_C.json"
qp-bimanual evaluate-classifier --model model_AB.npz scen --by-file --json "$DOCS/AB_on_scenarios.json"
for f in A B; do
  qp-bimanual evaluate-classifier --model model_ABC.npz ${f}_test --sweep --json "$DOCS/ABC_on_$f.json"
done
qp-bimanual evaluate-classifier --model model_ABC.npz C_test --sweep --json "$DOCS/ABC_on_C.json" \
  --plots "$DOCS/plots_ABC_on_C"
qp-bimanual evaluate-classifier --model model_ABC.npz scen --by-file --json "$DOCS/ABC_on_scenarios.json"

# 5. The previous model (paper features, trained on the narrow family A), for comparison.
git -C "$DOCS" show ed638f8:qp_bimanual/classifier/models/action_lstm.npz > old_model.npz
qp-bimanual evaluate-classifier --model old_model.npz A_test --sweep --json "$DOCS/old_model_on_A.json"
qp-bimanual evaluate-classifier --model old_model.npz B_test
for n in trash_bin open_bottle plates cups breakfast; do
  qp-bimanual evaluate-classifier --model old_model.npz scen/${n}_*.csv
  qp-bimanual evaluate-classifier --model model_AB.npz scen/${n}_*.csv
  qp-bimanual evaluate-classifier --model model_ABC.npz scen/${n}_*.csv
done

# 6. Third round: the closed-loop scenario operator (issue 14) as a fourth source.
#    Training recordings of seeds 1000-1019 (every other one with mirror coupling 0.1-0.3),
#    one folder per scenario; test recordings of seeds 100-102, plain and (bottle,
#    breakfast) with mirror coupling 0.2. No seed is in both.
for n in trash_bin open_bottle plates cups breakfast; do
  mkdir -p S_$n
  for s in $(seq 1000 1019); do
    k=$(python -c "print([0, 0.1, 0, 0.2, 0, 0.3][$s % 6])")
    qp-bimanual run $n --headless --seed $s --condition unassisted --mirror-coupling $k \
      --log S_$n/${n}_$s.csv > /dev/null
  done
done
mkdir -p scen_cl
for s in 100 101 102; do
  for n in trash_bin open_bottle plates cups breakfast; do
    qp-bimanual run $n --headless --seed $s --condition unassisted --log scen_cl/${n}_$s.csv > /dev/null
  done
  for n in open_bottle breakfast; do
    qp-bimanual run $n --headless --seed $s --condition unassisted --mirror-coupling 0.2 \
      --log scen_cl/${n}_${s}_mirror.csv > /dev/null
  done
done
# The second round's model fine-tuned on the three families plus the scenario folders,
# weighted (unweighted they would be 3-7 % of the recorded minutes). model_noBF leaves
# the breakfast out (its test is a task the model never saw); model_ABCS is the shipped
# one.
git -C "$DOCS" show 8d1a8b2:qp_bimanual/classifier/models/action_lstm.npz > model_ABC.npz
FT="--init model_ABC.npz --loss ce --epochs 5 --learning-rate 1e-3 --augment 1"
W4="--weight S_trash_bin=10 --weight S_open_bottle=10 --weight S_plates=10 --weight S_cups=10"
qp-bimanual train --data $A $B $C S_trash_bin S_open_bottle S_plates S_cups $W4 $FT \
  --out model_noBF.npz
qp-bimanual train --data $A $B $C S_trash_bin S_open_bottle S_plates S_cups S_breakfast $W4 \
  --weight S_breakfast=5 $FT --out model_ABCS.npz
for m in ABC noBF ABCS; do  # (model_ABC on the families: ABC_on_*.json, above)
  qp-bimanual evaluate-classifier --model model_$m.npz scen_cl --by-file \
    --json "$DOCS/round3_${m}_on_scenarios.json"
  for n in trash_bin open_bottle plates cups breakfast; do
    qp-bimanual evaluate-classifier --model model_$m.npz scen_cl/${n}_*.csv
  done
done
for m in noBF ABCS; do
  for f in A B C; do
    qp-bimanual evaluate-classifier --model model_$m.npz ${f}_test --json "$DOCS/round3_${m}_on_$f.json"
  done
done
qp-bimanual evaluate-classifier --model model_ABCS.npz C_test --sweep --plots "$DOCS/plots_ABCS_on_C" \
  --json "$DOCS/round3_ABCS_on_C_sweep.json"
qp-bimanual evaluate-classifier --model model_ABCS.npz scen_cl --sweep \
  --json "$DOCS/round3_ABCS_on_scenarios_sweep.json"
# In the loop: every study of docs/study again with the shipped model, and the breakfast
# with mirror coupling with the breakfast held out of training.
qp-bimanual study breakfast --seeds 10 --mirror-coupling 0.2 --classifier lstm \
  --model model_noBF.npz --json "$DOCS/round3_noBF_breakfast_mirror0.2.json" \
  > "$DOCS/round3_noBF_breakfast_mirror0.2.md"

# 7. Fourth round: the operator clock (not the shipped model). The sweep files of step 6
#    are now measured on each recording's own time axis (the stretched axis is each
#    row's "wall_time"). The shipped model moved onto the operator clock (tempo_reference
#    0.28/s, the default) and fine-tuned like model_ABCS. (The r0 = 0.55/s variant of the
#    notes was made the same way from a copy of model_ABCS.npz whose features block had
#    "clock": "operator", "tempo_reference": 0.55.)
R4="$DOCS/round4"
mkdir -p "$R4"
qp-bimanual train --data $A $B $C S_trash_bin S_open_bottle S_plates S_cups S_breakfast $W4 \
  --weight S_breakfast=5 --init model_ABCS.npz --clock operator --loss ce --epochs 5 \
  --learning-rate 1e-3 --augment 1 --out model_ABCS_op.npz
for f in B C; do
  qp-bimanual evaluate-classifier --model model_ABCS.npz ${f}_test --sweep --json "$R4/shipped_on_${f}_sweep.json"
  qp-bimanual evaluate-classifier --model model_ABCS_op.npz ${f}_test --sweep \
    --json "$R4/operator_clock_on_${f}_sweep.json"
done
qp-bimanual evaluate-classifier --model model_ABCS.npz scen_cl --sweep --json "$R4/shipped_on_scenarios_sweep.json"
for f in A B C; do
  qp-bimanual evaluate-classifier --model model_ABCS_op.npz ${f}_test --json "$R4/operator_clock_on_$f.json"
done
qp-bimanual evaluate-classifier --model model_ABCS_op.npz scen_cl --by-file --sweep \
  --json "$R4/operator_clock_on_scenarios.json"
for n in trash_bin open_bottle plates cups breakfast; do
  qp-bimanual evaluate-classifier --model model_ABCS_op.npz scen_cl/${n}_*.csv --json "$R4/operator_clock_on_$n.json"
done
for ho in "" --hold-onset; do
  qp-bimanual study breakfast --seeds 10 --mirror-coupling 0.2 --classifier lstm $ho \
    --model model_ABCS_op.npz --json "$R4/operator_clock_breakfast_mirror0.2${ho:+_hold_onset}.json" \
    > "$R4/operator_clock_breakfast_mirror0.2${ho:+_hold_onset}.md"
done
# the populations' ablation (the folders made by docs/study/populations/reproduce.sh)
bash "$DOCS/../study/populations/reproduce.sh" populations
( cd populations && qp-bimanual ablate A_tremor B C CL --model ../model_ABCS_op.npz \
    --json "$R4/operator_clock_ablation_populations.json" > "$R4/operator_clock_ablation_populations.md" || true )
# the same model with its vote window doubled (the model file's "window": 30 -> 60 ticks)
python -c "import dataclasses as d; from qp_bimanual.classifier import load_checkpoint as l
c = l('model_ABCS_op.npz'); d.replace(c, window=2 * c.window).save('model_ABCS_op_w60.npz')"
for f in A B C; do
  qp-bimanual evaluate-classifier --model model_ABCS_op_w60.npz ${f}_test \
    --json "$R4/operator_clock_window60_on_$f.json"
done
qp-bimanual evaluate-classifier --model model_ABCS_op_w60.npz scen_cl --sweep \
  --json "$R4/operator_clock_window60_on_scenarios_sweep.json"
( cd populations && qp-bimanual ablate A_tremor B C CL --model ../model_ABCS_op_w60.npz \
    --json "$R4/operator_clock_window60_ablation_populations.json" \
    > "$R4/operator_clock_window60_ablation_populations.md" || true )
# the classify stage, shipped and operator-clock model (bench takes the shipped file):
# qp-bimanual bench --ticks 2000 --robots qpb-torso, once with each model in place of
# qp_bimanual/classifier/models/action_lstm.npz (round4/bench_*.json)
# 8. The operator-clock model with a wall-time floor on its vote (0.15 s and 0.3 s, the
#    wall clock's 30 ticks): the model file's "vote_floor_s" set, nothing retrained.
for floor in 0.15 0.3; do
  python -c "import dataclasses as d; from qp_bimanual.classifier import load_checkpoint as l
c = l('model_ABCS_op.npz'); d.replace(c, vote_floor_s=$floor).save('model_ABCS_op_floor$floor.npz')"
  for f in A B C; do
    qp-bimanual evaluate-classifier --model model_ABCS_op_floor$floor.npz ${f}_test \
      --json "$R4/operator_clock_floor${floor}_on_$f.json"
  done
  qp-bimanual evaluate-classifier --model model_ABCS_op_floor$floor.npz scen_cl --by-file \
    --json "$R4/operator_clock_floor${floor}_on_scenarios.json"
  qp-bimanual evaluate-classifier --model model_ABCS_op_floor$floor.npz B_test --sweep \
    --json "$R4/operator_clock_floor${floor}_on_B_sweep.json"
done
qp-bimanual evaluate-classifier --model model_ABCS_op_floor0.3.npz C_test --sweep \
  --json "$R4/operator_clock_floor0.3_on_C_sweep.json"
qp-bimanual evaluate-classifier --model model_ABCS_op_floor0.3.npz scen_cl --sweep \
  --json "$R4/operator_clock_floor0.3_on_scenarios_sweep.json"
# the decision-rule diagnostic (vote + debounce) on the shipped model
python "$R4/decision_rules.py" A_test B_test C_test scen_cl > "$R4/decision_rules.txt"
# training on the vote: model_ABCS's recipe (step 6) with --loss vote, and its file's
# vote window set to 40 ticks (the shipped model's onset latency)
qp-bimanual train --data $A $B $C S_trash_bin S_open_bottle S_plates S_cups S_breakfast $W4 \
  --weight S_breakfast=5 --init model_ABC.npz --loss vote --epochs 5 \
  --learning-rate 1e-3 --augment 1 --out model_ABCS_vote.npz
python -c "import dataclasses as d; from qp_bimanual.classifier import load_checkpoint as l
c = l('model_ABCS_vote.npz'); d.replace(c, window=40).save('model_ABCS_vote_w40.npz')"
for f in A B C; do
  qp-bimanual evaluate-classifier --model model_ABCS_vote.npz ${f}_test --json "$R4/vote_loss_on_$f.json"
done
qp-bimanual evaluate-classifier --model model_ABCS_vote.npz scen_cl --by-file \
  --json "$R4/vote_loss_on_scenarios.json"
for f in A B; do
  qp-bimanual evaluate-classifier --model model_ABCS_vote_w40.npz ${f}_test \
    --json "$R4/vote_loss_window40_on_$f.json"
done
# what the false switches are (the shipped model)
python "$R4/false_switches.py" A_test B_test C_test scen_cl > "$R4/false_switches.txt"
# the model step before and after the seventh round, side by side (a checkout of 687ba3f)
git -C "$DOCS" worktree add /tmp/old 687ba3f
for i in 1 2 3; do python "$R4/step_side_by_side.py" /tmp/old; done > "$R4/step_side_by_side.txt"
# and the classify stage in the tick benchmark, before / after, alternating (twice each)
for i in 1 2; do
  ( cd /tmp/old && PYTHONPATH=/tmp/old python -m qp_bimanual bench --ticks 2000 --robots qpb-torso \
      --json "$R4/bench_step_before_$i.json" )
  qp-bimanual bench --ticks 2000 --robots qpb-torso --json "$R4/bench_step_after_$i.json"
done
# 9. Eighth round: the same two-stage recipe (step 3's model_ABC, then step 6's
#    fine-tuning) with 64 hidden units instead of 30: packaged as
#    qp_bimanual/classifier/models/action_lstm_h64.npz (`--model action_lstm_h64`).
#    About 35 min of training on 2 cores. Both models evaluated on the same files.
W="$DOCS/wider_lstm"
mkdir -p "$W"
qp-bimanual train --data $A $B $C --out model_ABC_h64.npz --loss ce --epochs 15 --augment 1 --hidden 64
qp-bimanual train --data $A $B $C S_trash_bin S_open_bottle S_plates S_cups S_breakfast $W4 \
  --weight S_breakfast=5 --init model_ABC_h64.npz --loss ce --epochs 5 --learning-rate 1e-3 \
  --augment 1 --out model_ABCS_h64.npz
for m in ABCS:shipped ABCS_h64:h64; do
  file=model_${m%%:*}.npz; name=${m##*:}
  for f in A B C; do
    qp-bimanual evaluate-classifier --model $file ${f}_test --json "$W/${name}_on_$f.json"
  done
  qp-bimanual evaluate-classifier --model $file scen_cl --by-file --json "$W/${name}_on_scenarios.json"
  for n in trash_bin open_bottle plates cups breakfast; do
    qp-bimanual evaluate-classifier --model $file scen_cl/${n}_*.csv --json "$W/${name}_on_$n.json"
  done
  qp-bimanual evaluate-classifier --model $file scen_cl --sweep --json "$W/${name}_on_scenarios_sweep.json"
  qp-bimanual study breakfast --seeds 10 --mirror-coupling 0.2 --classifier lstm --model $file \
    --json "$W/${name}_breakfast_mirror0.2.json" > "$W/${name}_breakfast_mirror0.2.md"
  ( cd populations && qp-bimanual ablate A_tremor B C CL --model ../$file \
      --json "$W/${name}_ablation_populations.json" > "$W/${name}_ablation_populations.md" || true )
done
for f in B C; do
  qp-bimanual evaluate-classifier --model model_ABCS_h64.npz ${f}_test --sweep --json "$W/h64_on_${f}_sweep.json"
done
qp-bimanual study breakfast --seeds 10 --mirror-coupling 0.2 --classifier oracle \
  --json "$W/oracle_breakfast_mirror0.2.json" > "$W/oracle_breakfast_mirror0.2.md"
qp-bimanual study breakfast --seeds 10 --mirror-coupling 0.2 --classifier lstm --hold-onset \
  --model model_ABCS_h64.npz --json "$W/h64_breakfast_mirror0.2_hold_onset.json" \
  > "$W/h64_breakfast_mirror0.2_hold_onset.md"
python "$R4/false_switches.py" A_test B_test C_test scen_cl --model model_ABCS_h64.npz > "$W/h64_false_switches.txt"
# the cost, both models side by side in one process, and the tick benchmark alternating
python "$DOCS/../../benchmarks/bench_classifier.py" --model model_ABCS.npz model_ABCS_h64.npz \
  > "$W/bench_classifier.txt"
for i in 1 2; do
  for m in action_lstm action_lstm_h64; do
    qp-bimanual bench --ticks 2000 --robots qpb-torso --model $m --json "$W/bench_${m}_$i.json"
  done
done
# Study 2 and Study 1 with the 64-unit model (LSTM and oracle), and Study 1 with the
# shipped one again (LSTM), all with today's code
mkdir -p "$W/study"
for task in trash_bin open_bottle plates cups breakfast; do
  qp-bimanual study $task --seeds 20 --jobs 2 --model model_ABCS_h64.npz \
    --json "$W/study/h64_$task.json" > "$W/study/h64_$task.md"
done
qp-bimanual study breakfast --seeds 20 --jobs 2 --classifier lstm \
  --json "$W/study/shipped_breakfast.json" > "$W/study/shipped_breakfast.md"
# 10. Ninth round: step 9's model_ABCS_h64 moved onto the operator clock and fine-tuned
#     like step 7's model_ABCS_op (not shipped); then its file's vote floor set to 0.3 s,
#     and hysteresis on its vote.
H="$DOCS/h64_operator_clock"
mkdir -p "$H"
qp-bimanual train --data $A $B $C S_trash_bin S_open_bottle S_plates S_cups S_breakfast $W4 \
  --weight S_breakfast=5 --init model_ABCS_h64.npz --clock operator --loss ce --epochs 5 \
  --learning-rate 1e-3 --augment 1 --out model_ABCS_h64_op.npz
python -c "import dataclasses as d; from qp_bimanual.classifier import load_checkpoint as l
c = l('model_ABCS_h64_op.npz'); d.replace(c, vote_floor_s=0.3).save('model_ABCS_h64_op_floor0.3.npz')"
for m in h64_op h64_op_floor0.3; do
  for f in A B C; do
    qp-bimanual evaluate-classifier --model model_ABCS_$m.npz ${f}_test --json "$H/${m}_on_$f.json"
  done
  qp-bimanual evaluate-classifier --model model_ABCS_$m.npz scen_cl --by-file --sweep \
    --json "$H/${m}_on_scenarios.json"
  for f in B C; do
    qp-bimanual evaluate-classifier --model model_ABCS_$m.npz ${f}_test --sweep \
      --json "$H/${m}_on_${f}_sweep.json"
  done
done
for sm in 0.15 0.3; do
  for f in A B; do
    qp-bimanual evaluate-classifier --model model_ABCS_h64_op.npz ${f}_test --switch-margin $sm \
      --json "$H/h64_op_sm${sm}_on_$f.json"
  done
done
qp-bimanual study breakfast --seeds 10 --mirror-coupling 0.2 --classifier lstm \
  --model model_ABCS_h64_op.npz --json "$H/h64_op_breakfast_mirror0.2.json" \
  > "$H/h64_op_breakfast_mirror0.2.md"
# the same two stages as step 9 on the operator clock from random weights
qp-bimanual train --data $A $B $C --out model_ABC_h64_opscratch.npz --loss ce --epochs 15 \
  --augment 1 --hidden 64 --clock operator
qp-bimanual train --data $A $B $C S_trash_bin S_open_bottle S_plates S_cups S_breakfast $W4 \
  --weight S_breakfast=5 --init model_ABC_h64_opscratch.npz --loss ce --epochs 5 \
  --learning-rate 1e-3 --augment 1 --out model_ABCS_h64_opscratch.npz
for f in A B C; do
  qp-bimanual evaluate-classifier --model model_ABCS_h64_opscratch.npz ${f}_test \
    --json "$H/h64_opscratch_on_$f.json"
done
qp-bimanual evaluate-classifier --model model_ABCS_h64_opscratch.npz scen_cl --by-file --sweep \
  --json "$H/h64_opscratch_on_scenarios.json"
# 11. Tenth round: step 9's second stage again from model_ABC_h64.npz with the seeking
#     classes' cross-entropy weighted ×2 and ×4 (`--class-weight`; not shipped).
stage2_again() {  # NAME DIR OPTIONS...: step 9's second stage with OPTIONS, then evaluated
  local name=$1 dir=$2; shift 2
  mkdir -p "$dir"
  qp-bimanual train --data $A $B $C S_trash_bin S_open_bottle S_plates S_cups S_breakfast $W4 \
    --weight S_breakfast=5 --init model_ABC_h64.npz --loss ce --epochs 5 --learning-rate 1e-3 \
    --augment 1 "$@" --threads 1 --jobs 1 --out model_ABCS_h64_$name.npz
  for f in A B C; do
    qp-bimanual evaluate-classifier --model model_ABCS_h64_$name.npz ${f}_test \
      --json "$dir/${name}_on_$f.json"
  done
  qp-bimanual evaluate-classifier --model model_ABCS_h64_$name.npz scen_cl --by-file \
    --json "$dir/${name}_on_scenarios.json"
}
K="$DOCS/class_weight"
for w in 2 4; do
  stage2_again seek$w "$K" --class-weight right_hand_seeking=$w --class-weight left_hand_seeking=$w
done
python "$R4/false_switches.py" A_test B_test C_test scen_cl --model model_ABCS_h64_seek4.npz \
  > "$K/seek4_false_switches.txt"
python "$K/seeking_ends.py" A_test B_test C_test scen_cl --model model_ABCS_h64.npz \
  > "$K/seeking_ends_h64.txt"
python "$K/early_calls_before.py" B_test scen_cl --model model_ABCS_h64.npz \
  > "$K/early_calls_before_h64.txt"
python "$DOCS/decision/null_debounce.py" A_test B_test C_test scen_cl --model model_ABCS_h64.npz \
  > "$DOCS/decision/null_debounce_h64.txt"
# 12. Eleventh round: the 64-unit model (step 9's model_ABCS_h64.npz, packaged as
#     action_lstm_h64) becomes the default; docs/study/reproduce.sh and
#     docs/study/populations/reproduce.sh then remake every study file with it. What a
#     reach's start looks like to the model, a decision with a fast path, and step 9's
#     second stage again with MS-TCN's smoothing loss (`--smoothing`; not shipped).
python "$DOCS/decision/onset_profile.py" A_test B_test C_test scen_cl --model model_ABCS_h64.npz \
  > "$DOCS/decision/onset_profile_h64.txt"
python "$DOCS/decision/fast_path.py" A_test B_test C_test scen_cl --model model_ABCS_h64.npz \
  > "$DOCS/decision/fast_path_h64.txt"
for lam in 0.15 1; do stage2_again smooth$lam "$DOCS/smoothing" --smoothing $lam; done
