"""Keypoints from dense object descriptors (Dense Object Nets, paper section V-A).

* ``geometry``: back-projection, projection, multi-view correspondences from depth and poses;
* ``capture``: multi-view RGB-D capture from the tasks' own scenes (and rendering the camera);
* ``descriptor_net``: the fully convolutional descriptor network and its checkpoints;
* ``losses``: the pixelwise contrastive loss and its match / non-match sampling;
* ``reference``: reference images and annotated reference pixels stored as data;
* ``descriptor_provider``: ``DescriptorKeypoints``, a keypoint provider for the TAC wrapper;
* ``axes``: world / object candidate axes, and object axes estimated from the point cloud.

Scripts: ``baselines/capture_views.py``, ``baselines/train_descriptors.py``,
``baselines/annotate_reference.py``, ``baselines/bench_keypoints.py``.
"""

from tac_maniskill.keypoints.axes import (
    AXES_METHODS,
    axes_angle_error_deg,
    candidate_axes,
    estimate_axes_from_camera,
    estimate_object_axes,
    world_axes,
)
from tac_maniskill.keypoints.descriptor_net import (
    DescriptorCheckpointError,
    DescriptorNet,
    descriptor_to_rgb,
    load_checkpoint,
    save_checkpoint,
)
from tac_maniskill.keypoints.descriptor_provider import DescriptorKeypoints, KeypointNotFoundError, KeypointResult
from tac_maniskill.keypoints.geometry import (
    Correspondences,
    backproject,
    depth_to_world_points,
    find_correspondences,
    lift_pixels,
    project,
)
from tac_maniskill.keypoints.losses import pixelwise_contrastive_loss, sample_pair_pixels
from tac_maniskill.keypoints.reference import Reference, ReferenceError, load_reference, load_reference_views, save_reference

__all__ = [
    "AXES_METHODS",
    "Correspondences",
    "DescriptorCheckpointError",
    "DescriptorKeypoints",
    "DescriptorNet",
    "KeypointNotFoundError",
    "KeypointResult",
    "Reference",
    "ReferenceError",
    "axes_angle_error_deg",
    "backproject",
    "candidate_axes",
    "depth_to_world_points",
    "descriptor_to_rgb",
    "estimate_axes_from_camera",
    "estimate_object_axes",
    "find_correspondences",
    "lift_pixels",
    "load_checkpoint",
    "load_reference",
    "load_reference_views",
    "save_reference",
    "pixelwise_contrastive_loss",
    "project",
    "sample_pair_pixels",
    "save_checkpoint",
    "world_axes",
]
