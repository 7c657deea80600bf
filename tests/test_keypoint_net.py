"""ψθ (REINFORCE keypoint network): shapes, the superpixel lift, bad input."""

import pytest
import torch

from tac_maniskill.reinforce.keypoint_net import CELL, GRID, KeypointNet, superpixel_points


def test_output_is_a_distribution_over_32x32_cells_per_keypoint():
    net = KeypointNet(num_keypoints=2)
    logits = net(torch.rand(3, 3, 128, 128))
    assert logits.shape == (3, 2, GRID, GRID)
    dist = net.distribution(logits)
    assert torch.allclose(dist.probs.sum(-1), torch.ones(3, 2))
    cells = dist.sample()
    assert cells.shape == (3, 2) and int(cells.max()) < GRID * GRID


def test_wrong_image_shape_is_refused():
    with pytest.raises(ValueError, match=r"\(B, 3, 128, 128\)"):
        KeypointNet()(torch.rand(1, 3, 64, 64))


def test_superpixel_target_is_the_mean_of_its_valid_points():
    pts = torch.zeros(1, 128, 128, 3)
    valid = torch.zeros(1, 128, 128, dtype=torch.bool)
    r, c = 5, 7  # cell (row 5, col 7) covers pixels [20:24, 28:32]
    pts[0, r * CELL : (r + 1) * CELL, c * CELL : (c + 1) * CELL] = torch.tensor([1.0, 2.0, 3.0])
    pts[0, r * CELL, c * CELL] = torch.tensor([5.0, 6.0, 7.0])
    valid[0, r * CELL : (r + 1) * CELL, c * CELL : (c + 1) * CELL] = True
    valid[0, r * CELL, c * CELL] = False  # an invalid pixel does not count
    target, ok = superpixel_points(pts, valid, torch.tensor([[r * GRID + c]]))
    assert ok.item()
    assert torch.allclose(target[0, 0], torch.tensor([1.0, 2.0, 3.0]))


def test_empty_superpixel_is_flagged_not_nan():
    pts = torch.rand(1, 128, 128, 3)
    valid = torch.zeros(1, 128, 128, dtype=torch.bool)
    valid[0, 100:110, 100:110] = True
    target, ok = superpixel_points(pts, valid, torch.tensor([[0]]))
    assert not ok.item() and torch.isfinite(target).all()
    with pytest.raises(ValueError, match="cell indices"):
        superpixel_points(pts, valid, torch.tensor([[GRID * GRID]]))


def _reinforce_on_a_region(decoder_norm: bool, steps: int = 15) -> tuple[float, float, float]:
    """REINFORCE (Adam at the paper's 1e-3, 24 draws a step, leave-one-out baseline) on two
    fixed images with the choice restricted to a 6×6-cell patch and reward 1 for its 2×6
    top rows: (the rewarded cells' probability before, after ``steps`` updates, the last
    block's active share over the allowed cells then)."""
    from tac_maniskill.reinforce.reinforce import reinforce_on_fixed_reward

    torch.manual_seed(0)
    images = torch.rand(2, 3, 128, 128)
    allowed = torch.zeros(2, GRID, GRID, dtype=torch.bool)
    allowed[:, 10:16, 12:18] = True
    good = torch.zeros_like(allowed)
    good[:, 10:12, 12:18] = True
    net = KeypointNet(1, decoder_norm=decoder_norm)
    rows = reinforce_on_fixed_reward(net, images, allowed.flatten(1), good.flatten(1), steps + 1, 12, torch.Generator().manual_seed(1))
    return rows[0]["p_rewarded"], rows[-1]["p_rewarded"], rows[-1]["last_block_active"]


def test_the_normalised_decoder_learns_a_rewarded_region_where_the_plain_one_hardly_moves():
    """15 REINFORCE steps: with decoder_norm the rewarded cells' probability rises well past its
    start (0.33) and the last block stays active on the allowed cells; the appendix's plain
    decoder hardly moves (on the door's images its last block went dark: docs/experiments.md)."""
    before, after, active = _reinforce_on_a_region(decoder_norm=True)
    assert after > before + 0.3 and active > 0.3
    before, after, _ = _reinforce_on_a_region(decoder_norm=False)
    assert after < before + 0.05


def test_a_state_dict_rebuilds_its_own_architecture():
    for norm in (True, False):
        net = KeypointNet(2, decoder_norm=norm)
        again = KeypointNet.from_state_dict(net.state_dict())
        assert again.decoder_norm is norm and again.num_keypoints == 2
        x = torch.rand(1, 3, 128, 128)
        assert torch.equal(net(x), again(x))
    with pytest.raises(ValueError, match="not a KeypointNet state dict"):
        KeypointNet.from_state_dict({"w": torch.zeros(1)})
