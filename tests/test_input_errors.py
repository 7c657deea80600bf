"""Bad inputs that used to give a raw traceback or a misleading range: each is an error naming
the bad value and what is allowed."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import tac_maniskill  # noqa: F401  (registers the tasks)
from tac_maniskill import assets as A
from tac_maniskill.assets.__main__ import main as assets_main


def _button(**kw):
    base = dict(box_size=(0.15, 0.15, 0.08), button_shape="cylinder", button_radius=0.02, button_height=0.02,
                button_offset=(0.0, 0.0))
    base.update(kw)
    return A.ButtonSpec(**base)


def test_button_box_size_reports_each_axis_range():
    _button()  # valid
    with pytest.raises(ValueError, match=r"ButtonSpec\.box_size\[2\]=0\.04 is out of range; allowed \[0\.05, 0\.15\]"):
        _button(box_size=(0.15, 0.15, 0.04))
    with pytest.raises(ValueError, match=r"ButtonSpec\.box_size\[2\]=0\.2 is out of range; allowed \[0\.05, 0\.15\]"):
        _button(box_size=(0.15, 0.15, 0.2))
    with pytest.raises(ValueError, match=r"ButtonSpec\.box_size\[0\]=0\.06 is out of range; allowed \[0\.08, 0\.22\]"):
        _button(box_size=(0.06, 0.15, 0.08))
    with pytest.raises(ValueError, match=r"ButtonSpec\.box_size\[1\]=nan must be a finite number in \[0\.08, 0\.22\]"):
        _button(box_size=(0.15, float("nan"), 0.08))
    with pytest.raises(ValueError, match=r"box_size=\(0\.15, 0\.15\) must have 3 entries"):
        _button(box_size=(0.15, 0.15))


@pytest.mark.parametrize("controllers", [42, 3.5, None, {"pos(x_obj)@kp0": 1}])
def test_tac_wrapper_controllers_of_the_wrong_type(controllers):
    from tac_maniskill.wrapper import TACWrapper

    env = gym.make("TAC-ButtonPress-v1", split="test", variation=0)
    with pytest.raises(ValueError, match=rf"controllers={re.escape(repr(controllers))}.*allowed 'manual', 'keypoints', 'keypoints\+axes', a ControllerSet or a list"):
        TACWrapper(env, controllers=controllers)
    env.close()


def _cli(*argv, env=None):
    cmd = [sys.executable, "-m", "tac_maniskill.assets", *argv]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, **(env or {})})


def test_assets_sample_out_is_an_existing_file(tmp_path, capsys):
    target = tmp_path / "taken.txt"
    target.write_text("keep me")
    with pytest.raises(SystemExit) as e:
        assets_main(["sample", "--task", "block_tumble", "--count", "1", "--no-preview", "--out", str(target)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"--out {target} is an existing file, not a folder" in err and "Traceback" not in err
    assert target.read_text() == "keep me"


def test_assets_sample_negative_seed_names_the_flag(capsys):
    with pytest.raises(SystemExit) as e:
        assets_main(["sample", "--task", "block_tumble", "--seed", "-1", "--no-preview"])
    assert e.value.code == 2
    assert "--seed must be a non-negative integer, got -1" in capsys.readouterr().err


def test_unwritable_hull_cache_names_the_variable(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    cache = blocker / "cache"  # a folder under a file: not writable, whoever runs it
    spec = A.sample_door_spec(np.random.default_rng(0), "curved")
    shape = next(s for link in A.generate(spec).links.values() for s in link.shapes if isinstance(s, A.MeshShape))
    with pytest.raises(OSError, match=rf"hull cache {re.escape(str(cache))} cannot be written .*set TAC_MANISKILL_CACHE to a writable folder"):
        A.hull_files(shape.mesh, shape.key, root=cache)
    # the command line says so without a traceback
    proc = _cli("sample", "--task", "door_open", "--family", "curved", "--count", "1", "--no-preview", "--out", str(tmp_path / "out"),
                env={"TAC_MANISKILL_CACHE": str(cache)})
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "set TAC_MANISKILL_CACHE to a writable folder" in proc.stderr and "Traceback" not in proc.stderr
