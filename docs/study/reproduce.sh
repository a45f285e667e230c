#!/usr/bin/env bash
# Every file of docs/study: Study 2 (four tasks, 20 simulated operators each, plus the
# bottle with mirror coupling and the plates at half scale), Study 1 (the breakfast, 20
# operators; 10 with mirror coupling), both mirror-coupled studies with --hold-onset, the
# negative controls (0 and 20 mm of goal noise)
# and the plots. A study whose JSON is already in OUT_DIR is not run again (resume).
# Usage: docs/study/reproduce.sh [OUT_DIR] [JOBS]   (default: docs/study, 2 jobs)
set -euo pipefail
out=${1:-docs/study}
jobs=${2:-2}
mkdir -p "$out/negative_control" "$out/plots"
study() {  # NAME FILE [options...]
  local name=$1 file=$2; shift 2
  [ -s "$out/$file.json" ] && { echo "$file: kept"; return; }
  local t0=$SECONDS
  qp-bimanual study "$name" --jobs "$jobs" "$@" --json "$out/$file.json" > "$out/$file.md"
  echo "$file: $((SECONDS - t0)) s"
}
for task in trash_bin open_bottle plates cups; do study $task $task --seeds 20; done
study open_bottle open_bottle_mirror0.2 --seeds 20 --mirror-coupling 0.2
study plates plates_scale0.5 --seeds 20 --scale 0.5
study breakfast breakfast --seeds 20
study breakfast breakfast_mirror0.2 --seeds 10 --mirror-coupling 0.2
# the hold back-dated to the working hand's movement onset (--hold-onset)
study open_bottle open_bottle_mirror0.2_hold_onset --seeds 20 --mirror-coupling 0.2 --hold-onset
study breakfast breakfast_mirror0.2_hold_onset --seeds 10 --mirror-coupling 0.2 --hold-onset
for task in trash_bin open_bottle plates cups breakfast; do
  for mm in 0 20; do
    study $task negative_control/${task}_${mm}mm --seeds 5 --classifier oracle --perturb-goals $mm
  done
done
qp-bimanual plot-study "$out"/*.json --out "$out/plots"
