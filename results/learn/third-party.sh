#!/bin/sh
# The third-party learners on the obstacle arena's test phase, as far as the loaded machine allowed:
# one seed, 2,000 SB3 steps, 50 Q-network episodes; no shield and the fallback shield at the default credit
# (the masked PPO: the shield as its mask).
out=${1:-results/learn}
timeout 1800 shieldgame learn --worlds paper-obstacle --learners qnetwork,sb3-dqn,sb3-ppo,sb3-maskppo \
  --shields none,fallback --credits both --seeds 1 --sb3-steps 2000 --qnetwork-episodes 50 --jobs 2 \
  --no-progress --out $out/third-party
