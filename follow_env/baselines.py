"""Controllers behind one interface: what the evaluator, the tuner and the notebooks compare.

A controller is named by a short text, the same on the command line and in Python::

    follow-only              all k(d) = 0: the patent's follow path only (p2 = 0)
    default                  the hand-set curves (configs/curves/default.yaml)
    apf                      Khatib's potential field (follow_env.controller.apf) ...
    apf:eta=0.05,rho0=1.0    ... with its gains (KhatibConfig fields) after the colon
    reference                the privileged follower (follow_env.envs.reference): knows the
                             person's true trail and the pedestrians; a family's ceiling
    reference:gain=2         ... with its gains (ReferenceConfig fields)
    curves:PATH              any curve file, e.g. the tuner's best_curves.yaml
    ppo:PATH                 a follow-train run folder or model (registered by
                             ``tuning.evaluate``: nothing in follow_env imports SB3)
    LABEL=SPEC               any of the above under another name, e.g. tuned=curves:best.yaml

:func:`make_controller` parses it (an unknown kind or a missing file raises ``ConfigError``
with one line naming the choices); an :class:`EvaluatedController` then builds its env and its
policy::

    ctrl = make_controller("apf")
    env = ctrl.make_env("FollowEnv/PersonFollow-v0", {"scenario": "u_trap"})
    policy = ctrl.policy(env)                     # SB3-style predict(obs, ...)
    row = run_episode(env, policy, spec, seed=7)  # follow_env.evaluation

Every kind runs the same patent controller stack (odometry, follow path, obstacle detection on
the same sensors, synthesis, position and wheel loops); only the avoidance offset ``p2``
differs. The curve controllers set the env's curve template (the action reproduces it exactly)
and hold it with :class:`~follow_env.evaluation.ConstantPolicy`. The APF controller is
configuration: ``controller.avoidance.law = "khatib"`` makes module 1003 compute ``p2`` from
Khatib's repulsive gradient instead of the ``k(d)`` curves (the env's curves are all zero with
``d0 = rho0``, so the renderer's ``d0`` circle is the APF's influence distance).
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar

from follow_env.config import ConfigError, merge
from follow_env.controller.apf import KhatibConfig
from follow_env.controller.curves import GainCurves, default_curves
from follow_env.evaluation import ConstantPolicy, Policy

DEFAULT_ENV_ID = "FollowEnv/PersonFollow-v0"

ControllerFactory = Callable[[str | None, dict[str, str], str, str], "EvaluatedController"]
"""``factory(argument, params, label, text) -> EvaluatedController`` (argument: what follows
the colon)."""

CONTROLLERS: dict[str, ControllerFactory] = {}
"""Registry: controller kind -> factory (``ppo`` is added by ``tuning.evaluate``)."""


def register_controller(kind: str, factory: ControllerFactory) -> None:
    """Add (or replace) a controller kind in :data:`CONTROLLERS`."""
    CONTROLLERS[kind] = factory


class EvaluatedController(ABC):
    """One controller to evaluate: how its env is configured and which policy drives it.

    Attributes:
        kind: registry key (``follow-only``, ``default``, ``apf``, ``curves``, ``ppo``).
        label: the name in tables, plots and result files.
        text: the spec text it was made from (workers rebuild it from this).
    """

    kind: ClassVar[str]

    def __init__(self, label: str, text: str) -> None:
        self.label = label
        self.text = text

    def env_kwargs(self, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """``gym.make`` kwargs: ``base`` deep-merged with what this controller needs."""
        return merge(dict(base or {}), {})

    def env_id(self, default: str = DEFAULT_ENV_ID) -> str:
        """The env id to run on (a trained model may pin its own)."""
        return default

    def prepare(self, env: Any) -> None:  # noqa: B027  (a hook; most kinds need nothing)
        """Adjust a freshly made env (default: nothing)."""

    @abstractmethod
    def policy(self, env: Any) -> Policy:
        """The SB3-style predictor that drives ``env`` (made by :meth:`make_env`)."""

    def curves(self) -> GainCurves | None:
        """The fixed gain curves, if this controller has any (for the ``k(d)`` plots)."""
        return None

    def describe(self) -> dict[str, Any]:
        """Plain-data description for result files."""
        return {"kind": self.kind, "label": self.label, "spec": self.text}

    def make_envs(self, env_id: str = DEFAULT_ENV_ID,
                  env_kwargs: Mapping[str, Any] | None = None, num_envs: int = 1) -> Any:
        """The native vector env of ``num_envs`` sub-envs for this controller, autoreset
        disabled (what :func:`follow_env.evaluation.run_episodes` refills from its queue)."""
        import gymnasium as gym

        import follow_env  # noqa: F401  (registers the ids)

        envs = gym.make_vec(self.env_id(env_id), num_envs=num_envs,
                            vectorization_mode="vector_entry_point", autoreset_mode="Disabled",
                            **self.env_kwargs(env_kwargs))
        self.prepare(envs)
        return envs

    def make_env(self, env_id: str = DEFAULT_ENV_ID, env_kwargs: Mapping[str, Any] | None = None,
                 render_mode: str | None = None) -> Any:
        """``gym.make`` the env for this controller (``env_kwargs`` deep-merged, then ours)."""
        import gymnasium as gym

        import follow_env  # noqa: F401  (registers the ids)

        kwargs = self.env_kwargs(env_kwargs)
        if render_mode is not None:
            kwargs["render_mode"] = render_mode
        env = gym.make(self.env_id(env_id), **kwargs)
        self.prepare(env)
        return env


class CurvesController(EvaluatedController):
    """Fixed gain curves held for the whole episode (``follow-only``, ``default``, ``curves:``).

    Args:
        curves: the curves; they become the env's action template, so the constant action
            ``template.to_vector(active)`` reproduces them exactly.
        label, text: see :class:`EvaluatedController`.
        kind: the registry kind it was made as.
    """

    kind = "curves"

    def __init__(self, curves: GainCurves, label: str, text: str, kind: str = "curves") -> None:
        super().__init__(label, text)
        self._curves = curves
        self.kind = kind  # type: ignore[misc]

    def env_kwargs(self, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        kwargs = merge(dict(base or {}), {})
        kwargs["curves"] = self._curves.to_dict()
        return kwargs

    def policy(self, env: Any) -> Policy:
        inner = env.unwrapped
        return ConstantPolicy(inner.template.to_vector(inner.active_curves))

    def curves(self) -> GainCurves:
        return self._curves

    def describe(self) -> dict[str, Any]:
        return super().describe() | {"curves": self._curves.to_dict()}


class APFController(EvaluatedController):
    """Khatib's attractive/repulsive potential field on the patent controller's sensor input.

    Args:
        apf: the gains ``eta``, ``rho0``, ``d_min``, ``max_offset``.
        label, text: see :class:`EvaluatedController`.
    """

    kind = "apf"

    def __init__(self, apf: KhatibConfig, label: str, text: str) -> None:
        super().__init__(label, text)
        self.apf = apf

    def zero_curves(self) -> GainCurves:
        """All-zero curves on ``[d_min, rho0]`` (the env's template: no patent field)."""
        zeros = GainCurves.zeros(default_curves())
        width = min(zeros.vanish_width, self.apf.rho0 - self.apf.d_min)
        return dataclasses.replace(zeros, d0=self.apf.rho0, d_min=self.apf.d_min,
                                   vanish_width=width)

    def env_kwargs(self, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The env with the controller's avoidance law set to ``khatib`` (configuration: the
        rest of the patent controller is untouched) and all-zero curves as its template."""
        kwargs = merge(dict(base or {}), {"controller": {"avoidance": {
            "law": "khatib", "khatib": dataclasses.asdict(self.apf)}}})
        kwargs["curves"] = self.zero_curves().to_dict()
        return kwargs

    def policy(self, env: Any) -> Policy:
        inner = env.unwrapped
        return ConstantPolicy(inner.template.to_vector(inner.active_curves))

    def describe(self) -> dict[str, Any]:
        return super().describe() | {"apf": dataclasses.asdict(self.apf)}


class ReferenceController(EvaluatedController):
    """The privileged reference driver (``driver: reference``): not a controller a robot
    could run, the ceiling a family allows (:mod:`follow_env.envs.reference`).

    Args:
        gains: :class:`~follow_env.envs.reference.ReferenceConfig` fields to override.
        label, text: see :class:`EvaluatedController`.
    """

    kind = "reference"

    def __init__(self, gains: dict[str, float], label: str, text: str) -> None:
        super().__init__(label, text)
        self.gains = gains

    def env_kwargs(self, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        return merge(dict(base or {}), {"driver": "reference", "reference": self.gains})

    def policy(self, env: Any) -> Policy:
        inner = env.unwrapped
        return ConstantPolicy(inner.template.to_vector(inner.active_curves))

    def describe(self) -> dict[str, Any]:
        return super().describe() | {"reference": dict(self.gains)}


# ----------------------------------------------------------------- factories
def _no_argument(kind: str, argument: str | None, params: dict[str, str]) -> None:
    if argument or params:
        raise ConfigError(f"controller {kind!r}: takes no argument, got "
                          f"{argument or ','.join(f'{k}={v}' for k, v in params.items())!r}")


def _follow_only(argument: str | None, params: dict[str, str], label: str,
                 text: str) -> EvaluatedController:
    _no_argument("follow-only", argument, params)
    return CurvesController(GainCurves.zeros(default_curves()), label, text, kind="follow-only")


def _default(argument: str | None, params: dict[str, str], label: str,
             text: str) -> EvaluatedController:
    _no_argument("default", argument, params)
    return CurvesController(default_curves(), label, text, kind="default")


def load_curve_file(path: str | Path) -> GainCurves:
    """Read a curve file; a missing file raises ``ConfigError`` naming it."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"curves: file not found: {path}")
    return GainCurves.from_yaml(path)


def _curves(argument: str | None, params: dict[str, str], label: str,
            text: str) -> EvaluatedController:
    if not argument:
        raise ConfigError("controller 'curves': give the curve file, e.g. curves:best_curves.yaml")
    if params:
        raise ConfigError(f"controller 'curves': unexpected parameters {sorted(params)}")
    return CurvesController(load_curve_file(argument), label, text)


def _float_param(key: str, value: str, kind: str = "apf") -> float:
    try:
        number = float(value)
    except ValueError:
        raise ConfigError(f"{kind}.{key}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ConfigError(f"{kind}.{key}: must be finite, got {value!r}")
    return number


def _gains(kind: str, fields: type, argument: str | None,
           params: dict[str, str]) -> dict[str, float]:
    """``KEY=VALUE`` gains of a controller spec, checked against the dataclass ``fields``
    (a stray argument or an unknown key raises ``ConfigError`` naming the choices)."""
    if argument:
        raise ConfigError(f"controller {kind!r}: expected KEY=VALUE gains after the colon, got "
                          f"{argument!r}")
    allowed = [f.name for f in dataclasses.fields(fields)]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ConfigError(f"{kind}.{unknown[0]}: unknown gain; choose from {allowed}")
    return {key: _float_param(key, value, kind) for key, value in params.items()}


def _apf(argument: str | None, params: dict[str, str], label: str,
         text: str) -> EvaluatedController:
    return APFController(KhatibConfig(**_gains("apf", KhatibConfig, argument, params)),
                         label, text)


def _reference(argument: str | None, params: dict[str, str], label: str,
               text: str) -> EvaluatedController:
    from follow_env.envs.reference import ReferenceConfig  # the env layer, imported on use

    gains = _gains("reference", ReferenceConfig, argument, params)
    ReferenceConfig(**gains)  # bad values fail here, naming the field
    return ReferenceController(gains, label, text)


register_controller("follow-only", _follow_only)
register_controller("default", _default)
register_controller("apf", _apf)
register_controller("curves", _curves)
register_controller("reference", _reference)


# -------------------------------------------------------------------- parsing
def _default_label(kind: str, argument: str | None, params: dict[str, str]) -> str:
    if kind == "curves" and argument:
        return Path(argument).stem
    if kind == "ppo" and argument:
        path = Path(argument.rstrip("/"))
        if path.name == "best":  # RUN/best
            return f"ppo:{path.parent.name}/best"
        if path.parent.name == "checkpoints":  # RUN/checkpoints/step_N
            return f"ppo:{path.parent.parent.name}/{path.name}"
        return f"ppo:{path.stem}"
    if params:
        return f"{kind}:" + ",".join(f"{k}={v}" for k, v in params.items())
    return kind


def split_spec(text: str) -> tuple[str, str, str | None, dict[str, str]]:
    """``"[LABEL=]KIND[:ARG|:K=V,...]"`` -> ``(label, kind, argument, params)``.

    Raises:
        ConfigError: empty text or an unknown kind (the message lists the kinds).
    """
    text = text.strip()
    if not text:
        raise ConfigError(f"controller: empty name; choose from {sorted(CONTROLLERS)}")
    label = None
    head = text.split(":", 1)[0]
    if "=" in head:
        label, text = (part.strip() for part in text.split("=", 1))
        if not label:
            raise ConfigError(f"controller {text!r}: empty label before '='")
    kind, _, rest = text.partition(":")
    kind = kind.strip()
    if kind not in CONTROLLERS:
        hint = "; ppo needs `import tuning.evaluate`" if kind == "ppo" else ""
        raise ConfigError(f"controller: unknown kind {kind!r}; choose from "
                          f"{sorted(CONTROLLERS)} (e.g. curves:PATH){hint}")
    argument: str | None = None
    params: dict[str, str] = {}
    if rest:
        parts = [p.strip() for p in rest.split(",")]
        if all("=" in p for p in parts):
            for p in parts:
                key, _, value = p.partition("=")
                params[key.strip()] = value.strip()
        else:
            argument = rest.strip()
    return label or _default_label(kind, argument, params), kind, argument, params


def make_controller(text: str) -> EvaluatedController:
    """Build the controller named by ``text`` (see the module docstring for the syntax).

    Raises:
        ConfigError: unknown kind, bad parameters or a missing file; one line naming it.
    """
    label, kind, argument, params = split_spec(text)
    return CONTROLLERS[kind](argument, params, label, text.strip())


def split_list(text: str) -> list[str]:
    """Split a comma-separated controller list; ``K=V`` pieces stay with the item before
    (``"apf:eta=0.05,rho0=1,default"`` -> ``["apf:eta=0.05,rho0=1", "default"]``)."""
    items: list[str] = []
    for piece in (p.strip() for p in text.split(",")):
        if not piece:
            continue
        head = piece.split(":", 1)[0]
        value = head.split("=", 1)[1] if "=" in head else ""
        is_param = ("=" in head and ":" not in piece and items
                    and value.split(":", 1)[0] not in CONTROLLERS)
        if is_param:
            items[-1] = f"{items[-1]},{piece}"
        else:
            items.append(piece)
    return items


def make_controllers(texts: str | list[str]) -> list[EvaluatedController]:
    """Build several controllers; labels must be unique (``LABEL=SPEC`` renames one)."""
    items = split_list(texts if isinstance(texts, str) else ",".join(texts))
    if not items:
        raise ConfigError(f"controllers: name at least one of {sorted(CONTROLLERS)}")
    controllers = [make_controller(item) for item in items]
    labels = [c.label for c in controllers]
    for label in labels:
        if labels.count(label) > 1:
            raise ConfigError(f"controllers: label {label!r} used twice; rename one with "
                              f"LABEL=SPEC, e.g. tuned={label}")
    return controllers


__all__ = [
    "CONTROLLERS",
    "DEFAULT_ENV_ID",
    "APFController",
    "CurvesController",
    "EvaluatedController",
    "load_curve_file",
    "make_controller",
    "make_controllers",
    "register_controller",
    "split_list",
    "split_spec",
]
