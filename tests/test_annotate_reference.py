"""annotate_reference.py in its reproducible (projected) mode: a first reference, further views
listed in its more_views, and a re-annotated first reference that keeps them."""

from __future__ import annotations

import numpy as np

import annotate_reference

from tac_maniskill.keypoints.reference import load_reference, load_reference_views


def test_projected_reference_and_added_views(tmp_path):
    out = tmp_path / "button"
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=0, out=out))
    first = load_reference(out, family="button")
    assert first.annotation["mode"] == "projected" and first.more_views == []
    assert all("surface_offset_object" in e for e in first.extra)
    # the part mask: the button cap's pixels (the links the keypoints lie on), each keypoint's pixel among them
    assert first.part_mask is not None and 0 < first.part_mask.sum() < first.part_mask.size
    assert all(first.part_mask[v, u] for u, v in first.pixels)
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=1, out=out, add_view=True))
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=1, out=out, add_view=True))  # twice: listed once
    refs = load_reference_views(out, family="button")
    assert [r.annotation["variation"] for r in refs] == [0, 1]
    assert load_reference(out).more_views == ["views/v1_s0"]
    assert refs[1].names == first.names and not np.array_equal(refs[1].image, first.image)
    assert refs[1].annotation["command"].endswith("--add-view")
    assert load_reference(out).views_combine == "mean"
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=1, out=out, add_view=True, views_combine="nearest"))
    assert load_reference(out).views_combine == "nearest" and load_reference(out).more_views == ["views/v1_s0"]
    # re-annotating the first reference (another object) keeps the views it lists
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=2, out=out))
    again = load_reference(out)
    assert again.annotation["variation"] == 2 and again.more_views == ["views/v1_s0"] and again.views_combine == "nearest"


def test_reference_of_another_variation_group(tmp_path):
    """--handle-family / --variation-group: the reference object comes from that group's train
    split, and the annotation records the env kwargs and the command that made it."""
    import pytest

    from tac_maniskill.assets.variations import load_variations
    from tac_maniskill.keypoints.capture import group_env_kwargs

    out = tmp_path / "button_varied"
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=3, variation_group="varied", out=out))
    ref = load_reference(out, family="button")
    assert ref.annotation["env_kwargs"] == {"variation_group": "varied"}
    assert "--variation-group varied" in ref.annotation["command"] and f"--out {out}" in ref.annotation["command"]
    assert load_variations("button_press", "train", "varied")[3] != load_variations("button_press", "train", "default")[3]
    assert group_env_kwargs("door", handle_family="varied") == {"handle_family": "varied"}
    assert group_env_kwargs("block") is None
    with pytest.raises(ValueError, match=r"--handle-family 'twisted': allowed \['simple', 'complex'"):
        group_env_kwargs("door", handle_family="twisted")
    with pytest.raises(ValueError, match="--handle-family is for the door"):
        group_env_kwargs("block", handle_family="varied")
    with pytest.raises(ValueError, match=r"--variation-group 'huge': allowed \['default', 'varied'\]"):
        group_env_kwargs("block", variation_group="huge")
