#!/usr/bin/env bash
# A model trained from scratch, in resumable chunks on a CPU machine: run this script
# again after any stop (a kill, the end of a session, --stop-after) and it goes on where
# it stopped. The data are regenerated bit for bit from their seed when the disk is new
# (finished shards are kept), and training resumes from its last checkpoint (batches
# depend only on the seed, the network and the step, so the weights are those of one
# uninterrupted run). docs/training.md gives the plan and how long each step took.
#
#   bash scripts/train_from_scratch.sh               # all of it
#   STOP_AFTER=2000 bash scripts/train_from_scratch.sh   # at most 2000 steps this call
set -euo pipefail
cd "$(dirname "$0")/.."
MG=${MG:-.venv/bin/multigrasp}
DATA=${DATA:-data/d800v}
RUN=${RUN:-runs/scratch}
STOP=${STOP_AFTER:+--stop-after $STOP_AFTER}

"$MG" synth --out "$DATA" --objects 800 --workers 2 --seed 7
"$MG" train --data "$DATA" --out "$RUN" --resume --threads 2 \
  --checkpoint-every 200 $STOP
if [ -f "$RUN/model/model.json" ]; then
  "$MG" eval --data "$DATA" --model "$RUN/model" --max-views 1200 --write-threshold \
    --segmenter off --out "$RUN/eval"
fi
