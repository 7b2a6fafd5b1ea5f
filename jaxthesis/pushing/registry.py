"""``make_env(name, **overrides)``: the pushing tasks by name."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from jaxthesis.core.config import ConfigError, validate
from jaxthesis.pushing import friction, mass
from jaxthesis.pushing.env import PushEnv

_TASKS: dict[str, tuple[Callable[[], Any], type[PushEnv]]] = {
    "friction": (friction.default_config, friction.VariableFriction),
    "mass": (mass.default_config, mass.VariableMass),
}
ENV_NAMES = tuple(_TASKS)


def get_default_config(name: str) -> Any:
    """The default config of task ``name``.

    Raises:
        ConfigError: for an unknown name, listing the valid ones.
    """
    if name not in _TASKS:
        raise ConfigError(
            f"task: {name!r} is not a pushing task; expected one of "
            f"{', '.join(repr(n) for n in ENV_NAMES)}"
        )
    return _TASKS[name][0]()


def make_env(name: str, *, batch_axis: str | None = None, **overrides: Any) -> PushEnv:
    """Builds task ``name`` with config fields replaced by ``overrides``.

    Args:
        name: one of :data:`ENV_NAMES`.
        batch_axis: the vmap axis name the env's running cost bounds reduce over (see
            ``jaxthesis.pushing.env``); None for unbatched use.
        **overrides: config fields, e.g. ``reward="physics"``, ``configuration=5``.

    Raises:
        ConfigError: naming the unknown task, the unknown field, or the bad value, before
            any model is compiled.
    """
    config = get_default_config(name)
    fields = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ConfigError(
            f"{unknown[0]}: not a field of the {name!r} task; expected one of "
            f"{', '.join(sorted(fields))}"
        )
    config = validate(dataclasses.replace(config, **overrides))
    return _TASKS[name][1](config, batch_axis=batch_axis)
