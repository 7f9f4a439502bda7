"""The product arena: a world together with a safety property (and any other components), as one world.

``ProductArena(world, ltl="G !(bomb & Y bomb)")`` is a gymnasium arena whose
state is (world state, automaton state), flattened to one index, and whose
hazards are the violations (the automaton's rejecting states). Because it
is an arena like any other (it follows
:class:`~shieldgame.arenas.base.SafetyRelevant`), the exact controller and
its a_safe, the verified-safe check, the predictive shield's planning, the
probabilistic δ-controllers and the game run on it unchanged: the shield
observes the product state, so it knows the automaton state.

The layer underneath is :mod:`shieldgame.components`: the world's base layer
(its F, probabilities, labels) extended by components in order, here a
:class:`~shieldgame.components.Clock` where the labels the property reads
change with time, then the given ``components`` (the hook for further finite
memories, such as moving obstacles), then the property's
:class:`~shieldgame.components.AutomatonComponent`.

| property          | value                                                                    |
|-------------------|--------------------------------------------------------------------------|
| Observation space | ``Discrete(N)``, N = world states x component values; :meth:`~shieldgame.product.Product.world_state`, :meth:`~shieldgame.product.Product.values` decode it |
| Action space      | the world's                                                              |
| Starting state    | ``options={"start": world state}`` or the world's own draw; the automaton reads the start's labels |
| Step              | the world's step; each component moves (the automaton reads the labels of the step) |
| Violation         | entering a state whose automaton state is rejecting: ``info["collision"]``; the episode ends (``end_on_violation``) and the reward gets ``violation_reward`` unless the world already reported a collision of its own |
| ``info``          | the world's, with ``collision`` the violation, ``world_collision`` the world's own, ``values`` the component values |

The learner sees the world state by default (the paper's Dyna-Q): wrap it
with :meth:`~shieldgame.product.Product.world_learner`; :class:`shieldgame.ShieldedEnv`
with ``ltl=`` does that through its observation (``learner_sees``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import action_names_of, fallback_action_of, integer, sizes_of, time_step
from shieldgame.arenas.labels import Labelling, UserLabels, labelling_of
from shieldgame.components import AutomatonComponent, Clock, Component, Layer, describe_values
from shieldgame.safety_automaton import SafetyAutomaton

__all__ = ["Product", "ProductArena", "Property", "safety_automaton", "base_layer", "with_property"]

#: What ``ltl=`` accepts: a formula ``G φ`` or the automaton itself.
Property = str | SafetyAutomaton


def safety_automaton(ltl: Property, labelling: Labelling) -> SafetyAutomaton:
    """The automaton of ``ltl`` over the world's labels: a formula is compiled (its atoms must be labels)."""
    if isinstance(ltl, SafetyAutomaton):
        return ltl
    if isinstance(ltl, str):
        from shieldgame.ltl import compile_safety

        return compile_safety(ltl, atoms=labelling.names)
    raise TypeError(f"ltl must be a formula 'G φ' (a str) or a SafetyAutomaton, got {ltl!r} ({type(ltl).__name__})")


def with_property(arena: Any, ltl: Property | None, labels: UserLabels | None) -> Any:
    """``arena``, or its :class:`~shieldgame.product.Product` with the property ``ltl`` (and the user's ``labels``) when one is given."""
    if ltl is None:
        if labels is not None:
            raise ValueError("labels= is read by a safety property; pass ltl= too (for example ltl='G !hazard')")
        return arena
    return Product(arena, ltl, labels)


def base_layer(world: Any, labelling: Labelling) -> Layer:
    """The world itself as a layer: its F, its probabilities where it has them, its labels, nothing bad yet."""
    from shieldgame.arenas.base import transition_probabilities

    base = getattr(world, "unwrapped", world)
    successors = np.asarray(base.successors(), dtype=np.int64)
    if successors.ndim == 2:
        successors = successors[:, :, None]
    try:
        succ, probabilities = transition_probabilities(base)
        probabilities = probabilities if np.array_equal(succ, successors) else None
    except TypeError:  # set-valued without probabilities
        probabilities = None
    n = successors.shape[0]
    successors = successors.copy()
    goal = getattr(base, "goal_mask", None)
    final = np.zeros(n, dtype=bool) if goal is None else np.array(goal, dtype=bool).reshape(n)
    if final.any():  # the episode ends at a goal: every enabled action stays there, nothing more is read
        enabled = (successors[final] >= 0).any(axis=2)
        successors[final] = -1
        successors[final, :, 0] = np.where(enabled, np.flatnonzero(final)[:, None], -1)
        if probabilities is not None:
            probabilities = probabilities.copy()
            probabilities[final] = 0.0
            probabilities[final, :, 0] = enabled.astype(np.float64)
    return Layer(
        successors,
        probabilities,
        labelling,
        np.zeros(n, dtype=bool),
        np.arange(n, dtype=np.int64),
        np.arange(n, dtype=np.int64),
        final,
    )


def _components(
    labelling: Labelling, automaton: SafetyAutomaton | None, given: Sequence[Component]
) -> tuple[list[Component], Labelling]:
    """The product's components in order (a clock where what is read changes with time, ``given``, the
    automaton), and the labels its base layer carries (those the automaton reads, or all without one)."""
    if automaton is not None:
        missing = [atom for atom in automaton.atoms if atom not in labelling.names]
        if missing:
            raise ValueError(
                f"the safety property {automaton.formula or automaton!r} reads {missing!r}, which this "
                f"world does not label (its labels: {', '.join(labelling.names)})"
            )
    components = list(given)
    for component in components:
        if not isinstance(component, Component):
            raise TypeError(f"components must be Component objects, got {type(component).__name__}")
    # Time is a component only where what is read changes with it (the labels the property reads).
    read = labelling if automaton is None else labelling.restricted(automaton.atoms)
    if read.time_dependent and not any(isinstance(c, Clock) for c in components):
        components.insert(0, Clock(read.constant_from, read.period))
    if automaton is not None:
        components.append(AutomatonComponent(automaton))
    if not components:
        raise ValueError("a product needs a property (ltl=) or components")
    return components, read


class Product:
    """The product of a world with a safety property and other components, as the safety core reads it.

    Args:
        world: a SafetyRelevant arena (a grid map, a toy_text or MiniGrid
            adapter, any arena).
        ltl: the property: a formula ``G φ`` over the world's labels
            (docs/properties.md) or a :class:`~shieldgame.safety_automaton.SafetyAutomaton`. None: no
            property (the product of the world with ``components`` only).
        labels: the user's labels, overriding or adding to the world's own
            (:func:`shieldgame.arenas.labels.labelling_of`).
        components: further components, between the clock and the automaton.

    It has what a controller is built from (``successors()``, ``hazards(t)``,
    ``hazard_transitions()``, ``transition_probabilities()``, ``goal_mask``,
    ``fallback_action``), so ``SafetyController.for_arena(arena, ltl=...)``
    builds over it without stepping, or holding, the world;
    :class:`ProductArena` is the same product as an arena that steps it.
    """

    def __init__(
        self,
        world: Any,
        ltl: Property | None = None,
        labels: UserLabels | None = None,
        *,
        components: Sequence[Component] = (),
    ) -> None:
        base = getattr(world, "unwrapped", world)
        if isinstance(base, Product):
            raise ValueError("world is a product already; give all its components to one product")
        if callable(getattr(base, "learner_arena", None)) and hasattr(base, "n_learners"):
            raise ValueError(
                f"{base!r} is a k-learner world: a safety property applies to one learner's world, "
                "world.learner_arena(i) (its labels are the map's); the joint controllers keep every learner "
                "off hazards and collisions, and read no property"
            )
        labelling = labelling_of(base, labels)
        automaton = None if ltl is None else safety_automaton(ltl, labelling)
        components, read = _components(labelling, automaton, components)
        layers = [base_layer(base, read)]
        for component in components:
            layers.append(component.extend(layers[-1]))
        self._base = base
        self.automaton = automaton
        self.components = tuple(components)
        self.layers = tuple(layers)
        self.labelling = labelling
        top = layers[-1]
        self.n_states, self.n_actions = top.n_states, sizes_of(base)[1]
        self.n_world_states = len(layers[0].world_of)
        self.hazards_constant_from = 0
        self.world_of = top.world_of

    # -- what the product is ----------------------------------------------
    @property
    def name(self) -> str | None:
        return getattr(self._base, "name", None)

    @property
    def phase(self) -> str | None:
        return getattr(self._base, "phase", None)

    @property
    def max_steps(self) -> int | None:
        return getattr(self._base, "max_steps", None)

    @property
    def action_names(self) -> tuple[str, ...]:
        return action_names_of(self._base)

    @property
    def fallback_action(self) -> int:
        return fallback_action_of(self._base, self.n_actions)

    @property
    def goal_mask(self) -> np.ndarray | None:
        """The world's goal states, lifted to the product (None where the world names none)."""
        goal = getattr(self._base, "goal_mask", None)
        return None if goal is None else np.asarray(goal, dtype=bool)[self.world_of]

    def world_state(self, state: int) -> int:
        """The world state of product state ``state``."""
        return int(self.world_of[self._checked(state)])

    def values(self, state: int) -> tuple[int, ...]:
        """The component values of product state ``state`` (in the order of ``components``)."""
        rest = self._checked(state)
        out = []
        for component in reversed(self.components):
            rest, value = divmod(rest, component.n_values)
            out.append(int(value))
        return tuple(reversed(out))

    def automaton_state(self, state: int) -> int:
        """The automaton state of product state ``state`` (ValueError without a property)."""
        if self.automaton is None:
            raise ValueError("this product has no property (ltl=None)")
        return self.values(state)[-1]

    def product_state(self, world_state: int, values: Sequence[int]) -> int:
        """The product state of a world state and component values."""
        s = integer(world_state, "world state", minimum=0, maximum=self.n_world_states - 1)
        if len(values) != len(self.components):
            raise ValueError(f"expected {len(self.components)} component values, got {len(values)}")
        for component, value in zip(self.components, values):
            s = s * component.n_values + integer(
                value, f"the {component.name} value", minimum=0, maximum=component.n_values - 1
            )
        return s

    def start_state(self, world_state: int) -> int:
        """The product state a run that starts in ``world_state`` (at t = 0) starts in."""
        s = integer(world_state, "world state", minimum=0, maximum=self.n_world_states - 1)
        return int(self.layers[-1].start_of[s])

    def world_learner(self, learner: Any) -> Any:
        """``learner`` (over the world's states) in a seat of this product: it sees and learns the world state."""
        from shieldgame.world_view import WorldLearner

        return WorldLearner(learner, self)

    # -- SafetyRelevant ------------------------------------------------------
    def successors(self) -> np.ndarray:
        return self.layers[-1].successors.copy()

    def transition_probabilities(self) -> tuple[np.ndarray, np.ndarray]:
        top = self.layers[-1]
        if top.probabilities is None:
            raise TypeError("the product is set-valued and its world (or a component) gives no probabilities")
        return top.successors.copy(), top.probabilities.copy()

    def hazards(self, t: int) -> np.ndarray:
        """bool (N,): the violations (the same at every t: time is a component where it matters)."""
        time_step(t)
        return self.layers[-1].bad.copy()

    def hazard_transitions(self) -> None:
        """None: the world's hazard transitions are its ``hazard`` transition label, read by the property."""
        return None

    def _checked(self, state: Any) -> int:
        return integer(state, "product state", minimum=0, maximum=self.n_states - 1)

    def __repr__(self) -> str:
        what = "" if self.automaton is None else f", {self.automaton.formula or 'automaton'!r}"
        sizes = " x ".join(str(c.n_values) for c in self.components)
        return f"{type(self).__name__}({self._base!r}{what}, states={self.n_states} = {self.n_world_states} x {sizes})"

    __str__ = __repr__


class ProductArena(Product, gymnasium.Env):
    """A world and a safety property (and other components) as one arena (see the module docstring).

    Args: those of :class:`~shieldgame.product.Product`, and

        violation_reward: added to the world's reward on a violation the world
            did not report as a collision itself (default: the world's
            ``collision_reward``, else -50).
        end_on_violation: a violation ends the episode (default True, as a collision does).

    The product steps ``world`` and holds it (one product or game steps a
    world object); :meth:`close` frees it.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        world: Any,
        ltl: Property | None = None,
        labels: UserLabels | None = None,
        *,
        components: Sequence[Component] = (),
        violation_reward: float | None = None,
        end_on_violation: bool = True,
    ) -> None:
        from shieldgame import ownership
        from shieldgame.arenas.base import boolean, real
        from shieldgame.game_checks import DEFAULT_COLLISION_PENALTY, arena_collision_reward

        super().__init__(world, ltl, labels, components=components)
        self.world = world
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(self.n_actions)
        self.end_on_violation = boolean(end_on_violation, "end_on_violation")
        if violation_reward is None:
            violation_reward = arena_collision_reward(self._base)
        self.violation_reward = real(
            DEFAULT_COLLISION_PENALTY if violation_reward is None else violation_reward, "violation_reward"
        )
        self.collision_reward = self.violation_reward
        self.render_mode = getattr(self._base, "render_mode", None)
        self._state: int | None = None
        self._values: tuple[int, ...] = ()
        self._done = False
        ownership.claim(self, self._base)  # one product (or game) steps a world object

    @property
    def state(self) -> int | None:
        """The current product state (None before the first reset)."""
        return self._state

    @property
    def t(self) -> int:
        return int(getattr(self._base, "t", 0))

    # -- gymnasium API -------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        """Reset the world (``options={"start": world state}`` as the world takes it); the components start."""
        super().reset(seed=seed)
        s, info = self.world.reset(seed=seed, options=options)
        s = integer(s.item() if isinstance(s, np.ndarray) else s, "the world's state")
        state = self.start_state(s)
        self._state, self._values, self._done = state, self.values(state), False
        return state, self._info(dict(info), bool(self.layers[-1].bad[state]))

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        a = integer(action, "action", minimum=0, maximum=self.n_actions - 1)
        before = self._state
        s = int(self.world_of[before])
        s2, reward, terminated, truncated, info = self.world.step(a)
        s2 = integer(s2.item() if isinstance(s2, np.ndarray) else s2, "the world's next state")
        n, n2, values = s, s2, []
        for component, layer, value in zip(self.components, self.layers, self._values):
            value2 = component.advance(layer, n, value, a, n2, self.np_random)
            values.append(value2)
            n, n2 = n * component.n_values + value, n2 * component.n_values + value2
        bad = self.layers[-1].bad
        violation = bool(bad[n2]) and not bool(bad[before])
        info = dict(info)
        world_collision = bool(info.get("collision", False))
        reward = float(reward)
        if violation and not world_collision:
            reward += self.violation_reward
        terminated = bool(terminated) or (violation and self.end_on_violation) or bool(self.layers[-1].final[n2])
        self._state, self._values = n2, tuple(values)
        self._done = terminated or bool(truncated)
        return n2, reward, terminated, bool(truncated), self._info(info, violation)

    def _info(self, info: dict[str, Any], violation: bool) -> dict[str, Any]:
        info["world_collision"] = bool(info.get("collision", False))
        info["collision"] = violation
        info["world_state"] = int(self.world_of[self._state])
        info["values"] = self._values
        if "hazards" in info:
            info["world_hazards"] = info["hazards"]
        info["hazards"] = self.layers[-1].bad.copy()
        return info

    # -- rendering and the rest ----------------------------------------------
    def render_ansi(self, state: int | None = None, t: int | None = None, **arrows: Any) -> str:
        """The world's text frame at the product state's world state, then a line per component."""
        state = self._state if state is None else self._checked(state)
        t = self.t if t is None else time_step(t)
        world = None if state is None else int(self.world_of[state])
        render = getattr(self._base, "render_ansi", None)
        text = render(world, t, **arrows) if callable(render) else f"world state={world}  t={t}\n"
        if state is not None:
            text += "".join(line + "\n" for line in describe_values(list(self.components), self.values(state)))
        return text

    def render_rgb(self, state: int | None = None, t: int | None = None, **arrows: Any) -> np.ndarray:
        """The world's picture at the product state's world state."""
        state = self._state if state is None else self._checked(state)
        render = getattr(self._base, "render_rgb", None)
        if not callable(render):
            raise ValueError(f"the world {self._base!r} has no render_rgb()")
        return render(None if state is None else int(self.world_of[state]), self.t if t is None else t, **arrows)

    def render(self) -> Any:
        if self.render_mode == "ansi":
            return self.render_ansi()
        if self.render_mode == "rgb_array":
            return self.render_rgb()
        return None

    def close(self) -> None:
        from shieldgame import ownership

        ownership.release(self, self._base)
        self.world.close()
