"""bc_feature_probe: the input sets it builds, and that it tells an input that carries the
action apart from one that does not."""

from __future__ import annotations

import json

import numpy as np
import pytest

import bc_feature_probe as probe


def _demos(tmp_path, episodes=60, length=20, n=5):
    """Each episode repeats one choice per level, drawn at random; the observation is noise except
    at the first step, which shows the choice: only a memory of the previous action tells it later."""
    rng = np.random.default_rng(0)
    obs, actions, episode = [], [], []
    for e in range(episodes):
        a = rng.integers(0, n, size=2)
        for t in range(length):
            o = rng.normal(size=6).astype(np.float32)
            if t == 0:
                o[:2] = a
            obs.append(o)
            actions.append(a)
            episode.append(e)
    path = tmp_path / "toy.demos.npz"
    np.savez(path, obs=np.array(obs), actions=np.array(actions), episode=np.array(episode), returns=np.zeros(len(obs), np.float32))
    return path


def test_previous_actions_one_hot_within_episodes():
    actions = np.array([[0, 1], [2, 0], [1, 1], [0, 2]])
    episode = np.array([0, 0, 0, 1])
    f = probe.previous_actions(actions, episode, n=3, lags=1)
    assert f.shape == (4, 2 * 3 + 1)
    assert f[0, -1] == 1 and f[0, :-1].sum() == 0  # episode start: no previous action
    assert f[1, 0] == 1 and f[1, 3 + 1] == 1 and f[1].sum() == 2  # step 1 sees step 0's (0, 1)
    assert f[3, -1] == 1  # a new episode starts again
    np.testing.assert_array_equal(probe.episode_time(episode), [0, 1, 2, 0])


def test_the_previous_action_input_fits_what_the_observation_cannot(tmp_path):
    out = probe.main(probe.Args(demos=_demos(tmp_path), features=("obs", "obs+prev1"), fractions=(1.0,), epochs=30,
                                holdout=0.2, out=tmp_path / "probe.json"))
    assert out["features"]["obs+prev1"] > 0.9
    assert out["features"]["obs"] < 0.5
    assert json.loads((tmp_path / "probe.json").read_text())["features"] == out["features"]
    assert out["fractions"]["1.0"]["heldout_accuracy"] == pytest.approx(out["features"]["obs"], abs=0.05)


def test_bad_inputs(tmp_path):
    demos = _demos(tmp_path, episodes=10)
    with pytest.raises(ValueError, match=r"--features 'obs\+prev0': allowed obs, obs\+time or obs\+prev<k>"):
        probe.main(probe.Args(demos=demos, features=("obs+prev0",)))
    with pytest.raises(ValueError, match="--fractions 0.0: allowed 0 < fraction <= 1"):
        probe.main(probe.Args(demos=demos, fractions=(0.0,)))
    with pytest.raises(FileNotFoundError, match="no such file"):
        probe.main(probe.Args(demos=tmp_path / "none.demos.npz"))
