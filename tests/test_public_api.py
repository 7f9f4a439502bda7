"""The public face: each package's ``__all__`` names exist, are documented and are exported by one package only;
every name the previous release exported is still public or a deprecated alias that warns and is the same object.

Documented means: a class or function has a docstring of its own (a
dataclass's generated signature does not count); a constant has a ``#:``
comment directly above its assignment in the module that defines it (the
convention Sphinx's autodoc reads). A name withdrawn from a package's top
warns (``DeprecationWarning`` naming the import to use) on every access and
is the object of its new home for one release; the changelog lists it.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
import warnings
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("shieldgame", "shieldgame.agents", "shieldgame.arenas")

#: each package's ``__all__`` in release 0.1.0, the previous public face (101 names)
PREVIOUS = {
    "shieldgame": (
        "Controller",
        "SafetyModel",
        "SafetySpec",
        "SampleModel",
        "PreconditionError",
        "SafetyController",
        "ProbabilisticController",
        "AGENTS",
        "LEARNER",
        "SHIELD",
        "Agent",
        "Outcome",
        "StepRecord",
        "ValueLearner",
        "play",
        "Trace",
        "EpisodeSummary",
        "env",
        "raw_env",
        "ModelArena",
        "ShieldedEnv",
        "JointController",
        "CentralizedController",
        "FactoredController",
        "multi_env",
        "raw_multi_env",
        "play_multi",
    ),
    "shieldgame.agents": (
        "ACTION_NAMES",
        "UP",
        "DOWN",
        "LEFT",
        "RIGHT",
        "STOP",
        "Agent",
        "Outcome",
        "ValueLearner",
        "deployment_copy",
        "greedy_action",
        "DynaQ",
        "DynaQConfig",
        "QLearning",
        "QNetwork",
        "QNetworkConfig",
        "RandomAgent",
        "AdversarialAgent",
        "KeyboardAgent",
        "PassThroughShield",
        "FallbackShield",
        "PredictiveShield",
        "PredictiveConfig",
        "TorchQAdapter",
        "SB3DQNAdapter",
        "make_learner",
        "make_shield",
        "learner_names",
        "shield_names",
        "make_shielded_env",
    ),
    "shieldgame.arenas": (
        "SafetyRelevant",
        "transition_probabilities",
        "GridArena",
        "GridLayout",
        "TabularDynamics",
        "StepResult",
        "tabular_dynamics_of",
        "greedy_rollout",
        "action_names_of",
        "fallback_action_of",
        "UP",
        "DOWN",
        "LEFT",
        "RIGHT",
        "STOP",
        "ACTION_NAMES",
        "MOVES",
        "LEGEND",
        "DEFAULT_MAX_STEPS",
        "STEP_REWARD",
        "GOAL_REWARD",
        "COLLISION_REWARD",
        "PHASES",
        "MAPS_DIR",
        "make",
        "names",
        "phases",
        "map_path",
        "from_map",
        "load_map",
        "parse_map",
        "register_arena",
        "gym_id",
        "paper_to_cell",
        "cell_to_paper",
        "optimal_steps",
        "optimal_path",
        "MultiGridArena",
        "MultiLayout",
        "parse_multi_map",
        "random_multi_map",
        "MULTI_MAPS_DIR",
        "multi_names",
        "make_multi",
    ),
}


def _homes(package: str, home: str, names: str) -> dict[str, str]:
    return {f"{package}.{name}": home for name in names.split()}


#: withdrawn ``package.name`` -> the module to import it from now (the alias warns for one release)
WITHDRAWN = {
    **_homes("shieldgame", "shieldgame.protocol", "AGENTS LEARNER SHIELD ValueLearner"),
    **_homes("shieldgame", "shieldgame.sample_model", "SampleModel"),
    **_homes("shieldgame", "shieldgame.episode_loop", "Trace EpisodeSummary"),
    **_homes("shieldgame", "shieldgame.joint_controller", "JointController CentralizedController FactoredController"),
    **_homes("shieldgame", "shieldgame.multi_game", "raw_multi_env"),
    **_homes("shieldgame", "shieldgame.model_arena", "ModelArena"),
    **_homes("shieldgame.agents", "shieldgame.arenas", "UP DOWN LEFT RIGHT STOP"),
    **_homes("shieldgame.agents", "shieldgame.arenas.base", "ACTION_NAMES"),
    **_homes("shieldgame.agents", "shieldgame", "Agent Outcome"),
    **_homes("shieldgame.agents", "shieldgame.protocol", "ValueLearner"),
    **_homes("shieldgame.agents", "shieldgame.agents.base", "deployment_copy greedy_action"),
    **_homes("shieldgame.agents", "shieldgame.agents.dyna_q", "QLearning"),
    **_homes("shieldgame.agents", "shieldgame.agents.simple", "AdversarialAgent KeyboardAgent"),
    **_homes("shieldgame.agents", "shieldgame.agents.registry", "learner_names shield_names"),
    **_homes("shieldgame.agents", "shieldgame.agents.adapters", "TorchQAdapter SB3DQNAdapter"),
    **_homes(
        "shieldgame.arenas",
        "shieldgame.arenas.base",
        "ACTION_NAMES MOVES transition_probabilities action_names_of fallback_action_of",
    ),
    **_homes(
        "shieldgame.arenas",
        "shieldgame.arenas.dynamics",
        "TabularDynamics StepResult tabular_dynamics_of greedy_rollout DEFAULT_MAX_STEPS STEP_REWARD "
        "GOAL_REWARD COLLISION_REWARD",
    ),
    **_homes("shieldgame.arenas", "shieldgame.arenas.layout", "GridLayout LEGEND"),
    **_homes("shieldgame.arenas", "shieldgame.arenas.map_format", "parse_map"),
    **_homes("shieldgame.arenas", "shieldgame.arenas.paths", "optimal_steps optimal_path"),
    **_homes("shieldgame.arenas", "shieldgame.arenas.multi", "MultiLayout parse_multi_map random_multi_map"),
    **_homes("shieldgame.arenas", "shieldgame.arenas.catalog", "PHASES MAPS_DIR MULTI_MAPS_DIR phases map_path gym_id"),
}

PUBLIC = [(package, name) for package in PACKAGES for name in importlib.import_module(package).__all__]


def _get(package: str, name: str) -> object:
    """``package.name``, failing on any warning (a public name must not be a deprecated alias)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return getattr(importlib.import_module(package), name)


def _module_of(module: ModuleType, name: str) -> ModuleType:
    """The module whose source assigns ``name``, following ``from ... import`` and a lazy ``_LAZY`` table."""
    tree = ast.parse(inspect.getsource(module))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(name in _targets(t) for t in node.targets):
            return module
        if isinstance(node, ast.AnnAssign) and name in _targets(node.target):
            return module
        if isinstance(node, ast.ImportFrom) and any((a.asname or a.name) == name for a in node.names):
            source = node.module or ""
            if node.level:  # ``from .base import UP`` in a package's __init__
                package = module.__name__ if hasattr(module, "__path__") else module.__name__.rpartition(".")[0]
                parts = package.split(".")
                source = ".".join([*parts[: len(parts) - node.level + 1], *([node.module] if node.module else [])])
            return _module_of(importlib.import_module(source), name)
    lazy = getattr(module, "_LAZY", {})
    if name in lazy:
        return _module_of(importlib.import_module(lazy[name]), name)
    raise AssertionError(f"{module.__name__} neither assigns nor imports {name!r}")


def _targets(target: ast.expr) -> list[str]:
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, (ast.Tuple, ast.List)):
        return [n for t in target.elts for n in _targets(t)]
    return []


def _has_doc_comment(module: ModuleType, name: str) -> bool:
    """Whether the assignment of ``name`` in ``module`` has a ``#:`` comment on the line above it."""
    lines = inspect.getsource(module).splitlines()
    for node in ast.parse("\n".join(lines)).body:
        targets = (
            node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        )
        if any(name in _targets(t) for t in targets):
            return node.lineno >= 2 and lines[node.lineno - 2].lstrip().startswith("#:")
    return False


@pytest.mark.parametrize(("package", "name"), PUBLIC)
def test_a_public_name_exists_and_is_documented(package: str, name: str) -> None:
    value = _get(package, name)
    if inspect.isclass(value) or inspect.isroutine(value):
        doc = value.__dict__.get("__doc__") if inspect.isclass(value) else value.__doc__
        assert doc and doc.strip(), f"{package}.{name} has no docstring"
        assert not doc.startswith(f"{name}("), f"{package}.{name} has only the dataclass's generated signature"
    else:
        home = _module_of(importlib.import_module(package), name)
        assert _has_doc_comment(home, name), f"{package}.{name} (a constant) has no '#:' comment in {home.__name__}"


def test_each_public_name_is_exported_by_one_package_once() -> None:
    seen: dict[str, str] = {}
    for package in PACKAGES:
        names = importlib.import_module(package).__all__
        assert len(names) == len(set(names)), f"{package}.__all__ lists a name twice"
        for name in names:
            assert name not in seen, f"{name} is in both {seen[name]}.__all__ and {package}.__all__"
            seen[name] = package
    assert len(seen) <= 60  # the public face's budget across the three packages


@pytest.mark.parametrize("package", PACKAGES)
def test_a_star_import_brings_the_public_names_without_a_warning(package: str) -> None:
    namespace: dict[str, object] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        exec(f"from {package} import *", namespace)  # noqa: S102
    assert set(namespace) - {"__builtins__"} == set(importlib.import_module(package).__all__)


@pytest.mark.parametrize(("package", "name"), [(p, n) for p, names in PREVIOUS.items() for n in names])
def test_a_name_of_the_previous_release_is_public_or_withdrawn_with_an_alias(package: str, name: str) -> None:
    public = name in importlib.import_module(package).__all__
    assert public != (f"{package}.{name}" in WITHDRAWN), f"{package}.{name} is neither public nor withdrawn, or both"


@pytest.mark.parametrize(("old", "home"), WITHDRAWN.items())
def test_a_withdrawn_name_warns_on_every_access_and_is_the_object_of_its_new_home(old: str, home: str) -> None:
    package, _, name = old.rpartition(".")
    module = importlib.import_module(package)
    assert name not in module.__all__ and name not in dir(module)
    with pytest.warns(DeprecationWarning, match=rf"^{re.escape(old)} is deprecated .*; use {re.escape(home)}\.{name}$"):
        value = getattr(module, name)
    assert value is _get(home, name)  # the new import is not itself deprecated
    with pytest.warns(DeprecationWarning, match=rf"use {re.escape(home)}\.{name}$"):
        again = getattr(module, name)  # every access warns: the alias is not cached in the package
    assert again is value


def test_a_from_import_of_a_withdrawn_name_warns_at_the_importing_line() -> None:
    with pytest.warns(DeprecationWarning, match="use shieldgame.protocol.LEARNER") as record:
        from shieldgame import LEARNER
    with pytest.warns(DeprecationWarning, match="use shieldgame.arenas.paths.optimal_steps") as more:
        from shieldgame.arenas import optimal_steps
    assert LEARNER == "learner" and callable(optimal_steps)
    assert {w.filename for w in [*record, *more]} == {__file__}


def test_an_unknown_name_is_still_an_attribute_error() -> None:
    for package in PACKAGES:
        with pytest.raises(AttributeError, match=rf"module '{package}' has no attribute 'no_such_name'"):
            _ = importlib.import_module(package).no_such_name


def test_the_changelog_lists_each_withdrawn_name_with_its_new_home() -> None:
    """The changelog's table rows ``| `package` | `name`, ... | `home` |`` are the withdrawn names, no more."""
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    listed: dict[str, str] = {}
    for package, names, home in re.findall(
        r"^\| `(shieldgame[\w.]*)` \| (`.+`) \| `(shieldgame[\w.]*)` \|$", text, re.M
    ):
        for name in re.findall(r"`(\w+)`", names):
            listed[f"{package}.{name}"] = home
    assert listed == WITHDRAWN
