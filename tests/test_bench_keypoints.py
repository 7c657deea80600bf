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
