"""Validated dataclass specs for the procedurally generated objects.

Every length is in metres, every angle in radians. A spec is plain data: it can be written to
and read from JSON (``to_dict`` / ``from_dict``), hashed (``spec_hash``) to key on-disk caches,
and sampled from its documented ranges (``sample_*``). Out-of-range values raise a ``ValueError``
that names the field and its allowed range.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

# --------------------------------------------------------------------------------------------- #
# Allowed ranges (inclusive). Sampling for the splits draws uniformly inside these ranges.
# --------------------------------------------------------------------------------------------- #
BUTTON_SHAPES = ("cylinder", "cuboid")
HANDLE_FAMILIES = ("cuboid", "cylinder", "cranked", "curved", "knob", "config_a", "config_b")
#: The "complex" group: handle shapes never used for training.
COMPLEX_HANDLE_FAMILIES = ("cranked", "curved", "knob")
#: Families the training split of the door is drawn from.
SIMPLE_HANDLE_FAMILIES = ("cuboid", "cylinder")


def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and np.isfinite(value)):
        raise ValueError(f"{name}={value!r} must be a finite number in [{lo}, {hi}]")
    if not (lo - 1e-9 <= value <= hi + 1e-9):
        raise ValueError(f"{name}={value!r} is out of range; allowed [{lo}, {hi}]")


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not allowed; choose one of {list(allowed)}")


class _Spec:
    """Shared behaviour: range validation from ``RANGES``, JSON round trip and hashing."""

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {}
    kind: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):  # JSON gives lists; keep specs hashable
                object.__setattr__(self, f.name, tuple(value))
            elif str(f.type).startswith("tuple") and not isinstance(value, tuple):
                raise ValueError(f"{type(self).__name__}.{f.name}={value!r} must be a list of numbers")
        for name, (lo, hi) in self.RANGES.items():
            value = getattr(self, name)
            if isinstance(value, tuple):
                for i, v in enumerate(value):
                    _check_range(f"{type(self).__name__}.{name}[{i}]", v, lo, hi)
            else:
                _check_range(f"{type(self).__name__}.{name}", value, lo, hi)
        self._check()

    def _check(self) -> None:
        """Cross-field checks; subclasses override."""

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **dataclasses.asdict(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        if not isinstance(data, dict):
            raise ValueError(f"{cls.__name__} spec must be a JSON object, got {type(data).__name__}")
        data = dict(data)
        kind = data.pop("kind", cls.kind)
        if kind != cls.kind:
            raise ValueError(f"spec kind {kind!r} does not match {cls.__name__} (expected {cls.kind!r})")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}; allowed {sorted(names)}")
        missing = {f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING} - set(data)
        if missing:
            raise ValueError(f"{cls.__name__} spec is missing fields {sorted(missing)}")
        return cls(**data)

    def spec_hash(self) -> str:
        """Stable short hash of the spec (keys the hull cache)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------------- #
@dataclass(frozen=True)
class ButtonSpec(_Spec):
    """A push button on a prismatic joint on top of a box.

    The box stands on the table; its frame is at the centre of its footprint on the table, x
    toward the far side (away from the robot), z up. The button sits on the box top at
    ``button_offset`` (x, y) from the top centre and travels ``travel`` downward when pressed.
    """

    box_size: tuple[float, float, float]  #: box extent (x, y, z), m
    button_shape: str  #: "cylinder" or "cuboid"
    button_radius: float  #: cylinder radius or cuboid half-width, m
    button_height: float  #: how far the cap stands above the box top at rest, m
    button_offset: tuple[float, float]  #: (x, y) of the button centre on the box top, m
    travel: float = 0.012  #: press travel, m

    kind: ClassVar[str] = "button"
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "box_size": (0.05, 0.22),
        "button_radius": (0.015, 0.035),
        "button_height": (0.015, 0.03),
        "button_offset": (-0.07, 0.07),
        "travel": (0.008, 0.02),
    }

    def _check(self) -> None:
        if len(self.box_size) != 3:
            raise ValueError(f"ButtonSpec.box_size={self.box_size!r} must have 3 entries (x, y, z)")
        if len(self.button_offset) != 2:
            raise ValueError(f"ButtonSpec.button_offset={self.button_offset!r} must have 2 entries (x, y)")
        _check_choice("ButtonSpec.button_shape", self.button_shape, BUTTON_SHAPES)
        for i in range(2):
            _check_range(f"ButtonSpec.box_size[{i}]", self.box_size[i], 0.08, 0.22)
        _check_range("ButtonSpec.box_size[2]", self.box_size[2], 0.05, 0.15)
        margin = 0.005
        for i, axis in enumerate("xy"):
            limit = self.box_size[i] / 2 - self.button_radius - margin
            if abs(self.button_offset[i]) > limit + 1e-9:
                raise ValueError(
                    f"ButtonSpec.button_offset[{i}]={self.button_offset[i]!r} puts the button off the box top; "
                    f"allowed [{-limit:.4f}, {limit:.4f}] for box_size[{i}]={self.box_size[i]} and button_radius={self.button_radius}"
                )
        if self.travel >= self.button_height:
            raise ValueError(f"ButtonSpec.travel={self.travel} must be below button_height={self.button_height}")


def sample_button_spec(rng: np.random.Generator) -> ButtonSpec:
    box = (rng.uniform(0.10, 0.20), rng.uniform(0.10, 0.20), rng.uniform(0.05, 0.12))
    radius = float(rng.uniform(0.015, 0.03))
    limits = [box[i] / 2 - radius - 0.01 for i in range(2)]
    offset = tuple(float(rng.uniform(-lim, lim)) for lim in limits)
    return ButtonSpec(
        box_size=tuple(round(float(v), 4) for v in box),
        button_shape=str(rng.choice(BUTTON_SHAPES)),
        button_radius=round(radius, 4),
        button_height=round(float(rng.uniform(0.018, 0.03)), 4),
        button_offset=tuple(round(v, 4) for v in offset),
    )


# --------------------------------------------------------------------------------------------- #
@dataclass(frozen=True)
class BlockSpec(_Spec):
    """A solid cuboid block resting on the table (frame at its centre, axes along its edges).

    Mass and friction are fixed for every block (``MASS``, ``STATIC_FRICTION``,
    ``DYNAMIC_FRICTION``) so that only the geometry varies between variations.
    """

    size: tuple[float, float, float]  #: full extents (x, y, z), m; x is the push direction

    kind: ClassVar[str] = "block"
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {"size": (0.07, 0.16)}
    MASS: ClassVar[float] = 0.3  #: kg
    STATIC_FRICTION: ClassVar[float] = 2.0
    DYNAMIC_FRICTION: ClassVar[float] = 1.6

    def _check(self) -> None:
        if len(self.size) != 3:
            raise ValueError(f"BlockSpec.size={self.size!r} must have 3 entries (x, y, z)")


def sample_block_spec(rng: np.random.Generator) -> BlockSpec:
    """Sample a block in range. The depth along the push direction (x) is kept at most the
    height + 2 cm: a wide, flat block cannot be tipped by a push without sliding."""
    z = float(rng.uniform(0.07, 0.16))
    x = float(rng.uniform(0.07, min(0.16, z + 0.02)))
    y = float(rng.uniform(0.07, 0.16))
    return BlockSpec(size=(round(x, 4), round(y, 4), round(z, 4)))


# --------------------------------------------------------------------------------------------- #
@dataclass(frozen=True)
class DoorSpec(_Spec):
    """A door on a vertical hinge with a latched lever handle.

    Door frame: origin on the hinge line at table height, x along the door normal pointing away
    from the robot, z up; the closed panel spans y in [-panel_width, 0] (the hinge is at the
    panel's +y edge). The handle pivot sits ``handle_edge_offset`` in from the free edge at
    ``handle_height`` above the table; the lever points from the pivot toward the hinge (+y).
    The handle frame is at the pivot on the lever's axis, ``handle_standoff`` in front of the
    panel, with the door frame's axes when the handle is at rest.
    """

    handle_family: str  #: one of HANDLE_FAMILIES
    handle_length: float  #: lever length from pivot to tip, m
    handle_thickness: float  #: lever cross-section (cuboid side / cylinder diameter), m
    handle_height: float  #: pivot height above the table, m
    handle_edge_offset: float  #: pivot distance from the panel's free edge, m
    handle_standoff: float = 0.05  #: lever axis distance in front of the panel, m
    panel_width: float = 0.45  #: m
    panel_height: float = 0.65  #: m
    panel_thickness: float = 0.03  #: m

    kind: ClassVar[str] = "door"
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "handle_length": (0.08, 0.15),
        "handle_thickness": (0.015, 0.03),
        "handle_height": (0.25, 0.45),
        "handle_edge_offset": (0.05, 0.09),
        "handle_standoff": (0.04, 0.07),
        "panel_width": (0.35, 0.55),
        "panel_height": (0.5, 0.75),
        "panel_thickness": (0.02, 0.05),
    }

    def _check(self) -> None:
        _check_choice("DoorSpec.handle_family", self.handle_family, HANDLE_FAMILIES)
        if self.handle_height + 0.05 > self.panel_height:
            raise ValueError(
                f"DoorSpec.handle_height={self.handle_height} must be at least 0.05 below panel_height={self.panel_height}"
            )
        if self.handle_edge_offset + self.handle_length + 0.02 > self.panel_width:
            raise ValueError(
                f"DoorSpec.handle_length={self.handle_length} + handle_edge_offset={self.handle_edge_offset} "
                f"must fit inside panel_width={self.panel_width} minus 0.02"
            )


def sample_door_spec(rng: np.random.Generator, family: str) -> DoorSpec:
    _check_choice("handle_family", family, HANDLE_FAMILIES)
    return DoorSpec(
        handle_family=family,
        handle_length=round(float(rng.uniform(0.09, 0.14)), 4),
        handle_thickness=round(float(rng.uniform(0.016, 0.026)), 4),
        handle_height=round(float(rng.uniform(0.28, 0.40)), 4),
        handle_edge_offset=round(float(rng.uniform(0.05, 0.08)), 4),
        handle_standoff=round(float(rng.uniform(0.045, 0.06)), 4),
        panel_width=round(float(rng.uniform(0.40, 0.50)), 4),
    )


SPEC_TYPES: dict[str, type[_Spec]] = {"button": ButtonSpec, "block": BlockSpec, "door": DoorSpec}


def spec_from_dict(data: dict[str, Any]) -> ButtonSpec | BlockSpec | DoorSpec:
    """Read any spec from its dict form (dispatching on ``kind``)."""
    if not isinstance(data, dict) or "kind" not in data:
        raise ValueError(f"a spec must be a JSON object with a 'kind' in {sorted(SPEC_TYPES)}, got {data!r}")
    kind = data["kind"]
    if kind not in SPEC_TYPES:
        raise ValueError(f"unknown spec kind {kind!r}; allowed {sorted(SPEC_TYPES)}")
    return SPEC_TYPES[kind].from_dict(data)
