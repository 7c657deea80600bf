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
#: Button cap tops: flat, or domed (the centre rises ``BUTTON_DOME_FRACTION`` of the cap height).
CAP_SHAPES = ("flat", "domed")
#: Lever cross-sections; "default" is the family's own (square for cuboid / cranked, round for
#: cylinder / curved / knob). The paddle families (config_a / config_b) have their own section.
HANDLE_SECTIONS = ("default", "round", "rectangular", "rounded_rectangle")
#: What sits on the panel around the spindle: a round rosette, a tall back plate, or nothing.
HANDLE_BACKINGS = ("rosette", "back_plate", "none")
#: Handle families with a straight or bent bar (every family but the paddles).
BAR_HANDLE_FAMILIES = ("cuboid", "cylinder", "cranked", "curved", "knob")
#: Families the ``varied`` door group draws from (config_b's ungraspable root is its own group).
VARIED_HANDLE_FAMILIES = (*BAR_HANDLE_FAMILIES, "config_a")
CURVE_BEND_DEFAULT = float(np.deg2rad(50.0))  #: bend of the curved lever until the shape fields existed, rad

# Ranges the ``varied`` groups draw from (``sample_varied_*``), inside the allowed ranges below.
VARIED_BUTTON_TRAVEL = (0.008, 0.016)  #: m, and at most the cap height - 6 mm
VARIED_BUTTON_STIFFNESS = (150.0, 600.0)  #: N/m
VARIED_BLOCK_DEPTH = (0.07, 0.14)  #: block x (push direction), m
VARIED_BLOCK_WIDTH_RATIO = (0.6, 2.0)  #: y / x
VARIED_BLOCK_HEIGHT_RATIO = (0.8, 2.0)  #: z / x; z is kept at least x - 2 cm (see sample_block_spec)
VARIED_BLOCK_CHAMFER_PROBABILITY = 0.5
VARIED_BLOCK_CHAMFER = (0.003, 0.007)  #: m, and at most 0.1 x the shortest side
VARIED_CURVE_BEND = (float(np.deg2rad(25.0)), float(np.deg2rad(75.0)))  #: rad
VARIED_CRANK_DROP = (0.25, 0.55)  #: fraction of handle_length
VARIED_CRANK_POSITION = (0.55, 1.0)  #: fraction of handle_length; the grip past it stays >= 3 cm
VARIED_KNOB_RADIUS_RATIO = (0.7, 1.4)  #: knob radius / handle_thickness
VARIED_SECTION_ASPECT = (0.7, 1.6)  #: section height / depth (rectangular, rounded rectangle)
VARIED_PADDLE_THICKNESS = (0.009, 0.018)  #: m
VARIED_PADDLE_HEIGHT = (0.024, 0.045)  #: m


def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and np.isfinite(value)):
        raise ValueError(f"{name}={value!r} must be a finite number in [{lo}, {hi}]")
    if not (lo - 1e-9 <= value <= hi + 1e-9):
        raise ValueError(f"{name}={value!r} is out of range; allowed [{lo}, {hi}]")


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not allowed; choose one of {list(allowed)}")


def _check_flag(name: str, value: bool) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{name}={value!r} must be true or false")


class _Spec:
    """Shared behaviour: range validation from ``RANGES`` / ``CHOICES`` / ``FLAGS``, JSON round
    trip and hashing.

    ``SHAPE_FIELDS`` were added after the shipped variation files were written: ``to_dict``
    leaves each one out while it holds its default, so the JSON, ``spec_hash`` (and hence the
    splits and caches) of every spec that does not use them stay what they were.
    """

    RANGES: ClassVar[dict[str, tuple[float, float]]] = {}
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {}
    FLAGS: ClassVar[tuple[str, ...]] = ()
    SHAPE_FIELDS: ClassVar[tuple[str, ...]] = ()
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
        for name, allowed in self.CHOICES.items():
            _check_choice(f"{type(self).__name__}.{name}", getattr(self, name), allowed)
        for name in self.FLAGS:
            _check_flag(f"{type(self).__name__}.{name}", getattr(self, name))
        self._check()

    def _check(self) -> None:
        """Cross-field checks; subclasses override."""

    def to_dict(self) -> dict[str, Any]:
        data = {"kind": self.kind, **dataclasses.asdict(self)}
        for f in dataclasses.fields(self):
            if f.name in self.SHAPE_FIELDS and data[f.name] == f.default:
                del data[f.name]
        return data

    def is_default(self, name: str) -> bool:
        """Whether the field ``name`` holds its default value."""
        return getattr(self, name) == {f.name: f.default for f in dataclasses.fields(self)}[name]

    def _check_unused_at_default(self, names: tuple[str, ...], reason: str) -> None:
        for name in names:
            if not self.is_default(name):
                raise ValueError(f"{type(self).__name__}.{name}={getattr(self, name)!r} {reason}; leave it at its default")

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
    A return spring of ``spring_stiffness`` holds it up; its top is flat or domed (``cap_shape``).
    """

    box_size: tuple[float, float, float]  #: box extent (x, y, z), m
    button_shape: str  #: "cylinder" or "cuboid"
    button_radius: float  #: cylinder radius or cuboid half-width, m
    button_height: float  #: how far the cap stands above the box top at rest, m
    button_offset: tuple[float, float]  #: (x, y) of the button centre on the box top, m
    travel: float = 0.012  #: press travel, m
    cap_shape: str = "flat"  #: one of CAP_SHAPES
    spring_stiffness: float = 300.0  #: return spring, N/m

    kind: ClassVar[str] = "button"
    # box_size has a range per axis (x, y [0.08, 0.22], z [0.05, 0.15]): checked in _check
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "button_radius": (0.015, 0.035),
        "button_height": (0.015, 0.03),
        "button_offset": (-0.07, 0.07),
        "travel": (0.008, 0.02),
        "spring_stiffness": (100.0, 800.0),
    }
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"cap_shape": CAP_SHAPES}
    SHAPE_FIELDS: ClassVar[tuple[str, ...]] = ("cap_shape", "spring_stiffness")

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


def sample_varied_button_spec(rng: np.random.Generator) -> ButtonSpec:
    """A button of ``sample_button_spec``'s sizes with a drawn cap shape, travel
    (``VARIED_BUTTON_TRAVEL``, at most the cap height - 6 mm) and spring (``VARIED_BUTTON_STIFFNESS``)."""
    base = sample_button_spec(rng)
    travel = rng.uniform(VARIED_BUTTON_TRAVEL[0], min(VARIED_BUTTON_TRAVEL[1], base.button_height - 0.006))
    return dataclasses.replace(
        base,
        travel=round(float(travel), 4),
        cap_shape=str(rng.choice(CAP_SHAPES)),
        spring_stiffness=round(float(rng.uniform(*VARIED_BUTTON_STIFFNESS)), 1),
    )


# --------------------------------------------------------------------------------------------- #
@dataclass(frozen=True)
class BlockSpec(_Spec):
    """A solid cuboid block resting on the table (frame at its centre, axes along its edges),
    optionally with every edge chamfered by ``chamfer`` (then a convex mesh, not a box).

    Mass and friction are fixed for every block (``MASS``, ``STATIC_FRICTION``,
    ``DYNAMIC_FRICTION``) so that only the geometry varies between variations. The aspect of a
    block is its ``size``: the ``varied`` group draws it as ratios (``VARIED_BLOCK_*``).
    """

    size: tuple[float, float, float]  #: full extents (x, y, z), m; x is the push direction
    chamfer: float = 0.0  #: how far each chamfer cuts into the two faces of an edge, m (0: sharp)

    kind: ClassVar[str] = "block"
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {"size": (0.07, 0.16), "chamfer": (0.0, 0.012)}
    SHAPE_FIELDS: ClassVar[tuple[str, ...]] = ("chamfer",)
    MASS: ClassVar[float] = 0.3  #: kg
    STATIC_FRICTION: ClassVar[float] = 2.0
    DYNAMIC_FRICTION: ClassVar[float] = 1.6

    def _check(self) -> None:
        if len(self.size) != 3:
            raise ValueError(f"BlockSpec.size={self.size!r} must have 3 entries (x, y, z)")
        # keep the keypoint rows (at 0.4 of the width from the centre) on the flat faces
        limit = 0.1 * min(self.size)
        if self.chamfer > limit + 1e-9:
            raise ValueError(f"BlockSpec.chamfer={self.chamfer} is too large for size={self.size}; allowed [0.0, {limit:.4f}] (0.1 x the shortest side)")

    def volume(self) -> float:
        """Solid volume, m^3 (the block's density is ``MASS`` / volume)."""
        sx, sy, sz = self.size
        if self.chamfer == 0.0:
            return float(np.prod(self.size))
        c = self.chamfer
        # each edge loses a triangular prism (c^2 / 2 x its full length); the three prisms at a
        # corner overlap there, which gives back 2 c^3 / 3 per corner
        return float(sx * sy * sz - 2 * c * c * (sx + sy + sz) + 16 * c**3 / 3)


def sample_block_spec(rng: np.random.Generator) -> BlockSpec:
    """Sample a block in range. The depth along the push direction (x) is kept at most the
    height + 2 cm: a wide, flat block cannot be tipped by a push without sliding."""
    z = float(rng.uniform(0.07, 0.16))
    x = float(rng.uniform(0.07, min(0.16, z + 0.02)))
    y = float(rng.uniform(0.07, 0.16))
    return BlockSpec(size=(round(x, 4), round(y, 4), round(z, 4)))


def sample_varied_block_spec(rng: np.random.Generator) -> BlockSpec:
    """A block drawn by aspect: depth x in ``VARIED_BLOCK_DEPTH``, width and height as ratios of
    it (``VARIED_BLOCK_WIDTH_RATIO``, ``VARIED_BLOCK_HEIGHT_RATIO``), clipped to the allowed
    sides and with z >= x - 2 cm (as ``sample_block_spec``); half of them chamfered."""
    lo, hi = BlockSpec.RANGES["size"]
    x = float(rng.uniform(*VARIED_BLOCK_DEPTH))
    y = float(np.clip(x * rng.uniform(*VARIED_BLOCK_WIDTH_RATIO), lo, hi))
    z = float(np.clip(x * rng.uniform(*VARIED_BLOCK_HEIGHT_RATIO), max(lo, x - 0.02), hi))
    size = (round(x, 4), round(y, 4), round(z, 4))
    chamfer = 0.0
    if rng.uniform() < VARIED_BLOCK_CHAMFER_PROBABILITY:
        chamfer = round(float(min(rng.uniform(*VARIED_BLOCK_CHAMFER), 0.1 * min(size))), 4)
    return BlockSpec(size=size, chamfer=chamfer)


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

    Shape fields (``SHAPE_FIELDS``; each defaults to the one shape every door had before they
    existed): ``curve_bend`` (curved lever), ``crank_drop`` / ``crank_position`` (cranked
    lever: with the crank short of the tip the lever steps down into a Z and the part past the
    crank is the grip), ``knob_radius_ratio`` / ``knob_smooth_visual`` (knob),
    ``paddle_thickness`` / ``paddle_height`` (config_a / config_b), ``handle_section`` /
    ``section_aspect`` (bar families) and ``handle_backing`` (every family). A family's own
    fields must stay at their defaults on the other families, so that no two specs describe one
    geometry.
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
    curve_bend: float = CURVE_BEND_DEFAULT  #: total bend of the curved lever, rad
    crank_drop: float = 0.35  #: cranked lever: how far it steps down, fraction of handle_length
    crank_position: float = 1.0  #: cranked lever: where it steps down, fraction of handle_length
    knob_radius_ratio: float = 0.9  #: knob radius / handle_thickness
    knob_smooth_visual: bool = False  #: knob: a finely tessellated ball in meshes and previews
    paddle_thickness: float = 0.012  #: config_a / config_b paddle depth along the door normal, m
    paddle_height: float = 0.032  #: config_a / config_b graspable paddle height, m
    handle_section: str = "default"  #: one of HANDLE_SECTIONS (bar families)
    section_aspect: float = 1.0  #: section height (z) / depth (x, = handle_thickness); 1 for round
    handle_backing: str = "rosette"  #: one of HANDLE_BACKINGS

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
        "curve_bend": (0.35, 1.4),
        "crank_drop": (0.2, 0.6),
        "crank_position": (0.5, 1.0),
        "knob_radius_ratio": (0.7, 1.5),
        "paddle_thickness": (0.008, 0.02),
        "paddle_height": (0.022, 0.05),
        "section_aspect": (0.6, 1.8),
    }
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"handle_section": HANDLE_SECTIONS, "handle_backing": HANDLE_BACKINGS}
    FLAGS: ClassVar[tuple[str, ...]] = ("knob_smooth_visual",)
    SHAPE_FIELDS: ClassVar[tuple[str, ...]] = (
        "curve_bend",
        "crank_drop",
        "crank_position",
        "knob_radius_ratio",
        "knob_smooth_visual",
        "paddle_thickness",
        "paddle_height",
        "handle_section",
        "section_aspect",
        "handle_backing",
    )
    #: Shape fields that only one kind of lever uses.
    FAMILY_FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {
        "curved": ("curve_bend",),
        "cranked": ("crank_drop", "crank_position"),
        "knob": ("knob_radius_ratio", "knob_smooth_visual"),
        "paddle": ("paddle_thickness", "paddle_height"),
        "bar": ("handle_section", "section_aspect"),
    }

    def section(self) -> str:
        """The lever's cross-section with "default" resolved: "round", "rectangular" or
        "rounded_rectangle" for bar families, "paddle" for config_a / config_b."""
        if self.handle_family not in BAR_HANDLE_FAMILIES:
            return "paddle"
        if self.handle_section != "default":
            return self.handle_section
        return "rectangular" if self.handle_family in ("cuboid", "cranked") else "round"

    def section_height(self) -> float:
        """Vertical extent of the lever's bar (m): handle_thickness x section_aspect."""
        return self.handle_thickness * self.section_aspect

    def _check(self) -> None:
        _check_choice("DoorSpec.handle_family", self.handle_family, HANDLE_FAMILIES)
        group = {"config_a": "paddle", "config_b": "paddle"}.get(self.handle_family, self.handle_family)
        for owner, names in self.FAMILY_FIELDS.items():
            if owner == "bar":
                if group == "paddle":
                    self._check_unused_at_default(names, f"does not apply to handle_family={self.handle_family!r}")
            elif owner != group:
                self._check_unused_at_default(names, f"only applies to {'config_a / config_b' if owner == 'paddle' else repr(owner)} handles, not {self.handle_family!r}")
        if self.section_aspect != 1.0 and self.handle_section not in ("rectangular", "rounded_rectangle"):
            raise ValueError(
                f"DoorSpec.section_aspect={self.section_aspect} must be 1.0 for handle_section={self.handle_section!r}; "
                "choose handle_section='rectangular' or 'rounded_rectangle' for other aspects"
            )
        if self.handle_family == "cranked" and self.crank_position < 1.0:
            # a Z-shaped lever: the step must clear the bar's height and leave a grip past it
            grip_limit = 1.0 - 0.03 / self.handle_length
            if self.crank_position > grip_limit + 1e-9:
                raise ValueError(
                    f"DoorSpec.crank_position={self.crank_position} leaves less than 3 cm of grip past the crank; "
                    f"allowed [0.5, {grip_limit:.4f}] or 1.0 for handle_length={self.handle_length}"
                )
            min_drop = 1.2 * self.section_height() / self.handle_length
            if self.crank_drop < min_drop - 1e-9:
                raise ValueError(
                    f"DoorSpec.crank_drop={self.crank_drop} is too small for a Z-shaped lever (crank_position < 1); "
                    f"allowed [{min_drop:.4f}, 0.6] (1.2 x the section height over handle_length)"
                )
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


def sample_varied_door_spec(rng: np.random.Generator, family: str) -> DoorSpec:
    """A door of ``sample_door_spec``'s sizes with drawn shape fields (``VARIED_*`` ranges): the
    family's own (bend, crank, knob, paddle), a cross-section and aspect for bar families, and a
    backing (rosette, back plate or none)."""
    base = sample_door_spec(rng, family)
    L = base.handle_length
    shape: dict = {"handle_backing": str(rng.choice(HANDLE_BACKINGS))}
    if family in BAR_HANDLE_FAMILIES:
        section = str(rng.choice(HANDLE_SECTIONS[1:]))
        shape["handle_section"] = section
        if section != "round":
            shape["section_aspect"] = round(float(rng.uniform(*VARIED_SECTION_ASPECT)), 3)
    if family == "curved":
        shape["curve_bend"] = round(float(rng.uniform(*VARIED_CURVE_BEND)), 4)
    elif family == "cranked":
        position = float(rng.uniform(*VARIED_CRANK_POSITION))
        if position > 1.0 - 0.03 / L:  # too little grip past the crank for a Z: an L at the tip
            position = 1.0
        height = base.handle_thickness * shape.get("section_aspect", 1.0)
        low = VARIED_CRANK_DROP[0] if position == 1.0 else max(VARIED_CRANK_DROP[0], 1.25 * height / L)
        shape["crank_position"] = float(np.floor(position * 1000) / 1000)  # rounding up could leave < 3 cm of grip
        shape["crank_drop"] = round(float(rng.uniform(low, max(low, VARIED_CRANK_DROP[1]))), 3)
    elif family == "knob":
        # the ball stays wider than the bar and clear of handle_top (0.8 L along, on the bar's top)
        height = base.handle_thickness * shape.get("section_aspect", 1.0)
        clear = float(np.hypot(0.2 * L, height / 2)) / base.handle_thickness
        low = max(VARIED_KNOB_RADIUS_RATIO[0], 0.65 * height / base.handle_thickness)
        high = max(low, min(VARIED_KNOB_RADIUS_RATIO[1], clear - 0.01))
        shape["knob_radius_ratio"] = float(np.floor(rng.uniform(low, high) * 1000) / 1000)
        shape["knob_smooth_visual"] = True
    elif family in ("config_a", "config_b"):
        shape["paddle_thickness"] = round(float(rng.uniform(*VARIED_PADDLE_THICKNESS)), 4)
        shape["paddle_height"] = round(float(rng.uniform(*VARIED_PADDLE_HEIGHT)), 4)
    return dataclasses.replace(base, **shape)


SPEC_TYPES: dict[str, type[_Spec]] = {"button": ButtonSpec, "block": BlockSpec, "door": DoorSpec}


def spec_from_dict(data: dict[str, Any]) -> ButtonSpec | BlockSpec | DoorSpec:
    """Read any spec from its dict form (dispatching on ``kind``)."""
    if not isinstance(data, dict) or "kind" not in data:
        raise ValueError(f"a spec must be a JSON object with a 'kind' in {sorted(SPEC_TYPES)}, got {data!r}")
    kind = data["kind"]
    if kind not in SPEC_TYPES:
        raise ValueError(f"unknown spec kind {kind!r}; allowed {sorted(SPEC_TYPES)}")
    return SPEC_TYPES[kind].from_dict(data)
