"""PRISM MDPs as arenas, through Storm's Python bindings (the ``verify`` extra: ``pip install 'shieldgame[verify]'``).

``arenas.from_prism(arenas.MODELS_DIR / "slippery-line.prism", constants={"N": 6})`` builds
the model with Storm (``stormpy``) and makes it a shieldable arena:

| property          | value                                                                       |
|-------------------|-----------------------------------------------------------------------------|
| States            | Storm's states of the model (``state_names``: their variable values)        |
| Actions           | one per distinct action label, in the order the program first names them (``action_names``) |
| F and P           | the support and the probabilities of each (state, action)'s distribution    |
| Not enabled       | an action whose label no command of a state offers: no successors (masked, never allowed) |
| Hazards           | the states of the ``avoid`` label (default ``"bad"``; None: none): entering one is a collision and ends the episode |
| Goal              | the states of the ``goal`` label (default ``"goal"`` where the model has it; None: none): reaching one ends the episode |
| Labels            | every label of the model (``"init"`` aside), as state labels for safety properties |
| Start             | the model's initial states (a uniform draw), or ``options={"start": state}`` |
| Reward            | ``reward=None``: -1 a step, +50 more at a goal, -50 more on a collision (the paper's Table I); ``reward="name"``: that reward structure's value, the state reward of the state left plus the action reward of the choice |
| Truncation        | after ``max_steps`` steps (default 1000)                                    |

Every command must carry an action label, and a state may offer each label
once: an unlabelled command, or two commands with one label enabled in one
state, is refused with an error naming the command's line (the controller's
inputs are the labels; a choice between two commands of one label would be
a choice the arena cannot name), unless ``choice_names=`` names the choices:
``{line: name}`` renames the commands on those lines (the rest keep their
labels), a callable ``(label or None, lines) -> name`` names every choice
from its label and its commands' lines. The actions are then the names, in
the order of the first line that gives each; the same rules hold for names
(one choice a name and state, no choice without one). Synchronised commands
of several modules are one choice, as PRISM composes them. A state where the
model offers no command (Storm's deadlock) keeps every action as a
self-loop, as Storm does.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import MAX_COUNT, integer
from shieldgame.arenas.dynamics import COLLISION_REWARD, DEFAULT_MAX_STEPS, GOAL_REWARD, STEP_REWARD

__all__ = ["PrismArena", "from_prism"]

_COMMAND = re.compile(r"^\s*\[[^\]]*\].*->")


def _stormpy() -> Any:
    try:
        import stormpy
    except ImportError:
        raise ImportError(
            "PRISM models need Storm's Python bindings, the verify extra: pip install 'shieldgame[verify]'"
        ) from None
    return stormpy


def _label(name: Any, what: str) -> str:
    if not isinstance(name, str) or not name.strip('" '):
        raise ValueError(f"{what} must be a label name such as '\"bad\"', got {name!r}")
    return name.strip().strip('"')


def _command_lines(text: str) -> list[int]:
    """The 1-based line of each command, in the order PRISM numbers them (their order in the file)."""
    lines = []
    for number, line in enumerate(text.splitlines(), 1):
        if _COMMAND.match(line.split("//")[0]):
            lines.append(number)
    return lines


def _build(path: Path, constants: Mapping[str, Any] | str | None) -> tuple[Any, Any, str]:
    stormpy = _stormpy()
    text = path.read_text(encoding="utf-8")
    try:
        program = stormpy.parse_prism_program(str(path))
    except Exception as err:  # Storm's parser error: its message says where
        raise ValueError(f"cannot parse the PRISM model {str(path)!r}: {str(err).strip().splitlines()[-1]}") from None
    if constants:
        try:
            program, _ = stormpy.instantiate_constants(program, constants)
        except RuntimeError as err:  # Storm's message names the constant
            raise ValueError(
                f"the constants {constants!r} do not fit the PRISM model {str(path)!r} (constants= sets the "
                f"undefined ones): {str(err).split(':', 1)[-1].strip()}"
            ) from None
    if program.has_undefined_constants:
        names = sorted(c.name for c in program.constants if not c.defined)
        raise ValueError(f"the PRISM model {str(path)!r} leaves constants {names} undefined; pass constants={{...}}")
    if program.model_type.name != "MDP":
        raise ValueError(f"the PRISM model {str(path)!r} is a {program.model_type.name.lower()}, expected an mdp")
    options = stormpy.BuilderOptions(build_full=True)
    options.set_build_choice_labels(True)
    options.set_build_choice_origins(True)
    options.set_build_state_valuations(True)
    return program, stormpy.build_model(program, options=options), text


def _valuation(model: Any, state: int) -> str:
    """A state's variable values as ``x=2, open=false``."""
    values = json.loads(str(model.state_valuations.to_json(state)))
    return ", ".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in values.items())


def _action_order(program: Any) -> list[str]:
    """The action labels in the order the program's commands first name them."""
    names: list[str] = []
    for module in program.modules:
        for command in module.commands:
            if command.is_labeled and command.action_name not in names:
                names.append(command.action_name)
    return names


def _where(origins: Any, choice: int, lines: list[int], program: Any) -> str:
    """'line L' (or 'lines L, M') of the commands a choice came from."""
    indices = sorted(int(i) for i in origins.get_command_set(choice))
    commands = [command for module in program.modules for command in module.commands]
    if len(lines) == len(commands):
        found = [lines[i] for i in indices]
        return ("line " if len(found) == 1 else "lines ") + ", ".join(map(str, found))
    return "command " + "; ".join(str(commands[i]) for i in indices if i < len(commands))


#: ``choice_names=``: a mapping {command line: action name}, or a callable (label or None, lines) -> name or None.
ChoiceNames = Mapping[int, str] | Callable[[str | None, tuple[int, ...]], str | None]


def _namer(choice_names: ChoiceNames | None, lines: list[int], path: Path) -> Any:
    """The rule naming a choice from (its label, its commands' lines); None: the label names it."""
    if choice_names is None or callable(choice_names):
        return choice_names
    if not isinstance(choice_names, Mapping):
        raise TypeError(
            "choice_names must be a mapping {command line: action name} or a callable (label, lines) -> name, "
            f"got {type(choice_names).__name__}"
        )
    named: dict[int, str] = {}
    for line, name in choice_names.items():
        line = integer(line, "a line of choice_names", minimum=1)
        if line not in lines:
            raise ValueError(f"{path.name}: choice_names names line {line}, which holds no command (commands: {lines})")
        if not isinstance(name, str) or not name:
            raise ValueError(f"choice_names[{line}] must be an action name (a non-empty str), got {name!r}")
        named[line] = name

    def by_line(label: str | None, at: tuple[int, ...]) -> str | None:
        names = sorted({named[line] for line in at if line in named})
        if len(names) > 1:
            raise ValueError(f"{path.name}: choice_names names the synchronised commands of lines {at} apart: {names}")
        return names[0] if names else label

    return by_line


def _choice_name(
    namer: Any, labels: Any, at: tuple[int, ...], where: Callable[[], str], taken: Callable[[str], str | None]
) -> str:
    """The action name of a choice (its label, or what the rule says), refused where it names nothing or a taken name.

    ``where()`` says where the choice is written; ``taken(name)`` is the
    state's valuation if it has a choice of that name already, else None.
    """
    label = next(iter(labels)) if labels else None
    name = label if namer is None else namer(label, at)
    if name is not None and (not isinstance(name, str) or not name):
        raise ValueError(f"{where()}: choice_names gave {name!r}, expected an action name (a non-empty str) or None")
    if name is None:
        raise ValueError(
            f"{where()}: an unlabelled command; give every command an action label (the arena's actions "
            "are the labels) or name it with choice_names="
        )
    state = taken(name)
    if state is not None:
        raise ValueError(
            f"{where()}: a second command {'labelled' if namer is None else 'named'} [{name}] enabled in "
            f"state {state}; one command per action and state (give the others their own labels, or names "
            "with choice_names=)"
        )
    return name


def _choices(model: Any, program: Any, text: str, path: Path, choice_names: ChoiceNames | None) -> tuple:
    """(action names, {(state, name): branches}, {choice: name}, deadlock states), refusing what no name can tell apart."""
    origins = model.choice_origins.as_prism_choice_origins()
    lines = _command_lines(text)
    reliable = len(lines) == sum(len(module.commands) for module in program.modules)
    if choice_names is not None and not reliable:
        raise ValueError(f"{path.name}: choice_names needs each command to start on a line of its own with its '->'")
    namer = _namer(choice_names, lines, path)
    deadlock = set(model.labeling.get_states("deadlock")) if model.labeling.contains_label("deadlock") else set()
    rows: dict[tuple[int, str], list[tuple[int, float]]] = {}
    names_of: dict[int, str] = {}
    first_line: dict[str, int] = {}
    for state in model.states:
        s = int(state.id)
        for action in state.actions:
            choice = model.get_choice_index(s, action.id)
            labels = model.choice_labeling.get_labels_of_choice(choice)
            if not labels and s in deadlock:
                continue  # Storm's own fix of a deadlock: every action stays (filled in by _tables)
            at = tuple(sorted(lines[int(i)] for i in origins.get_command_set(choice))) if reliable else ()

            def where(choice: int = choice) -> str:
                return f"{path.name}, {_where(origins, choice, lines, program)}"

            def taken(name: str, s: int = s) -> str | None:
                return _valuation(model, s) if (s, name) in rows else None

            name = _choice_name(namer, labels, at, where, taken)
            rows[s, name] = [(int(t.column), float(t.value)) for t in action.transitions]
            names_of[choice] = name
            line = at[0] if at else 0
            first_line[name] = min(first_line.get(name, line), line)
    actions = _action_order(program) if namer is None else sorted(first_line, key=first_line.__getitem__)
    return actions, rows, names_of, deadlock


def _tables(n_states: int, actions: list[str], rows: dict, deadlock: set[int]) -> tuple[np.ndarray, np.ndarray]:
    """(successors (S, A, B), probabilities (S, A, B)) of the named choices; a deadlock stays under every action."""
    index = {name: i for i, name in enumerate(actions)}
    width = max((len(b) for b in rows.values()), default=1)
    successors = np.full((n_states, len(actions), width), -1, dtype=np.int64)
    probabilities = np.zeros(successors.shape, dtype=np.float64)
    for (s, name), branches in rows.items():
        for k, (target, p) in enumerate(branches):
            successors[s, index[name], k], probabilities[s, index[name], k] = target, p
    for s in deadlock:
        if not (successors[s] >= 0).any():
            successors[s, :, 0], probabilities[s, :, 0] = s, 1.0
    return successors, probabilities


def _chosen_labels(model: Any, avoid: str | None, goal: str | None) -> tuple[list[str], str | None, str | None]:
    """(the model's labels but ``init``, the label to avoid, the goal label), checked against them."""
    labels = sorted(model.labeling.get_labels() - {"init"})
    avoid_label = None if avoid is None else _label(avoid, "avoid")
    if avoid_label is not None and avoid_label not in labels:
        raise ValueError(f"the PRISM model has no label {avoid_label!r} to avoid; its labels: {labels}")
    goal_label = None if goal is None else _label(goal, "goal")
    if goal_label is not None and goal_label not in labels:
        if goal != '"goal"':
            raise ValueError(f"the PRISM model has no goal label {goal_label!r}; its labels: {labels}")
        goal_label = None  # the default goal label is optional
    return labels, avoid_label, goal_label


class PrismArena(gymnasium.Env):
    """A PRISM MDP built by Storm, as a shieldable arena (see the module docstring); made by :func:`from_prism`."""

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(
        self,
        path: str | os.PathLike[str],
        constants: Mapping[str, Any] | str | None = None,
        *,
        avoid: str | None = '"bad"',
        goal: str | None = '"goal"',
        reward: str | None = None,
        max_steps: int = DEFAULT_MAX_STEPS,
        fallback: str | None = None,
        name: str | None = None,
        choice_names: ChoiceNames | None = None,
    ) -> None:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"PRISM model {str(path)!r} does not exist; expected a path to a .prism file")
        program, model, text = _build(path, constants)
        labels, avoid_label, goal_label = _chosen_labels(model, avoid, goal)
        actions, rows, self._choice_names, deadlock = _choices(model, program, text, path, choice_names)
        self.action_names = tuple(actions)
        if not self.action_names and choice_names is not None:
            raise ValueError(f"{path.name}: no reachable state offers a command, so choice_names names no action")
        if not self.action_names:
            raise ValueError(f"{path.name}: no labelled command; the arena's actions are the action labels")
        self._succ, self._probs = _tables(model.nr_states, actions, rows, deadlock)
        self.n_states, self.n_actions = self._succ.shape[0], self._succ.shape[1]
        self._labels = {label: self._mask(model, label) for label in labels}
        self._hazard = self._labels[avoid_label] if avoid_label else np.zeros(self.n_states, dtype=bool)
        self.goal_mask = self._labels[goal_label] if goal_label else np.zeros(self.n_states, dtype=bool)
        self._rewards = self._reward_table(model, reward)
        self.state_names = tuple(_valuation(model, s) for s in range(self.n_states))
        self.initial_states = np.array(sorted(model.initial_states), dtype=np.int64)
        self.fallback_action = 0 if fallback is None else self._action_index(fallback)
        self.max_steps = integer(max_steps, "max_steps", minimum=1, maximum=MAX_COUNT)
        self.name = name or path.stem
        self.phase = None
        self.hazards_constant_from = 0
        self.collision_reward = COLLISION_REWARD if reward is None else 0.0
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(self.n_actions)
        self.render_mode = None
        self._state: int | None = None
        self._t = 0
        self._done = False

    def _mask(self, model: Any, label: str) -> np.ndarray:
        mask = np.zeros(self.n_states, dtype=bool)
        mask[list(model.labeling.get_states(label))] = True
        mask.setflags(write=False)
        return mask

    def _reward_table(self, model: Any, reward: str | None) -> np.ndarray | None:
        """(S, A) rewards of a named structure, or None for the step/goal/collision rewards."""
        if reward is None:
            return None
        if reward not in model.reward_models:
            raise ValueError(
                f"the PRISM model has no reward structure {reward!r}; it has {sorted(model.reward_models)}"
            )
        structure = model.reward_models[reward]
        table = np.zeros((self.n_states, self.n_actions), dtype=np.float64)
        if structure.has_state_rewards:
            table += np.asarray(structure.state_rewards, dtype=np.float64)[:, None]
        if structure.has_state_action_rewards:
            values = np.asarray(structure.state_action_rewards, dtype=np.float64)
            for state in model.states:
                for action in state.actions:
                    choice = model.get_choice_index(int(state.id), action.id)
                    if choice in self._choice_names:  # a deadlock's self-loop has no action reward
                        table[int(state.id), self.action_names.index(self._choice_names[choice])] += values[choice]
        return table

    def _action_index(self, name: str) -> int:
        if name not in self.action_names:
            raise ValueError(f"unknown action {name!r}; the model's actions are {list(self.action_names)}")
        return self.action_names.index(name)

    # -- SafetyRelevant ------------------------------------------------------
    def successors(self) -> np.ndarray:
        return self._succ.copy()

    def transition_probabilities(self) -> tuple[np.ndarray, np.ndarray]:
        return self._succ.copy(), self._probs.copy()

    def hazards(self, t: int) -> np.ndarray:
        """bool (S,): the states of the ``avoid`` label (the same at every t)."""
        integer(t, "t", minimum=0)
        return self._hazard.copy()

    def hazard_transitions(self) -> None:
        return None

    def state_labels(self, t: int = 0) -> dict[str, np.ndarray]:
        """{label: bool (S,)}: every label of the model but ``init``."""
        return {name: mask.copy() for name, mask in self._labels.items()}

    # -- gymnasium API -------------------------------------------------------
    @property
    def state(self) -> int | None:
        return self._state

    @property
    def t(self) -> int:
        return self._t

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        if set(options) - {"start"}:
            raise ValueError(f"unknown reset options {sorted(set(options) - {'start'})}; expected only 'start'")
        if options.get("start") is not None:
            start = integer(options["start"], "start state", minimum=0, maximum=self.n_states - 1)
        else:
            start = int(self.np_random.choice(self.initial_states))
        self._state, self._t, self._done = start, 0, False
        return start, self._info(False, False, 1.0)

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        a = integer(action, "action", minimum=0, maximum=self.n_actions - 1)
        s = self._state
        row = self._succ[s, a]
        if not (row >= 0).any():
            raise ValueError(f"action {a} ({self.action_names[a]}) is not enabled in state {s} {self.state_names[s]}")
        k = int(self.np_random.choice(len(row), p=self._probs[s, a] / self._probs[s, a].sum()))
        s2 = int(row[k])
        collision, goal = bool(self._hazard[s2]), bool(self.goal_mask[s2]) and not bool(self._hazard[s2])
        if self._rewards is None:
            reward = STEP_REWARD + (COLLISION_REWARD if collision else GOAL_REWARD if goal else 0.0)
        else:
            reward = float(self._rewards[s, a])
        self._state, self._t = s2, self._t + 1
        terminated = collision or goal
        truncated = not terminated and self._t >= self.max_steps
        self._done = terminated or truncated
        return s2, reward, terminated, truncated, self._info(collision, goal, float(self._probs[s, a, k]))

    def _info(self, collision: bool, goal: bool, prob: float) -> dict[str, Any]:
        return {"t": self._t, "collision": collision, "hazards": self._hazard.copy(), "goal": goal, "prob": prob}

    def render_ansi(self, state: int | None = None, t: int | None = None, **_: Any) -> str:
        s = self._state if state is None else integer(state, "state", minimum=0, maximum=self.n_states - 1)
        t = self._t if t is None else t
        if s is None:
            return f"{self.name}  t={t}\n"
        labels = sorted(name for name, mask in self._labels.items() if mask[s])
        return f"{self.name}  t={t}  state {s} ({self.state_names[s]})  labels {labels}\n"

    def __repr__(self) -> str:
        return f"PrismArena({self.name!r}, states={self.n_states}, actions={list(self.action_names)})"

    __str__ = __repr__


def from_prism(
    path: str | os.PathLike[str],
    constants: Mapping[str, Any] | str | None = None,
    *,
    avoid: str | None = '"bad"',
    goal: str | None = '"goal"',
    reward: str | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    fallback: str | None = None,
    name: str | None = None,
    choice_names: ChoiceNames | None = None,
) -> PrismArena:
    """The PRISM MDP at ``path`` as an arena (:class:`PrismArena`; the module docstring has the rules).

    Args:
        path: a ``.prism`` file (an ``mdp``).
        constants: values of its undefined constants, ``{"N": 6}`` or ``"N=6,p=0.5"``.
        avoid: the label of the states to avoid (``'"bad"'``; the quotes are optional); None: nothing to avoid.
        goal: the label of the goal states (default ``'"goal"'``, where the model has it); None: no goal.
        reward: a reward structure's name, or None for -1 a step, +50 at a goal, -50 on a collision.
        max_steps: the episode's step limit.
        fallback: the name of the action the controller falls back on (default: the first action).
        name: the arena's name (default: the file's stem).
        choice_names: names the choices a label alone cannot (an unlabelled command, two commands of one label
            enabled in one state): a mapping ``{line: action name}`` of the commands' lines in the file (a
            command not in it keeps its label), or a callable ``(label or None, lines) -> name or None``
            called for every choice with its commands' lines (several for a synchronised choice). None: every
            command's label names it, and what it cannot name is refused.
    """
    return PrismArena(
        path,
        constants,
        avoid=avoid,
        goal=goal,
        reward=reward,
        max_steps=max_steps,
        fallback=fallback,
        name=name,
        choice_names=choice_names,
    )
