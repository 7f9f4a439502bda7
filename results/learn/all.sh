#!/bin/sh
# The sets at the learners' defaults joined into one table and figure (results/learn/all); nothing is rerun.
# grid-cliff@dyna-q: that set's Q-learning ran at Table I, no longer Q-learning's default.
S=results/learn
shieldgame learn --from $S/grid-cliff@dyna-q,$S/cliff-q-learning-defaults,$S/qlearning-paper-obstacle,$S/qlearning-paper-gate,$S/grid-gated-corridor,$S/lake,$S/lavagap${1:+,$1} \
  --out $S/all
