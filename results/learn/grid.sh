#!/bin/sh
# The committed grid of `shieldgame learn`, one result set per world (a killed run loses one world, not all).
# Tabular rows: Dyna-Q and Q-learning at their defaults, 5 seeds, shields none / fallback (applied, both)
# / predictive (both: the default credit; "applied" under the predictive shield is in results/learn/paper).
set -e
out=${1:-results/learn}
for world in cliff paper-obstacle paper-gate gated-corridor; do
  shieldgame learn --worlds $world --learners dyna-q,q-learning --credits applied,both \
    --predictive-credits both --seeds 5 --jobs 2 --no-progress --out $out/grid-$world
done
