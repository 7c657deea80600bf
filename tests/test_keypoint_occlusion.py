"""keypoint_occlusion.py: per reset, the fraction of each keypoint part the robot hides from the
task camera; bad arguments name the value."""

from __future__ import annotations

import json

import pytest

import keypoint_occlusion


def test_measures_the_button_cap_with_and_without_the_robot(tmp_path):
    out = tmp_path / "occ.json"
    result = keypoint_occlusion.main(keypoint_occlusion.Args(env_id="TAC-ButtonPress-v1", resets=3, out=out))
    assert json.loads(out.read_text())["parts"] == result["parts"]
    assert list(result["parts"]) == ["button"]
    for row in result["per_reset"]:
        assert 0 < row["alone"]["button"], "the cap is in the camera's view"
        assert row["shown"]["button"] <= row["alone"]["button"], "the robot can only hide pixels"
    part = result["parts"]["button"]
    fractions = [r["shown"]["button"] / r["alone"]["button"] for r in result["per_reset"]]
    assert part["min_visible_fraction"] == pytest.approx(min(fractions))
    assert part["resets_hiding_the_part"] == sum(f == 0 for f in fractions)


@pytest.mark.parametrize("kw, message", [({"split": "val"}, "--split must be train or test, got 'val'"),
                                         ({"resets": 0}, "--resets must be >= 1, got 0")])
def test_bad_arguments_name_the_value(kw, message):
    with pytest.raises(ValueError, match=message):
        keypoint_occlusion.main(keypoint_occlusion.Args(**kw))
