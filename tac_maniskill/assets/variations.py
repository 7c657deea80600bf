"""Train / test variation splits stored as data under ``assets/variations/<task>.json``.

File format::

    {"task": "door_open", "seed": 0,
     "groups": {"simple": {"train": [<spec dict>, ...], "test": [<spec dict>, ...]}, ...}}

Button press and block tumble have the groups ``default`` (sizes only) and ``varied``. The
door has the groups ``simple`` (cuboid and cylinder handles: what the policies train on),
``complex`` (cranked, curved, knob: never used in training), ``config_a``, ``config_b`` and
``varied``. A ``varied`` group draws the shape fields too (``specs.sample_varied_*``: lever
sections, bends, cranks, knobs, paddles and backings; button caps, travel and springs; block
aspects and chamfers). Each group's test split holds ``TEST_SIZE`` variations, disjoint from
its train split (checked on load).

The groups that existed first share one generator per task, drawn in the order of
``TASK_GROUPS`` (as the shipped files were made); every group in ``OWN_STREAM_GROUPS`` has its
own (``sample_rng(seed, task, group)``), so adding one leaves the others unchanged.
``make_splits`` regenerates the files deterministically (``python -m tac_maniskill.assets splits``).
"""

from __future__ import annotations

import json
import os
import zlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from tac_maniskill.assets import specs as S

TASKS = ("button_press", "block_tumble", "door_open")
SPLITS = ("train", "test")
TEST_SIZE = 15
TRAIN_SIZE = 100
DOOR_GROUPS = {
    "simple": S.SIMPLE_HANDLE_FAMILIES,
    "complex": S.COMPLEX_HANDLE_FAMILIES,
    "config_a": ("config_a",),
    "config_b": ("config_b",),
    "varied": S.VARIED_HANDLE_FAMILIES,
}
TASK_GROUPS = {"button_press": ("default", "varied"), "block_tumble": ("default", "varied"), "door_open": tuple(DOOR_GROUPS)}
#: Groups drawn from a generator of their own (see the module docstring).
OWN_STREAM_GROUPS = ("varied",)
SPLIT_SEED = 20210530


def assets_dir() -> Path:
    """The data folder shipped with the repository (override with ``$TAC_MANISKILL_ASSETS``)."""
    env = os.environ.get("TAC_MANISKILL_ASSETS")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "assets"


def sample_rng(seed: int, *names: str) -> np.random.Generator:
    """A generator for ``seed`` with its own stream for each tuple of ``names`` (e.g. a task and
    a handle family): stable across runs and processes (CRC-32 of each name)."""
    return np.random.default_rng([seed, *(zlib.crc32(name.encode()) for name in names)])


def _check_choice(name: str, value, allowed) -> None:
    if value not in allowed:
        raise ValueError(f"unknown {name} {value!r}; allowed {list(allowed)}")


def _sampler(task: str, group: str):
    varied = group == "varied"
    if task == "button_press":
        return S.sample_varied_button_spec if varied else S.sample_button_spec
    if task == "block_tumble":
        return S.sample_varied_block_spec if varied else S.sample_block_spec
    families = DOOR_GROUPS[group]
    sample_door = S.sample_varied_door_spec if varied else S.sample_door_spec
    return lambda rng: sample_door(rng, str(rng.choice(families)))


def make_splits(task: str, seed: int = SPLIT_SEED, train_size: int = TRAIN_SIZE, test_size: int = TEST_SIZE) -> dict:
    """Sample disjoint train and test splits for every group of a task."""
    _check_choice("task", task, TASKS)
    shared = np.random.default_rng([seed, TASKS.index(task)])
    groups = {}
    for group in TASK_GROUPS[task]:
        rng = sample_rng(seed, task, group) if group in OWN_STREAM_GROUPS else shared
        sample = _sampler(task, group)
        seen, out = set(), {"train": [], "test": []}
        for split, size in (("test", test_size), ("train", train_size)):
            while len(out[split]) < size:
                spec = sample(rng)
                if spec.spec_hash() in seen:
                    continue
                seen.add(spec.spec_hash())
                out[split].append(spec.to_dict())
        groups[group] = out
    return {"task": task, "seed": seed, "groups": groups}


def write_splits(folder: Path | None = None) -> list[Path]:
    folder = Path(folder) if folder is not None else assets_dir() / "variations"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for task in TASKS:
        path = folder / f"{task}.json"
        path.write_text(json.dumps(make_splits(task), indent=1) + "\n")
        paths.append(path)
    _load_file.cache_clear()
    return paths


@lru_cache(maxsize=None)
def _load_file(path: str) -> dict[str, dict[str, tuple]]:
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"variation file {p} is missing; regenerate it with `python -m tac_maniskill.assets splits`") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"variation file {p} is not valid JSON: {e}") from None
    if not isinstance(data, dict) or not isinstance(data.get("groups"), dict):
        raise ValueError(f"variation file {p} must be an object with a 'groups' mapping")
    task = p.stem
    if data.get("task", task) != task:
        raise ValueError(f"variation file {p} says task {data.get('task')!r}; expected {task!r}")
    kind = {"button_press": "button", "block_tumble": "block", "door_open": "door"}.get(task)
    groups = {}
    for group, splits in data["groups"].items():
        if not isinstance(splits, dict) or set(splits) != set(SPLITS):
            raise ValueError(f"variation file {p}: group {group!r} must have exactly the splits {list(SPLITS)}")
        parsed = {}
        for split in SPLITS:
            entries = splits[split]
            if not isinstance(entries, list) or not entries:
                raise ValueError(f"variation file {p}: {group}/{split} must be a non-empty list of specs")
            out = []
            for i, entry in enumerate(entries):
                try:
                    out.append(S.spec_from_dict(entry))
                except (ValueError, TypeError) as e:
                    raise ValueError(f"variation file {p}: {group}/{split}[{i}] is malformed: {e}") from None
            if kind is not None and any(spec.kind != kind for spec in out):
                raise ValueError(f"variation file {p}: {group}/{split} holds specs that are not of kind {kind!r}")
            if len({spec.spec_hash() for spec in out}) != len(out):
                raise ValueError(f"variation file {p}: {group}/{split} lists the same spec twice")
            parsed[split] = tuple(out)
        overlap = {s.spec_hash() for s in parsed["train"]} & {s.spec_hash() for s in parsed["test"]}
        if overlap:
            raise ValueError(f"variation file {p}: group {group!r} has {len(overlap)} specs in both train and test")
        groups[group] = parsed
    return groups


def load_variations(task: str, split: str, group: str = "default") -> tuple:
    """The specs of one split of one group (validated; cached per process)."""
    _check_choice("task", task, TASKS)
    _check_choice("split", split, SPLITS)
    _check_choice(f"variation group for {task}", group, TASK_GROUPS[task])
    groups = _load_file(str(assets_dir() / "variations" / f"{task}.json"))
    if group not in groups:
        raise ValueError(f"variation group {group!r} is missing from the {task} variation file; it has {sorted(groups)}")
    return groups[group][split]
