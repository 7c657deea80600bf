"""The label a training run is filed and reported under (``<method>[-<provider>][-L<n>]...``)."""

from __future__ import annotations

import re
from typing import NamedTuple

from tac_maniskill.rl.envs import DEFAULT_KEYPOINTS, KEYPOINT_METHODS, PRIORITY_LEVELS, check_method


def method_label(method: str, keypoints: str = DEFAULT_KEYPOINTS, env_id: str | None = None, priority_levels: int | None = None,
                 normalize: bool = False, init: bool = False, minibatch_size: int | None = None, demos: bool = False,
                 tag: str | None = None) -> str:
    """The name a run is filed and reported under: the method, with ``-<provider>`` appended
    when a keypoint method uses another provider than the default (e.g.
    ``tac_keypoints_axes-ground_truth``), ``-L<n>`` when a TAC method composes another number
    of priority levels than the task's default (:data:`PRIORITY_LEVELS`), ``-mb<n>`` when PPO
    took minibatches of n samples instead of the paper's split (``train_ppo --minibatch-size``), ``-norm`` for the
    runs of the former ``train_ppo --normalize`` (observations and rewards normalised, now the default), ``-init`` when PPO
    started from another model's weights (``train_ppo --init-from``, e.g. a behaviour clone) and
    ``-demos`` when each PPO update was followed by behaviour cloning on demonstrations
    (``train_ppo --demos``, :mod:`tac_maniskill.rl.ppo_with_demos`); ``+<tag>`` last, a free name for what
    the rest leaves out (``train_ppo --tag``: e.g. the plan a clone was made from)."""
    check_method(method)
    label = method
    if method in KEYPOINT_METHODS and keypoints != DEFAULT_KEYPOINTS:
        label += f"-{keypoints}"
    if method != "ee_space" and priority_levels is not None and env_id is not None and priority_levels != PRIORITY_LEVELS[env_id]:
        label += f"-L{priority_levels}"
    if minibatch_size is not None:
        label += f"-mb{minibatch_size}"
    if normalize:
        label += "-norm"
    if init:
        label += "-init"
    if demos:
        label += "-demos"
    if tag is not None:
        label += f"+{check_tag(tag)}"
    return label


def check_tag(tag: str) -> str:
    """A run tag (``train_ppo --tag``): letters, digits and underscores, at most 40."""
    if not re.fullmatch(r"[A-Za-z0-9_]{1,40}", tag):
        raise ValueError(f"--tag {tag!r}: allowed 1-40 letters, digits or underscores (it names the run's folder)")
    return tag


class MethodLabel(NamedTuple):
    method: str
    keypoints: str
    priority_levels: int | None  #: None: the task's default
    normalize: bool
    init: bool
    minibatch_size: int | None = None  #: None: the paper's split (PPOSettings.n_minibatches)
    demos: bool = False
    tag: str | None = None  #: train_ppo --tag


def parse_method_label(label: str) -> MethodLabel:
    """Inverse of :func:`method_label`; ValueError for an unknown label."""
    label, plus, tag = label.partition("+")
    if plus:
        check_tag(tag)
    method, *parts = label.split("-")
    check_method(method)
    flags = {}
    for flag in ("demos", "init", "norm"):  # the reverse of the order method_label appends them in
        flags[flag] = bool(parts) and parts[-1] == flag
        if flags[flag]:
            parts.pop()
    minibatch = None
    if parts and parts[-1][:2] == "mb" and parts[-1][2:].isdigit():
        minibatch = int(parts.pop()[2:])
    levels = None
    if parts and parts[-1][:1] == "L" and parts[-1][1:].isdigit():
        levels = int(parts.pop()[1:])
        if method == "ee_space":
            raise ValueError(f"{label!r}: ee_space has no priority levels")
    keypoints = "-".join(parts)
    if keypoints and method not in KEYPOINT_METHODS:
        raise ValueError(f"{label!r}: only {list(KEYPOINT_METHODS)} take a keypoint provider suffix")
    return MethodLabel(method, keypoints or (DEFAULT_KEYPOINTS if method in KEYPOINT_METHODS else "ground_truth"), levels,
                       flags["norm"], flags["init"], minibatch, flags["demos"], tag if plus else None)
