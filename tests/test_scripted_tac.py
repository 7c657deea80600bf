"""The scripted TAC (Keypoints+Axes) solvers succeed through TACWrapper on a few test variations.

Two variations per task. For the door, variation 0 loses its grip while pulling and re-takes
the lever (exercising the whole phase machine) and variation 1 opens in one go. For the block,
the script only tumbles blocks whose near face the TCP can get behind and whose proportions
let a push at the top edge tip them (5 of the 15 test variations, see the solver's report):
9 and 12 are two of those.
"""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "baselines"))
from scripted_tac import Args, main  # noqa: E402

CASES = {
    "TAC-ButtonPress-v1": [0, 1],
    "TAC-BlockTumble-v1": [2, 9],  # 2: deeper than tall, the hard kind
    "TAC-DoorOpen-v1": [0, 1],
}


@pytest.mark.parametrize("env_id", list(CASES))
def test_scripted_solver_succeeds(env_id, tmp_path):
    out = tmp_path / "result.json"
    result = main(Args(env_id=env_id, split="test", out=out, variations=CASES[env_id]))
    saved = json.loads(out.read_text())
    assert saved["env_id"] == env_id and saved["controllers"] == "keypoints+axes"
    assert [r["variation"] for r in saved["results"]] == CASES[env_id]
    for r in saved["results"]:
        assert r["success"], r
        assert 0 < r["steps"] <= r["control_steps"] <= 2 * r["steps"]
    assert result["success_rate"] == saved["success_rate"] == 1.0


def test_video_is_written(tmp_path):
    result = main(Args(env_id="TAC-ButtonPress-v1", out=tmp_path / "r.json", video_dir=tmp_path / "videos", video_size=128, variations=[10]))
    video = tmp_path / "videos" / "TAC-ButtonPress-v1_test_10.mp4"
    assert video.exists() and video.stat().st_size > 1000
    assert result["results"][0]["video"] == str(video)
