#!/bin/sh
# CliffWalking: Dyna-Q and Q-learning at Table I's alpha 0.1, epsilon 0.5, 5 seeds, shields none / fallback
# (applied, both) / predictive (both: the default credit; "applied" under the predictive shield is in
# results/learn/paper). The committed set ran before Q-learning's defaults changed, when Table I was every
# learner's default, so its manifest's command has no --learner-options; this one gives the same runs today.
# (The other worlds of this loop did not fit the session; see corridor.sh and qlearning.sh.)
set -e
out=${1:-results/learn}
for world in cliff; do
  shieldgame learn --worlds $world --learners dyna-q,q-learning --credits applied,both \
    --predictive-credits both --learner-options alpha=0.1,epsilon=0.5 --seeds 5 --jobs 2 --no-progress \
    --out $out/grid-$world
done
