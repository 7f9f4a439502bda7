"""Checkpoint files of the tabular learners (:meth:`DynaQ.save` / :meth:`DynaQ.load`): .npz with JSON metadata.

Arrays: the Q-table, the sample model, and the training state (the planning
list's first-seen order and the PRNG state) that makes a file resumable,
plus the training script's learning curves (``curve_<name>``). The file
format itself (version, atomic write, corruption checks) is
:mod:`shieldgame.agents.checkpoint`.
"""

from __future__ import annotations

import math
from os import PathLike
from typing import Any, Mapping

import numpy as np

from shieldgame.agents import checkpoint
from shieldgame.arenas.base import arena_name_of, sizes_of
from shieldgame.sample_model import SampleModel

_MODEL_KEYS = ("model_next_state", "model_reward", "model_terminal")


def save(
    learner: Any,
    path: str | PathLike[str],
    *,
    progress: Mapping[str, Any] | None = None,
    curves: Mapping[str, np.ndarray] | None = None,
) -> None:
    """Write ``learner`` (a DynaQ) to ``path``; see :meth:`DynaQ.save`."""
    arrays = {
        "q": learner.q,
        **learner._model.to_arrays(),
        "planning_pairs": learner._pairs[: int(learner._n_pairs[0])].copy(),
        "rng_state": learner._rng.copy(),
    }
    for name, values in (curves or {}).items():
        arrays[f"curve_{name}"] = np.asarray(values)
    extra = {"env_steps": learner.env_steps, "updates": learner.updates, "trained_phase": learner.trained_phase}
    if progress is not None:
        extra["progress"] = dict(progress)
    checkpoint.save_npz(
        path,
        kind=learner.kind,
        arena_name=learner.arena_name,
        config=learner.config.to_dict(),
        arrays=arrays,
        extra=extra,
    )


def load(
    cls: type, config_type: type, path: str | PathLike[str], *, arena: Any = None, arena_name: str | None = None
) -> Any:
    """A ``cls`` learner (DynaQ or a subclass) with a ``config_type`` config read from ``path``; see :meth:`DynaQ.load`."""
    expected_shape = None
    if arena is not None:
        expected_shape = sizes_of(arena)
        arena_name = arena_name or arena_name_of(arena)

    def check_shapes(shapes: Mapping[str, tuple[int, ...]]) -> None:
        _check_declared_shapes(path, shapes, expected_shape)

    meta, arrays = checkpoint.load_npz(
        path, kind=cls.kind, arena_name=arena_name, required=("q", *_MODEL_KEYS), check_shapes=check_shapes
    )
    q = arrays["q"]
    checkpoint.check_shape(path, "q", q.shape, expected_shape)
    for key in _MODEL_KEYS:
        checkpoint.check_shape(path, key, arrays[key].shape, q.shape)
    extra = meta.get("extra", {})
    learner = _learner_from(cls, config_type, path, meta, arrays)
    learner.q[:] = q
    learner.env_steps = int(extra.get("env_steps", 0))
    learner.updates = int(extra.get("updates", 0))
    learner.trained_phase = extra.get("trained_phase")
    learner.resume_state = None
    if "planning_pairs" in arrays or "rng_state" in arrays:
        _restore_training_state(learner, path, arrays.get("planning_pairs"), arrays.get("rng_state"))
        curves = {k[len("curve_") :]: v for k, v in arrays.items() if k.startswith("curve_")}
        learner.resume_state = {"progress": extra.get("progress"), "curves": curves}
    else:
        learner._sync_pairs()
    return learner


def _check_declared_shapes(path: Any, shapes: Mapping[str, tuple[int, ...]], expected_shape: Any) -> None:
    """The declared shapes, before anything is decompressed: a small file may declare huge arrays."""
    q_shape = shapes["q"]
    checkpoint.check_shape(path, "q", q_shape, expected_shape)
    for key in _MODEL_KEYS:
        checkpoint.check_shape(path, key, shapes[key], q_shape)
    for key, shape in shapes.items():
        if key == "rng_state":
            checkpoint.check_shape(path, key, shape, (1,))
        elif key == "planning_pairs" and (len(shape) != 1 or shape[0] > math.prod(q_shape)):
            raise checkpoint.CheckpointError(
                f"{path}: planning_pairs has shape {shape}, expected at most {math.prod(q_shape)} pair codes"
            )
        elif key.startswith("curve_") and len(shape) != 1:
            raise checkpoint.CheckpointError(f"{path}: {key} has shape {shape}, expected a 1-d learning curve")


def _learner_from(
    cls: type, config_type: type, path: Any, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
) -> Any:
    """A fresh learner of the file's config, sizes and sample model; the file's faults as CheckpointError."""
    q = arrays["q"]
    extra = meta.get("extra", {})
    try:
        config = config_type.from_dict(checkpoint.config_of_file(meta["config"]))
        learner = cls(q.shape[0], q.shape[1], config, arena_name=meta.get("arena_name"))
        model = SampleModel.from_arrays(*(arrays[key] for key in _MODEL_KEYS))
        if not isinstance(extra, Mapping):
            raise ValueError(f"metadata 'extra' must be a mapping, got {type(extra).__name__}")
    except (KeyError, TypeError, ValueError) as err:
        raise checkpoint.CheckpointError(f"{path}: invalid checkpoint contents: {err}") from err
    learner._model = model
    return learner


def _restore_training_state(learner: Any, path: Any, pairs: np.ndarray | None, rng_state: np.ndarray | None) -> None:
    """The planning list's order and the PRNG state from the file, checked against the model."""
    if pairs is None or rng_state is None:
        raise checkpoint.CheckpointError(
            f"{path}: checkpoint has only part of the training state (planning_pairs and rng_state)"
        )
    if rng_state.shape != (1,) or rng_state.dtype != np.uint64:
        raise checkpoint.CheckpointError(
            f"{path}: rng_state must be one uint64, got {rng_state.dtype} {rng_state.shape}"
        )
    n_codes = learner.n_states * learner.n_actions
    codes = np.asarray(pairs)
    known = np.flatnonzero((learner._model.next_state >= 0).ravel())
    if (
        codes.ndim != 1
        or not np.issubdtype(codes.dtype, np.integer)
        or len(codes) > n_codes
        or not np.array_equal(np.sort(codes), known)
    ):
        raise checkpoint.CheckpointError(
            f"{path}: planning_pairs must list each observed (state, action) pair of the model once "
            f"({len(known)} pairs), got {codes.dtype} {codes.shape}"
        )
    learner._pairs[:] = 0
    learner._pairs[: len(codes)] = codes
    learner._n_pairs[0] = len(codes)
    learner._rng[:] = rng_state
