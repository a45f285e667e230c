#!/usr/bin/env bash
# The per-population mode table of docs/study/README.md: labelled recordings of four
# operator populations replayed unassisted, LSTM-assisted and oracle-assisted.
set -euo pipefail
work=${1:-/tmp/populations}
mkdir -p "$work" && cd "$work"
qp-bimanual generate-data --family a --operators 3 --minutes 2 --seed 901 --noise-scale 2 3 --out A_tremor > /dev/null
qp-bimanual generate-data --family b --operators 3 --minutes 2 --seed 902 --out B > /dev/null
qp-bimanual generate-data --family c --operators 3 --minutes 2 --seed 903 --out C > /dev/null
mkdir -p CL  # the closed-loop operator's own recordings (oracle labels, assisted)
for n in trash_bin open_bottle plates cups breakfast; do
  qp-bimanual run $n --headless --classifier oracle --seed 7 --log CL/${n}_7.csv > /dev/null
  qp-bimanual run $n --headless --classifier oracle --seed 8 --mirror-coupling 0.2 --log CL/${n}_8_mirror.csv > /dev/null
done
qp-bimanual ablate A_tremor B C CL --json ablation_populations.json > ablation_populations.md || true
