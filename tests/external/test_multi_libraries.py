"""Multi-agent libraries on the k-learner game: Tianshou, SuperSuit, PettingZoo's bombardment_test (CPU, small).

Each run counts, beside the library, what really happened: a PettingZoo
wrapper between the library and the game (:class:`_Witness`,
:class:`_ParallelWitness`) records every move the library makes and checks
every executed joint action against the rules read literally
(``tests/helpers/multi_reference.py``), independently of the game's infos.
Zero collisions; the infos the library collects count each intervention once.
"""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.utils.wrappers import BaseParallelWrapper, BaseWrapper

import shieldgame
from shieldgame import arenas
from shieldgame.arenas import MultiGridArena
from tests.helpers.multi_reference import Reference, reference_step

# Two learners whose goals are walled off, so an episode ends only by truncation; hazards to walk into.
WALLED = "#a#..X...\n#####..X.\n.1X.X....\n.X..X.X2X\n#####..X.\n#b#...X..\n"


def _collisions(ref: Reference, step: dict) -> int:
    """How many learners the executed joint action made collide, by the rules read literally."""
    return sum(reference_step(ref, step["joint"], step["joint_applied"], step["t"])[1])


class _Witness(BaseWrapper):
    """Counts, from the moves passing through it, the executed joint steps, interventions and collisions."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.ref = Reference(env.unwrapped._world.multi_layout.to_text())
        self.cycles = self.interventions = self.collisions = 0
        self._proposals: dict[int, int] = {}
        self._changed = 0

    def step(self, action) -> None:
        raw = self.env.unwrapped
        agent = raw.agent_selection
        before = raw.cycles
        if action is not None and not (raw.terminations[agent] or raw.truncations[agent]):
            i = raw._index[agent]
            if agent in raw.learners:
                self._proposals[i] = int(action)
            else:
                self._changed += int(action) != self._proposals[i]
        super().step(action)
        if raw.cycles != before:  # the world moved: this cycle's answers were executed
            self.cycles += 1
            self.interventions += self._changed
            self.collisions += _collisions(self.ref, raw.last_step)
            self._changed = 0
        elif raw.agents and all(raw.terminations.get(a, False) for a in raw.agents):
            self._changed = 0  # the wrapped game refused a move: nothing of the cycle was executed


class _ParallelWitness(BaseParallelWrapper):
    """The same for the parallel view: every executed joint action checked by the rules read literally."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.ref = Reference(env.unwrapped.game._world.multi_layout.to_text())
        self.cycles = self.collisions = 0

    def step(self, actions):
        out = super().step(actions)
        self.cycles += 1
        self.collisions += _collisions(self.ref, self.env.unwrapped.game.last_step)
        return out


# -- Tianshou ----------------------------------------------------------------------------------------------


def _tianshou_collect(k_steps: int, enforce_safety: bool = True):
    pytest.importorskip("tianshou", reason="the tianshou extra: pip install 'shieldgame[tianshou]'")
    import torch
    from tianshou.algorithm import DQN, MultiAgentOffPolicyAlgorithm
    from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Collector, ReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.env.pettingzoo_env import PettingZooEnv
    from tianshou.utils.net.common import Net
    from tianshou.utils.torch_utils import policy_within_training_step

    torch.manual_seed(0)
    witnesses: list[_Witness] = []

    def make() -> PettingZooEnv:
        game = shieldgame.multi_env(
            MultiGridArena(WALLED), structure="factored", shared_observation=True, enforce_safety=enforce_safety
        )
        witnesses.append(_Witness(game))
        return PettingZooEnv(witnesses[-1])

    def dqn(env: PettingZooEnv) -> DQN:
        net = Net(
            state_shape=env.observation_space["observation"].shape, action_shape=env.action_space.n, hidden_sizes=[32]
        )
        policy = DiscreteQLearningPolicy(model=net, action_space=env.action_space, eps_training=0.3, eps_inference=0.3)
        return DQN(policy=policy, optim=AdamOptimizerFactory(lr=1e-3), gamma=0.9, target_update_freq=50)

    env = make()  # the algorithm reads the spaces from it (every seat has the same ones)
    algorithm = MultiAgentOffPolicyAlgorithm(algorithms=[dqn(env) for _ in env.agents], env=env)
    envs = DummyVectorEnv([make])
    envs.seed(0)
    collector = Collector(algorithm, envs, ReplayBuffer(k_steps), exploration_noise=True)
    collector.reset()
    collector.collect(n_step=k_steps // 2)
    with policy_within_training_step(algorithm.policy):
        for _ in range(5):
            algorithm.update(buffer=collector.buffer, sample_size=32)
    collector.collect(n_step=k_steps - k_steps // 2)
    return collector.buffer, witnesses[-1]


def test_tianshou_collects_the_k_learner_game_and_counts_each_intervention_once():
    # Two learners: 4 moves a cycle. 80 cycles and the first learner of the next one: every record of those
    # 80 cycles has been handed to Tianshou (each learner's record with the move before its own turn).
    steps = 4 * 80 + 1
    buffer, witness = _tianshou_collect(steps)
    assert len(buffer) == steps
    assert not np.any(buffer.done)  # one episode (walled-off goals, no collisions): nothing was cut off
    assert witness.cycles == 80 and witness.collisions == 0
    infos = buffer.info
    intervened = np.asarray(infos["intervened"], dtype=bool) if "intervened" in infos.keys() else np.zeros(0)
    assert witness.interventions > 0  # untrained DQN shields do change proposals: their masks did the work
    assert int(intervened.sum()) == witness.interventions
    assert not np.asarray(infos["collision"], dtype=bool).any()


def test_tianshou_without_enforcement_collides():
    _, witness = _tianshou_collect(4 * 80 + 1, enforce_safety=False)
    assert witness.collisions > 0  # what the masks buy: the same DQNs walk into the hazards


# -- SuperSuit ---------------------------------------------------------------------------------------------


def _random_masked_play(game, steps: int, seed: int) -> None:
    """``steps`` moves of random masked actions (masks from the info), resetting when an episode ends."""
    rng = np.random.default_rng(seed)
    game.reset(seed=seed)
    for _ in range(steps):
        if not game.agents:
            game.reset(seed=int(rng.integers(2**31)))
            continue
        _, _, terminated, truncated, info = game.last()
        if terminated or truncated:
            game.step(None)
            continue
        game.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))


def test_supersuits_padding_and_box_wrappers_take_the_shared_k_learner_game():
    supersuit = pytest.importorskip("supersuit", reason="the supersuit extra: pip install 'shieldgame[supersuit]'")
    witness = _Witness(
        shieldgame.multi_env(
            arenas.make_multi("multi-crossroads"),
            structure="factored",
            shared_observation=True,
            mask_in="info",
            max_cycles=40,
        )
    )
    game = supersuit.pad_action_space_v0(supersuit.pad_observations_v0(witness))
    game = supersuit.frame_stack_v1(supersuit.dtype_v0(game, np.float32), 2)
    space = game.observation_space(game.possible_agents[0])
    assert space.shape == (2 * witness.unwrapped.observation_space("learner_0").shape[0],)
    _random_masked_play(game, 600, seed=1)
    assert witness.cycles >= 50 and witness.collisions == 0  # 8 moves a cycle, and the seats' dead steps


def test_supersuits_vector_constructors_take_the_parallel_view():
    supersuit = pytest.importorskip("supersuit", reason="the supersuit extra: pip install 'shieldgame[supersuit]'")
    # A vector env has a fixed number of agents: learners that never leave (walled-off goals), episodes truncated.
    # (SuperSuit 3.11's black_death_v3, for learners that leave, never reports the episode done: see docs.)
    view = shieldgame.multi_parallel_env(
        MultiGridArena(WALLED), structure="factored", shared_observation=True, mask_in="info", max_cycles=40
    )
    markov = supersuit.pettingzoo_env_to_vec_env_v1(_ParallelWitness(view))
    vec = supersuit.concat_vec_envs_v1(markov, 2, num_cpus=0, base_class="gymnasium")
    assert vec.num_envs == 2 * 2  # two copies of two learners
    rng = np.random.default_rng(2)
    _, infos = vec.reset(seed=2)
    for _ in range(300):
        actions = np.array([int(rng.choice(np.flatnonzero(info["action_mask"]))) for info in infos])
        _, _, _, truncations, infos = vec.step(actions)
    witnesses = [env.par_env for env in vec.vec_envs]  # the copies concat_vec_envs made
    assert [w.cycles for w in witnesses] == [300, 300]  # resets after every 40 steps included
    assert sum(w.collisions for w in witnesses) == 0


# -- PettingZoo's bombardment_test -----------------------------------------------------------------------


def test_bombardment_test_passes_on_the_shared_k_learner_game():
    from pettingzoo.test import bombardment_test

    witness = _Witness(
        shieldgame.multi_env(
            arenas.make_multi("multi-crossroads"),
            structure="factored",
            shared_observation=True,
            mask_in="info",
            max_cycles=30,
        )
    )
    bombardment_test(witness, cycles=300)  # random unmasked moves: illegal ones end the game, never execute
    assert witness.cycles > 0 and witness.collisions == 0
