"""bench_keypoints.py --update: merges into a results file only when it was measured the same way."""

from __future__ import annotations

import json

import pytest

import bench_keypoints


def test_update_keeps_other_groups_and_refuses_other_settings(tmp_path):
    out = tmp_path / "bench.json"
    old = {"settings": {"seeds": 2, "variations": 15, "split": "test", "mask": "keypoint_link", "groups": ["TAC-DoorOpen-v1"]},
           "results": {"TAC-DoorOpen-v1": {"within_2cm": 0.9}}}
    out.write_text(json.dumps(old))
    doc = bench_keypoints.main(bench_keypoints.Args(out=out, groups=(), update=True, figures=False))
    assert doc["results"] == old["results"] and doc["settings"]["groups"] == ["TAC-DoorOpen-v1"]
    with pytest.raises(SystemExit, match="mask"):
        bench_keypoints.main(bench_keypoints.Args(out=out, groups=(), update=True, mask="object", figures=False))
    assert json.loads(out.read_text())["results"] == old["results"]  # nothing written
    doc = bench_keypoints.main(bench_keypoints.Args(out=out, groups=(), figures=False))  # without --update: replaced
    assert doc["results"] == {}


def test_checkpoint_and_reference_flags(tmp_path):
    """--checkpoint / --reference: one family's model and reference for the groups measured
    (the shipped door model named explicitly measures what the default does); groups of
    several families are refused before anything runs."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "assets"
    kw = dict(groups=("TAC-DoorOpen-v1",), variations=1, seeds=1, figures=False)
    default = bench_keypoints.main(bench_keypoints.Args(out=tmp_path / "a.json", **kw))
    named = bench_keypoints.main(bench_keypoints.Args(out=tmp_path / "b.json", checkpoint=root / "descriptors" / "door.pt",
                                                      reference=root / "door", **kw))
    a, b = default["results"]["TAC-DoorOpen-v1"], named["results"]["TAC-DoorOpen-v1"]
    assert a["per_keypoint"] == b["per_keypoint"] and named["settings"]["checkpoint"].endswith("door.pt")
    with pytest.raises(SystemExit, match="span the families"):
        bench_keypoints.main(bench_keypoints.Args(out=tmp_path / "c.json", groups=("TAC-DoorOpen-v1", "TAC-ButtonPress-v1"),
                                                  checkpoint=root / "descriptors" / "door.pt", figures=False))
