#!/bin/sh
# Q-learning at Sutton and Barto's alpha 0.5, epsilon 0.1 on the grid's worlds (5 seeds; no shield and the
# fallback shield at the default credit), beside the grid's rows at Table I's alpha 0.1, epsilon 0.5.
set -e
out=${1:-results/learn}
for world in cliff paper-obstacle paper-gate gated-corridor; do
  shieldgame learn --worlds $world --learners q-learning --shields none,fallback --credits both --seeds 5 \
    --learner-options alpha=0.5,epsilon=0.1 --no-progress --out $out/qlearning-$world
done
