#!/bin/sh
# The gated corridor: Dyna-Q and Q-learning at their defaults, 5 seeds, no shield / fallback / predictive at the
# default credit; then Q-learning at Table I's alpha 0.1, epsilon 0.5 (the QLearning defaults' comparison).
out=${1:-results/learn}
shieldgame learn --worlds gated-corridor --learners dyna-q,q-learning --credits both --seeds 5 --jobs 2 \
  --no-progress --out $out/grid-gated-corridor
shieldgame learn --worlds gated-corridor --learners q-learning --shields none,fallback --credits both --seeds 5 \
  --learner-options alpha=0.1,epsilon=0.5 --jobs 2 --no-progress --out $out/qlearning-table1-gated-corridor
