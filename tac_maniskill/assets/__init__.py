"""Procedurally generated objects for the task pack: specs, geometry generators, the coacd hull
cache and the train / test variation splits.

Everything here is simulator independent (numpy + trimesh; coacd is imported only when a hull
is built), so it is cheap to import in tools and tests. Lengths are in metres.

Typical use::

    from tac_maniskill import assets
    spec = assets.load_variations("door_open", "test", "complex")[0]
    geometry = assets.generate(spec)  # ObjectGeometry: links, keypoints, axes link

``python -m tac_maniskill.assets --help`` writes meshes, keypoints and previews to disk.
"""

from __future__ import annotations

from tac_maniskill.assets.block import block_geometry, block_keypoint_names
from tac_maniskill.assets.button import button_geometry, button_joint_origin
from tac_maniskill.assets.door import door_geometry, handle_pivot
from tac_maniskill.assets.hulls import cache_root, hull_files
from tac_maniskill.assets.shapes import (
    BoxShape,
    CylinderShape,
    LinkGeometry,
    MeshShape,
    ObjectGeometry,
    Shape,
    SphereShape,
    link_to_trimesh,
    shape_to_trimesh,
)
from tac_maniskill.assets.specs import (
    BAR_HANDLE_FAMILIES,
    BUTTON_SHAPES,
    CAP_SHAPES,
    COMPLEX_HANDLE_FAMILIES,
    HANDLE_BACKINGS,
    HANDLE_FAMILIES,
    HANDLE_SECTIONS,
    SIMPLE_HANDLE_FAMILIES,
    SPEC_TYPES,
    BlockSpec,
    ButtonSpec,
    DoorSpec,
    sample_block_spec,
    sample_button_spec,
    sample_door_spec,
    sample_varied_block_spec,
    sample_varied_button_spec,
    sample_varied_door_spec,
    spec_from_dict,
)
from tac_maniskill.assets.variations import (
    DOOR_GROUPS,
    SPLITS,
    TASK_GROUPS,
    TASKS,
    load_variations,
    make_splits,
    write_splits,
)

Spec = ButtonSpec | BlockSpec | DoorSpec

#: The spec type each task's objects are described by.
TASK_SPECS: dict[str, type] = {"button_press": ButtonSpec, "block_tumble": BlockSpec, "door_open": DoorSpec}

_GENERATORS = {ButtonSpec: button_geometry, BlockSpec: block_geometry, DoorSpec: door_geometry}


def generate(spec: Spec) -> ObjectGeometry:
    """The geometry of any spec (dispatching on its type). Each link's shapes and keypoints are
    in that link's frame; see the generator modules for where the link frames are."""
    try:
        generator = _GENERATORS[type(spec)]
    except KeyError:
        allowed = [t.__name__ for t in _GENERATORS]
        raise TypeError(f"generate() needs one of {allowed}, got {type(spec).__name__}") from None
    return generator(spec)


__all__ = [
    "BAR_HANDLE_FAMILIES",
    "BUTTON_SHAPES",
    "CAP_SHAPES",
    "COMPLEX_HANDLE_FAMILIES",
    "DOOR_GROUPS",
    "HANDLE_BACKINGS",
    "HANDLE_FAMILIES",
    "HANDLE_SECTIONS",
    "SIMPLE_HANDLE_FAMILIES",
    "SPEC_TYPES",
    "SPLITS",
    "TASKS",
    "TASK_GROUPS",
    "TASK_SPECS",
    "BlockSpec",
    "BoxShape",
    "ButtonSpec",
    "CylinderShape",
    "DoorSpec",
    "LinkGeometry",
    "MeshShape",
    "ObjectGeometry",
    "Shape",
    "Spec",
    "SphereShape",
    "block_geometry",
    "block_keypoint_names",
    "button_geometry",
    "button_joint_origin",
    "cache_root",
    "door_geometry",
    "generate",
    "handle_pivot",
    "hull_files",
    "link_to_trimesh",
    "load_variations",
    "make_splits",
    "sample_block_spec",
    "sample_button_spec",
    "sample_door_spec",
    "sample_varied_block_spec",
    "sample_varied_button_spec",
    "sample_varied_door_spec",
    "shape_to_trimesh",
    "spec_from_dict",
    "write_splits",
]
