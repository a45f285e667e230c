#!/usr/bin/env bash
# The per-population mode table of docs/study/README.md: labelled recordings of four
# operator populations replayed unassisted, LSTM-assisted, oracle-assisted and with each
# mode alone (oracle labels), summarised per folder (population) by `qp-bimanual ablate`;
# then again with --hold-onset.
# Usage: docs/study/populations/reproduce.sh [WORK_DIR] [JOBS]
set -euo pipefail
work=${1:-/tmp/populations}
jobs=${2:-2}
mkdir -p "$work" && cd "$work"
qp-bimanual generate-data --family a --operators 8 --minutes 2 --seed 911 --noise-scale 2 3 --out A_tremor > /dev/null
qp-bimanual generate-data --family b --operators 8 --minutes 2 --seed 912 --out B > /dev/null
qp-bimanual generate-data --family c --operators 8 --minutes 2 --seed 913 --out C > /dev/null
mkdir -p CL  # the closed-loop operator's own recordings (oracle labels, assisted)
for n in trash_bin open_bottle plates cups breakfast; do
  qp-bimanual run $n --headless --classifier oracle --seed 7 --log CL/${n}_7.csv > /dev/null
  qp-bimanual run $n --headless --classifier oracle --seed 8 --mirror-coupling 0.2 --log CL/${n}_8_mirror.csv > /dev/null
done
qp-bimanual ablate A_tremor B C CL --jobs "$jobs" --json ablation_populations.json > ablation_populations.md || true
# the same with a hold back-dated to the working hand's movement onset
qp-bimanual ablate A_tremor B C CL --jobs "$jobs" --hold-onset --json ablation_populations_hold_onset.json > ablation_populations_hold_onset.md || true
