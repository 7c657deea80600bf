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
