#!/usr/bin/env bash
# Every figure of docs/classifier/README.md, from scratch (about 3 h on 2 cores).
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
