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
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=1, out=out, add_view=True))
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=1, out=out, add_view=True))  # twice: listed once
    refs = load_reference_views(out, family="button")
    assert [r.annotation["variation"] for r in refs] == [0, 1]
    assert load_reference(out).more_views == ["views/v1_s0"]
    assert refs[1].names == first.names and not np.array_equal(refs[1].image, first.image)
    assert refs[1].annotation["command"].endswith("--add-view")
    # re-annotating the first reference (another object) keeps the views it lists
    annotate_reference.annotate("button", annotate_reference.Args(family="button", variation=2, out=out))
    again = load_reference(out)
    assert again.annotation["variation"] == 2 and again.more_views == ["views/v1_s0"]
