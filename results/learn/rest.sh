#!/bin/sh
# The rows that fit beside the grid on the loaded machine, each set under its own time limit:
# Q-learning at its defaults on CliffWalking (10 seeds); the δ-shielded lake (Q-learning, 200 episodes);
# LavaGapS7 (Dyna-Q, 100 episodes). The third-party learners: third-party.sh.
out=${1:-results/learn}
run() { name=$1; limit=$2; shift 2; timeout $limit shieldgame learn "$@" --jobs 2 --no-progress --out $out/$name; }
run cliff-q-learning-defaults 1200 --worlds cliff --learners q-learning --shields none,fallback --credits both --seeds 10
run lake 1200 --worlds lake --learners q-learning --shields none,fallback --credits both --seeds 5 --lake-episodes 200
run lavagap 1500 --worlds lavagap --learners dyna-q --shields none,fallback --credits both --seeds 5 --episodes 100
