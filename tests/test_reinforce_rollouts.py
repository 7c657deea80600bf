"""REINFORCE rollouts: gradients from per-episode sums equal the batched loss's, the shaping
potentials match the tasks' reward terms, stall stops, and workers in processes agree with the
in-process worker."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import tac_maniskill  # noqa: F401
from tac_maniskill.reinforce.keypoint_net import KeypointNet
from tac_maniskill.reinforce.learned_provider import image_to_input, masked_logits
from tac_maniskill.reinforce.reinforce import BASELINES, ReturnBaseline, gradient_from_sums, log_prob, reinforce_loss
from tac_maniskill.reinforce.rollouts import POTENTIALS, EpisodeSpec, RolloutPool, StallStop, _StallWatch, flat_grad, set_flat_grad


@pytest.mark.parametrize("kind", BASELINES)
def test_gradient_from_per_episode_sums_equals_the_batched_loss_gradient(kind):
    torch.manual_seed(0)
    net = KeypointNet(1)
    params = list(net.parameters())
    n = 5
    rgb = (torch.rand(n, 128, 128, 3) * 255).to(torch.uint8)
    allowed = torch.rand(n, 1024) > 0.5
    cells = torch.stack([torch.nonzero(allowed[i])[i].reshape(1) for i in range(n)])
    returns = torch.tensor([3.0, -1.0, 10.0, 0.5, 2.0], dtype=torch.float64)
    # batched: the loss over all images at once
    b1 = ReturnBaseline(kind)
    if kind == "ema":
        b1(torch.tensor([1.0, 2.0]))  # a moving average that has seen an earlier iteration
    net.zero_grad()
    reinforce_loss(masked_logits(net(image_to_input(rgb)), allowed), cells, returns.float(), b1(returns).float()).backward()
    batched = flat_grad(params).clone()
    # per episode: one backward of log πθ(c_n) each, summed as the workers do
    b2 = ReturnBaseline(kind)
    if kind == "ema":
        b2(torch.tensor([1.0, 2.0]))
    sum_rg = sum_g = 0
    for i in range(n):
        net.zero_grad()
        log_prob(masked_logits(net(image_to_input(rgb[i:i + 1])), allowed[i:i + 1]), cells[i:i + 1])[0].backward()
        g = flat_grad(params).clone()
        sum_rg, sum_g = sum_rg + returns[i].item() * g, sum_g + g
    a, c = b2.affine(returns)
    combined = gradient_from_sums(sum_rg, sum_g, n, a, c)
    # equal up to float32 summation order (batched and per-image convolutions add in other orders)
    assert (combined - batched).norm() <= 1e-4 * batched.norm()
    assert combined.abs().sum() > 0
    set_flat_grad(params, combined)
    assert torch.allclose(flat_grad(params), combined)
    with pytest.raises(ValueError, match="gradient of"):
        set_flat_grad(params, combined[:-1])


def _step_terms(env_id: str, potential_keys: tuple[str, ...], terms: tuple[str, ...]):
    env = gym.make(env_id, obs_mode="state", split="test", variation=0)
    env.reset(seed=0)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    pairs = []
    prev = {k: float(v) for k, v in u.evaluate().items() if k in potential_keys}
    for _ in range(6):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        cur = {k: float(info[k]) for k in potential_keys}
        pairs.append((prev, cur, sum(float(info[f"reward_{t}"]) for t in terms)))
        prev = cur
    env.close()
    return pairs


@pytest.mark.parametrize("env_id,task,keys,terms", [
    ("TAC-DoorOpen-v1", "door_open", ("tcp_to_handle", "handle_angle", "door_angle"), ("distance", "handle", "door")),
    ("TAC-BlockTumble-v1", "block_tumble", ("tcp_to_block", "tumble_angle"), ("distance", "orientation")),
])
def test_shaping_potentials_are_the_tasks_reward_terms(env_id, task, keys, terms):
    for prev, cur, shaped in _step_terms(env_id, keys, terms):
        assert POTENTIALS[task](cur) - POTENTIALS[task](prev) == pytest.approx(shaped, abs=1e-4)


def test_stall_watch_fires_after_patience_steps_without_progress():
    watch = _StallWatch(StallStop(patience=3, min_gain=0.5), lambda i: i["door_angle"])
    seq = [0.0, 1.0, 1.2, 1.4, 1.3]  # +1.0 is progress; +0.2 steps are not
    rewards = [0.0, 0.8, 0.1, 0.0, -0.3]  # each step: its potential change plus -0.2, -0.1, -0.2, -0.2
    fired = [watch.stalled({"door_angle": x}, r) for x, r in zip(seq, rewards)]
    assert fired == [False, False, False, False, True]
    assert watch.rate() == pytest.approx((-0.1 - 0.2 - 0.2) / 3)  # the unshaped reward per step of the last 3
    with pytest.raises(ValueError, match="patience"):
        StallStop(patience=0)
    with pytest.raises(ValueError, match="min_gain"):
        StallStop(min_gain=0.0)


def test_a_distance_gated_stall_fires_only_while_the_hand_is_away_from_the_object():
    """With ``far``: no progress for ``patience`` steps stops the episode only while the TCP is
    farther than ``far`` from the handle (a hand holding the lever against the latch is not stuck)."""
    watch = _StallWatch(StallStop(patience=2, min_gain=0.5, far=0.05), lambda i: i["door_angle"])
    dists = [0.30, 0.30, 0.02, 0.02, 0.10]  # m: away, away, at the handle (stalled, but held), away again
    fired = [watch.stalled({"door_angle": 0.0, "tcp_to_handle": d}) for d in dists]
    assert fired == [False, False, False, False, True]
    anywhere = _StallWatch(StallStop(patience=2, min_gain=0.5), lambda i: i["door_angle"])
    assert [anywhere.stalled({"door_angle": 0.0, "tcp_to_handle": d}) for d in dists] == [False, False, True, True, True]
    with pytest.raises(ValueError, match="far"):
        StallStop(far=-0.1)
    with pytest.raises(ValueError, match="tcp_to_handle or tcp_to_block"):
        _StallWatch(StallStop(patience=1, far=0.05), lambda i: 0.0).stalled({"door_angle": 0.0})


@pytest.fixture(scope="module")
def block_policy():
    from pathlib import Path

    return Path("assets/policies/TAC-BlockTumble-v1_tac_keypoints_axes_single.zip")


def test_worker_processes_give_the_in_process_results_and_gradient(block_policy, tmp_path):
    """Two workers each run a contiguous share; each share is what a fresh in-process worker
    gives for it (an env's later episodes depend on its earlier ones: contact state that a reset
    does not restore), and the gradient sums add up. Each worker logs its own share's
    simulator-level actions, which replay on the bare task (bench_reinforce's floor)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the workers run: the same reduction order in ψθ's backward pass
    try:
        _compare_workers_with_in_process(block_policy, tmp_path)
    finally:
        torch.set_num_threads(threads)


def _compare_workers_with_in_process(block_policy, tmp_path):
    from tac_maniskill.rl.envs import replay_action_log

    torch.manual_seed(0)
    net = KeypointNet(1)
    specs = [EpisodeSpec(seed=7 + e, sample_seed=100 + e) for e in range(2)]
    kw = dict(env_id="TAC-BlockTumble-v1", policy=block_policy, object_cells=True, stall=StallStop(patience=10, min_gain=0.2))
    alone = []
    for spec in specs:
        with RolloutPool(0, **kw) as local:
            alone.append(local.run(net, [spec]))
    with RolloutPool(0, **kw) as local:
        ev = local.run(net, [EpisodeSpec(seed=3, sample_seed=0, split="test", variation=1)], mode="greedy", grad=False)
    with RolloutPool(2, **kw, action_log=str(tmp_path / "actions.npz")) as pool:
        both = pool.run(net, specs)
    assert pool.action_logs == [str(tmp_path / "actions_w0.npz"), str(tmp_path / "actions_w1.npz")]
    for log, spec, e in zip(pool.action_logs, specs, both.episodes):
        assert np.load(log)["reset_seeds"].tolist()[-1] == spec.seed
        wall_s, cpu_s, policy_steps = replay_action_log("TAC-BlockTumble-v1", "tac_keypoints_axes", log)
        assert policy_steps == e["steps"] and wall_s > 0 and cpu_s > 0
    keys = ("seed", "success", "return", "steps", "cell", "stopped_at")
    assert [{k: e[k] for k in keys} for r in alone for e in r.episodes] == [{k: e[k] for k in keys} for e in both.episodes]
    assert np.allclose(alone[0].sum_g + alone[1].sum_g, both.sum_g, atol=1e-6)
    assert np.allclose(alone[0].sum_rg + alone[1].sum_rg, both.sum_rg, atol=1e-5)
    assert np.abs(both.sum_g).sum() > 0 and ev.sum_g is None and ev.episodes[0]["variation"] == 1
    assert "stopped_at" not in ev.episodes[0]  # held-out episodes run to the end
    for e in both.episodes:  # a stopped episode's return is completed with the unshaped reward of the steps it skipped
        if e["stopped_at"] is not None:
            assert e["return"] == pytest.approx(e["return_at_stop"]) and e["steps"] == e["stopped_at"] < 120
            assert e["return_at_stop"] < e["return_full"] or e["return_full"] < 0
    assert set(both.seconds) >= {"psi", "reset", "rebuild", "rollout", "grad"}
    assert both.cpu_seconds > 0 and all(r.cpu_seconds > 0 for r in alone)  # the workers' CPU time, added up by the pool


def test_a_stalled_episode_stops_and_its_return_counts_the_skipped_time(block_policy):
    """A keypoint far off the block (an off-object cell): the policy stalls, the rule stops the
    episode, and the completed return is the full-length one up to the potential's wiggle."""
    from tac_maniskill.reinforce.learned_provider import LearnedKeypoints
    from tac_maniskill.reinforce.rollouts import policy_episode
    from tac_maniskill.rl.envs import make_policy_env
    from stable_baselines3 import PPO

    net = KeypointNet(1)
    with torch.no_grad():
        net.head.bias.fill_(0.0)
        net.head.weight.fill_(0.0)
        net.head.bias[0] = 0.0
    provider = LearnedKeypoints(net, mode="greedy")  # all-equal logits: cell 0, the image's top-left corner (table)
    env = make_policy_env("TAC-BlockTumble-v1", "tac_keypoints_axes", split="test", variation=0, keypoints=provider)
    policy = PPO.load(block_policy, device="cpu")
    r = policy_episode(env, policy, seed=0, sampled=False, stall=StallStop(patience=15, min_gain=0.2),
                       potential=POTENTIALS["block_tumble"], max_steps=120, shadow=True)
    env.close()
    assert not provider.last.on_object[0, 0] and not r["success"] and r["steps"] == 120
    assert r["stopped_at"] is not None and r["stopped_at"] < 120
    assert r["return_at_stop"] == pytest.approx(r["return"], abs=3.0)
