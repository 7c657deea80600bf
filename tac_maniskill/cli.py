"""What the command-line scripts in ``baselines/`` share: the env ids and methods as ``Literal``
types (tyro turns them into choices and names the allowed values when one is wrong), and a tyro
CLI whose defaults are the presets of the task named by ``--env-id`` on the command line (its
budget, priority levels, PPO settings), so ``--help`` shows the numbers a run will use.
"""

from __future__ import annotations

import sys
from typing import Callable, Literal, Sequence, TypeVar

from tac_maniskill.rl.envs import METHODS
from tac_maniskill.tasks import ENV_IDS

__all__ = ["EnvId", "Method", "check_choices", "flag_value", "task_cli"]

#: the registry's env ids (``Literal`` of a tuple: one parameter per id)
EnvId = Literal[ENV_IDS]  # type: ignore[valid-type]
#: the policy methods of :mod:`tac_maniskill.rl.envs`
Method = Literal[METHODS]  # type: ignore[valid-type]

T = TypeVar("T")


def flag_value(argv: Sequence[str], flag: str) -> str | None:
    """The value given to ``flag`` (``--env-id X``, ``--env-id=X`` or tyro's ``--env_id`` spelling)
    in ``argv``, the last one if repeated; None if absent."""
    names = {flag, flag.replace("-", "_").replace("__", "--", 1)}
    value = None
    for k, arg in enumerate(argv):
        name, eq, rest = arg.partition("=")
        if name in names:
            value = rest if eq else (argv[k + 1] if k + 1 < len(argv) else None)
    return value


def check_choices(args) -> None:
    """A ValueError naming the first field of the dataclass ``args`` whose value (or, for a
    list, an item) is not one its ``Literal`` type allows: tyro checks the command line, this
    checks the arguments a Python caller builds."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(type(args))
    for f in dataclasses.fields(args):
        tp, value = hints[f.name], getattr(args, f.name)
        if typing.get_origin(tp) in (list, tuple) and typing.get_origin(typing.get_args(tp)[0]) is Literal:
            choices, values = typing.get_args(typing.get_args(tp)[0]), list(value)
        elif typing.get_origin(tp) is Literal:
            choices, values = typing.get_args(tp), [value]
        else:
            continue
        for v in values:
            if v not in choices:
                raise ValueError(f"{f.name}={v!r}: allowed {list(choices)}")


def task_cli(cls: type[T], preset: Callable[[str], T], argv: Sequence[str] | None = None, description: str | None = None,
             default_env_id: str = ENV_IDS[0]) -> T:
    """``tyro.cli(cls)`` with the defaults ``preset(env_id)`` of the task that ``--env-id`` names in
    ``argv`` (``default_env_id`` when none is named, or when the name is not a task: tyro then
    refuses it, listing the env ids)."""
    import tyro

    argv = list(sys.argv[1:] if argv is None else argv)
    env_id = flag_value(argv, "--env-id")
    return tyro.cli(cls, default=preset(env_id if env_id in ENV_IDS else default_env_id), args=argv, description=description)
