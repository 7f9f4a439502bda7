"""Third-party learners under the predictive shield: Q-values from a torch network, M from the view.

The predictive shield (:class:`shieldgame.agents.PredictiveShield`)
plans with a learner's ``q_values(states)`` and its sample model ``model``. A
learner trained by another library has neither in that form; these adapters
supply both after training:

* :class:`TorchQAdapter` wraps any torch module that maps a batch of
  observations to Q-values (CleanRL's ``QNetwork``, a hand-written MLP).
* :class:`SB3DQNAdapter` wraps a trained Stable-Baselines3 ``DQN`` (its
  ``q_net``).

Both ask the network on exactly the observations it trained on: the
:class:`shieldgame.encoding.Encoding` of the :class:`shieldgame.ShieldedEnv`
it trained in. M is a copy of the sample model that view recorded while the
learner trained (every real transition). Both are players of the game too
(``act`` is greedy on the Q-values within the action mask, ``observe`` records
the real transition in M: Algorithm 1, line 16), so a trained learner is
deployed with ``play`` exactly like Dyna-Q::

    adapter = SB3DQNAdapter.from_view(dqn, train_view)
    shield = PredictiveShield(SafetyController.for_arena(test), adapter, PredictiveConfig(horizon=1))
    play(shieldgame.env(test), {"learner": adapter, "shield": shield}, episodes=6, seed=0)

``save(path)`` writes one zip file with the network, the encoding and M;
``load`` reads it back (:meth:`TorchQAdapter.load` needs the module to load the
weights into, :meth:`SB3DQNAdapter.load` rebuilds the DQN).

Time: with an encoding that appends the time, ``q_values`` encodes the
states at :attr:`TorchQAdapter.t`, the time step the adapter was last told
(``reset`` sets 0, ``observe`` the outcome's ``t + 1``).
"""

from __future__ import annotations

import copy
import importlib
import io
import json
import zipfile
from os import PathLike
from typing import Any, Mapping

import numpy as np

from shieldgame.agents.base import greedy_action, parse_observation
from shieldgame.protocol import Outcome
from shieldgame.sample_model import SampleModel
from shieldgame.shielded_env import Encoding

__all__ = ["TorchQAdapter", "SB3DQNAdapter"]

_FORMAT = 1


def _require(module: str, extra: str, what: str) -> Any:
    """Import ``module`` or raise a one-line ImportError with the install command."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError:
        raise ImportError(f"{what} needs {module.split('.')[0]}: pip install 'shieldgame[{extra}]'") from None


def _torch() -> Any:
    return _require("torch", "torch", "the torch adapters")


def _view_parts(view: Any) -> tuple[Encoding, SampleModel]:
    encoding, model = getattr(view, "encoding", None), getattr(view, "sample_model", None)
    if not isinstance(encoding, Encoding) or not isinstance(model, SampleModel):
        raise TypeError(
            f"view must be the shieldgame.ShieldedEnv the learner trained in (its encoding and sample_model), "
            f"got {type(view).__name__}"
        )
    return encoding, model


def _check_not_meta(module: Any) -> None:
    """Refuse a module with parameters or buffers on the meta device: it has shapes but no values to answer with."""
    for name, tensor in (*module.named_parameters(), *module.named_buffers()):
        if tensor.is_meta:
            raise ValueError(
                f"the Q-network's {name!r} is on the meta device (shapes only, no values); "
                "load its weights onto a real device first"
            )


def _n_actions(n_actions: Any, encoding: Encoding, model: SampleModel | None) -> int:
    """The adapter's number of actions (default: the model's), checked against the encoding and the model."""
    if n_actions is None:
        if model is None:
            raise ValueError("give the number of actions (n_actions=...) or a sample model to take it from")
        n_actions = model.n_actions
    if isinstance(n_actions, bool) or not isinstance(n_actions, (int, np.integer)) or n_actions < 1:
        raise ValueError(f"n_actions must be a positive integer, got {n_actions!r}")
    if model is not None and (model.n_states, model.n_actions) != (encoding.n_states, int(n_actions)):
        raise ValueError(
            f"the sample model covers ({model.n_states}, {model.n_actions}) (states, actions), "
            f"the encoding and n_actions ({encoding.n_states}, {n_actions})"
        )
    return n_actions


def _reward_scale(reward_scale: Any) -> float:
    """``reward_scale`` as a float, refused unless it is a finite number > 0."""
    scale = float(reward_scale) if isinstance(reward_scale, (int, float, np.integer, np.floating)) else float("nan")
    if not np.isfinite(scale) or scale <= 0 or isinstance(reward_scale, bool):
        raise ValueError(f"reward_scale must be a finite number > 0, got {reward_scale!r}")
    return scale


class TorchQAdapter:
    """A :class:`~shieldgame.protocol.ValueLearner` over a torch module mapping observations to Q-values.

    Args:
        module: a ``torch.nn.Module`` taking a batch of observations (as the
            encoding makes them, as a tensor) and returning (n, A) Q-values.
        encoding: the observation encoding the module was trained on.
        model: the sample model M (copied); ``None`` starts an empty one.
        n_actions: the number of actions (default: the model's).
        reward_scale: the module learned Q * reward_scale; ``q_values`` divides it out.

    Use :meth:`from_view` after training in a :class:`shieldgame.ShieldedEnv`.
    """

    kind = "torch-q"
    #: The predictive shield's settings for a network's values (PredictiveConfig fields), chosen by
    #: ``shieldgame learn --adapters``: a network's Q-values are rough away from the states it
    #: visited, and the paper's K = 3000 random backups on a one-step window left SB3's DQN
    #: shuttling between two cells; the converged planner on a window three steps wider reached the
    #: goal most often over SB3's DQN and a CleanRL-style torch DQN (27 of 48 deployments from the
    #: obstacle arena's starts, the sampler 6: docs/training.md, "Under the predictive shield").
    PREDICTIVE_DEFAULTS: Mapping[str, Any] = {"planner": "converged", "window_margin": 3}

    def __init__(
        self,
        module: Any,
        encoding: Encoding,
        model: SampleModel | None = None,
        *,
        n_actions: int | None = None,
        reward_scale: float = 1.0,
    ) -> None:
        torch = _torch()
        if not isinstance(module, torch.nn.Module):
            raise TypeError(
                f"module must be a torch.nn.Module mapping observations to Q-values, got {type(module).__name__}"
            )
        _check_not_meta(module)
        if not isinstance(encoding, Encoding):
            raise TypeError(f"encoding must be a shieldgame.shielded_env.Encoding, got {type(encoding).__name__}")
        if model is not None and not isinstance(model, SampleModel):
            raise TypeError(f"model must be a SampleModel or None, got {type(model).__name__}")
        n_actions = _n_actions(n_actions, encoding, model)
        scale = _reward_scale(reward_scale)
        self.module = module
        self.encoding = encoding
        self.n_states, self.n_actions = encoding.n_states, int(n_actions)
        self._model = SampleModel(self.n_states, self.n_actions) if model is None else model.copy()
        self.reward_scale = scale
        self.training = False
        #: the time step used for encodings that append the time
        self.t = 0

    @classmethod
    def from_view(cls, module: Any, view: Any, **options: Any) -> "TorchQAdapter":
        """The adapter for ``module`` trained in ``view``: its encoding, and a copy of the model it recorded."""
        encoding, model = _view_parts(view)
        return cls(module, encoding, model, **options)

    def __deepcopy__(self, memo: dict[int, Any]) -> "TorchQAdapter":
        """A deployment copy: its own M and clock, the same (never trained here) network.

        The adapter only reads the network (``q_values`` runs without
        gradients), so copies share it; each deployed run then updates only
        its own sample model (:func:`shieldgame.agents.base.deployment_copy`).
        """
        other = copy.copy(self)
        other._model = self._model.copy()
        memo[id(self)] = other
        return other

    def predictive_config(self, **options: Any) -> Any:
        """The :class:`~shieldgame.agents.PredictiveConfig` for this learner: :attr:`PREDICTIVE_DEFAULTS` and ``options``.

        ``make_shield("predictive", controller, adapter, ...)`` and
        ``make_shielded_env(..., "predictive", learner=adapter)`` use it;
        ``options`` (any PredictiveConfig field) override the defaults.
        """
        from shieldgame.agents import PredictiveConfig

        return PredictiveConfig(**{**self.PREDICTIVE_DEFAULTS, **options})

    # -- ValueLearner ----------------------------------------------------------
    @property
    def model(self) -> SampleModel:
        """The sample model M (the view's recording, then every real transition since)."""
        return self._model

    @property
    def q_table(self) -> None:
        """None: the values come from a network, asked state by state (the protocol's answer for networks)."""
        return None

    def q_values(self, states: int | np.ndarray) -> np.ndarray:
        """Q(s, .) as float64: (A,) for one state, (n, A) for n states (one batched forward pass)."""
        scalar = np.ndim(states) == 0
        obs = self.encoding.encode_batch(states, self.t)
        torch = _torch()
        with torch.no_grad():
            q = self._forward(torch.as_tensor(obs, device=self._device()))
        if not isinstance(q, torch.Tensor):
            raise TypeError(f"the Q-network must return a torch.Tensor of Q-values, got {type(q).__name__}")
        if q.is_meta:
            raise ValueError(
                "the Q-network returned a tensor on the meta device (shapes only, no values); "
                "load its weights onto a real device first"
            )
        q = np.asarray(q.detach().to("cpu").double().numpy()) / self.reward_scale
        n = len(np.atleast_1d(states))
        if q.shape != (n, self.n_actions):
            raise ValueError(
                f"the Q-network returned shape {q.shape} for {n} observations, expected ({n}, {self.n_actions})"
            )
        return q[0] if scalar else q

    def _forward(self, obs: Any) -> Any:
        return self.module(obs)

    def _device(self) -> Any:
        for p in self.module.parameters():
            return p.device
        return "cpu"

    # -- Agent protocol ----------------------------------------------------------
    def reset(self, *, seed: int | None = None) -> None:
        """A new episode starts at t = 0 (greedy: nothing to reseed)."""
        self.t = 0

    def act(self, observation: Mapping[str, Any] | int) -> int:
        """The greedy action within the action mask (ties: up, down, left, right, stop)."""
        state, mask = parse_observation(observation, self.n_actions, self.n_states)
        return greedy_action(self.q_values(state), mask)

    def observe(self, outcome: Outcome) -> None:
        """Record the real transition in M (Algorithm 1, line 16); the network is not trained here."""
        self._model.update(outcome.state, outcome.applied, outcome.reward, outcome.next_state, outcome.terminated)
        self.t = int(outcome.t) + 1

    # -- persistence ------------------------------------------------------------------
    def _meta(self) -> dict[str, Any]:
        return {
            "format": _FORMAT,
            "kind": self.kind,
            "encoding": self.encoding.to_dict(),
            "n_actions": self.n_actions,
            "reward_scale": self.reward_scale,
        }

    def _network_bytes(self) -> tuple[str, bytes]:
        buf = io.BytesIO()
        _torch().save(self.module.state_dict(), buf)
        return "module.pt", buf.getvalue()

    def save(self, path: str | PathLike[str]) -> None:
        """Write the network, the encoding and M to one zip file at ``path``."""
        name, data = self._network_bytes()
        arrays = io.BytesIO()
        np.savez(arrays, **self._model.to_arrays())
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("meta.json", json.dumps(self._meta(), indent=2))
            zf.writestr("model.npz", arrays.getvalue())
            zf.writestr(name, data)

    @staticmethod
    def _read(path: str | PathLike[str], kind: str) -> tuple[dict[str, Any], SampleModel, zipfile.ZipFile]:
        try:
            zf = zipfile.ZipFile(path)
            meta = json.loads(zf.read("meta.json"))
            with np.load(io.BytesIO(zf.read("model.npz"))) as arrays:
                model = SampleModel.from_arrays(
                    arrays["model_next_state"], arrays["model_reward"], arrays["model_terminal"]
                )
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{str(path)!r} is not a saved shieldgame adapter: {exc}") from None
        if not isinstance(meta, dict) or meta.get("kind") != kind or meta.get("format") != _FORMAT:
            raise ValueError(
                f"{str(path)!r} holds a {meta.get('kind')!r} adapter (format {meta.get('format')!r}), "
                f"expected {kind!r} (format {_FORMAT})"
            )
        return meta, model, zf

    @classmethod
    def load(cls, path: str | PathLike[str], module: Any) -> "TorchQAdapter":
        """The adapter saved at ``path``, its weights loaded into ``module`` (built as it was for training)."""
        torch = _torch()
        meta, model, zf = cls._read(path, cls.kind)
        with zf:
            state = torch.load(io.BytesIO(zf.read("module.pt")), weights_only=True)
        module.load_state_dict(state)
        return cls(
            module,
            Encoding.from_dict(meta["encoding"]),
            model,
            n_actions=meta["n_actions"],
            reward_scale=meta["reward_scale"],
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}({type(self.module).__name__}, {self.encoding}, |M|={len(self._model)})"


class SB3DQNAdapter(TorchQAdapter):
    """A trained Stable-Baselines3 ``DQN`` as a ValueLearner: ``q_values`` from its ``q_net``.

    Args:
        dqn: the trained ``stable_baselines3.DQN``; its observation space must
            be the encoding's (the view it trained in).
        encoding, model: as for :class:`TorchQAdapter`.

    SB3 preprocesses observations inside ``q_net`` (one-hot for ``Discrete``
    and ``MultiDiscrete``), so the encoding's raw observations go in as they
    were during training. Q-values are in reward units (no scaling).
    """

    kind = "sb3-dqn"

    def __init__(self, dqn: Any, encoding: Encoding, model: SampleModel | None = None) -> None:
        sb3 = _require("stable_baselines3", "sb3", "SB3DQNAdapter")
        if not isinstance(dqn, sb3.DQN):
            raise TypeError(f"dqn must be a trained stable_baselines3.DQN, got {type(dqn).__name__}")
        if not isinstance(encoding, Encoding):
            raise TypeError(f"encoding must be a shieldgame.shielded_env.Encoding, got {type(encoding).__name__}")
        if dqn.observation_space != encoding.space:
            raise ValueError(
                f"the DQN was trained on observations {dqn.observation_space}, the encoding gives {encoding.space}: "
                "pass the view it trained in"
            )
        self.dqn = dqn
        super().__init__(dqn.q_net, encoding, model, n_actions=int(dqn.action_space.n))

    @classmethod
    def from_view(cls, dqn: Any, view: Any) -> "SB3DQNAdapter":  # type: ignore[override]
        """The adapter for ``dqn`` trained in ``view``: its encoding, and a copy of the model it recorded."""
        encoding, model = _view_parts(view)
        return cls(dqn, encoding, model)

    def _forward(self, obs: Any) -> Any:
        self.dqn.q_net.set_training_mode(False)
        return self.dqn.q_net(obs)

    def _device(self) -> Any:
        return self.dqn.device

    def _network_bytes(self) -> tuple[str, bytes]:
        buf = io.BytesIO()
        self.dqn.save(buf)
        return "dqn.zip", buf.getvalue()

    @classmethod
    def load(cls, path: str | PathLike[str], device: str = "cpu") -> "SB3DQNAdapter":  # type: ignore[override]
        """The adapter saved at ``path``, with its DQN rebuilt (on ``device``)."""
        sb3 = _require("stable_baselines3", "sb3", "SB3DQNAdapter.load")
        meta, model, zf = cls._read(path, cls.kind)
        with zf:
            dqn = sb3.DQN.load(io.BytesIO(zf.read("dqn.zip")), device=device)
        return cls(dqn, Encoding.from_dict(meta["encoding"]), model)
