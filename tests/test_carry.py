"""tac_maniskill.rl.carry: a compact resume point gives the checkpoint back in its dtypes, within
half-width rounding of its floats, with its counts (Adam's step) exact."""

from __future__ import annotations

import pytest
import torch

from tac_maniskill.rl.carry import MIN_NARROWED, compact_checkpoint, expand_checkpoint, read_compact, write_compact


def _checkpoint(steps: int = 300):
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(64, 256), torch.nn.ReLU(), torch.nn.Linear(256, 4))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[200, 1000], gamma=0.3)
    for _ in range(steps):
        opt.zero_grad()
        net(torch.randn(8, 64)).pow(2).mean().backward()
        opt.step()
        sched.step()
    return net, opt, sched, {"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                             "baseline": {"kind": "ema", "value": 1.5}, "iteration": steps}


def test_compact_round_trip_keeps_dtypes_counts_and_the_schedule(tmp_path):
    net, opt, sched, ckpt = _checkpoint()
    full = tmp_path / "latest.pt"
    torch.save(ckpt, full)
    write_compact(full, tmp_path / "latest.carry.pt")
    compact = torch.load(tmp_path / "latest.carry.pt", weights_only=False)
    narrowed = compact["checkpoint"]["net"]["0.weight"]
    assert narrowed["__carried_tensor__"].dtype == torch.float16 and narrowed["dtype"] == "float32"
    assert compact["checkpoint"]["opt"]["state"][0]["exp_avg_sq"]["__carried_tensor__"].dtype == torch.bfloat16
    assert (tmp_path / "latest.carry.pt").stat().st_size < 0.6 * full.stat().st_size
    write_compact(full, tmp_path / "again.carry.pt")  # the same checkpoint, the same bytes (no new blob per save)
    assert (tmp_path / "again.carry.pt").read_bytes() == (tmp_path / "latest.carry.pt").read_bytes()

    read_compact(tmp_path / "latest.carry.pt", tmp_path / "back.pt")
    back = torch.load(tmp_path / "back.pt", weights_only=False)
    for k, v in ckpt["net"].items():
        assert back["net"][k].dtype == v.dtype
        assert torch.allclose(back["net"][k], v, rtol=1e-3, atol=1e-4), k
    for i, s in ckpt["opt"]["state"].items():
        assert float(back["opt"]["state"][i]["step"]) == 300.0
        for m in ("exp_avg", "exp_avg_sq"):
            assert back["opt"]["state"][i][m].dtype == torch.float32
            assert torch.allclose(back["opt"]["state"][i][m], s[m], rtol=1e-2, atol=1e-12), (i, m)
    assert back["sched"] == ckpt["sched"] and back["baseline"] == ckpt["baseline"] and back["iteration"] == 300

    net2, opt2, sched2, _ = _checkpoint(steps=0)
    net2.load_state_dict(back["net"])
    opt2.load_state_dict(back["opt"])
    sched2.load_state_dict(back["sched"])
    assert sched2.last_epoch == 300 and opt2.param_groups[0]["lr"] == pytest.approx(opt.param_groups[0]["lr"])


def test_small_tensors_stay_exact_and_step_counts_past_bfloat16_survive():
    _, _, _, ckpt = _checkpoint(steps=1)
    ckpt["opt"]["state"][0]["step"] = torch.tensor(1001.0)  # bfloat16(1001) is 1000
    assert float(torch.tensor(1001.0).to(torch.bfloat16)) != 1001.0
    ckpt["net"]["2.bias"] = torch.arange(4, dtype=torch.float32) * 1e-9  # 4 < MIN_NARROWED elements
    back = expand_checkpoint(compact_checkpoint(ckpt))
    assert float(back["opt"]["state"][0]["step"]) == 1001.0
    assert torch.equal(back["net"]["2.bias"], ckpt["net"]["2.bias"]) and 4 < MIN_NARROWED


def test_weights_beyond_float16_fall_back_to_bfloat16():
    big = {"net": {"w": torch.full((MIN_NARROWED,), 1e6)}, "opt": {}}
    carried = compact_checkpoint(big)["checkpoint"]["net"]["w"]["__carried_tensor__"]
    assert carried.dtype == torch.bfloat16 and torch.allclose(expand_checkpoint(compact_checkpoint(big))["net"]["w"], big["net"]["w"], rtol=1e-2)


def test_bad_input_is_named():
    with pytest.raises(TypeError, match="not list"):
        compact_checkpoint([1, 2])
    with pytest.raises(ValueError, match="carry_format None"):
        expand_checkpoint({"net": {}})
