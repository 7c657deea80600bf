"""train_descriptors --init-from: a run starts from exported weights of the same family and shape."""

from __future__ import annotations

import pytest
import torch

import train_descriptors as T
from tac_maniskill.keypoints.descriptor_net import DescriptorNet, save_checkpoint


def test_init_from_loads_matching_weights_and_names_mismatches(tmp_path):
    torch.manual_seed(0)
    net = DescriptorNet(8, 16)
    save_checkpoint(tmp_path / "door.pt", net, "door", half=True)
    weights = T.initial_weights(T.Args(family="door", init_from=tmp_path / "door.pt"))
    fresh = DescriptorNet(8, 16)
    fresh.load_state_dict(weights)
    for k, v in net.state_dict().items():  # fp16 on disk, fp32 back
        assert weights[k].dtype == v.dtype
        torch.testing.assert_close(fresh.state_dict()[k], v, atol=2e-3, rtol=1e-2)
    assert T.initial_weights(T.Args(family="door")) is None
    with pytest.raises(SystemExit, match="width 16, but --width 32"):
        T.initial_weights(T.Args(family="door", width=32, init_from=tmp_path / "door.pt"))
    with pytest.raises(SystemExit, match="--init-from .*door.pt"):
        T.initial_weights(T.Args(family="block", init_from=tmp_path / "door.pt"))
    with pytest.raises(SystemExit, match="--init-from .*missing.pt"):
        T.initial_weights(T.Args(family="door", init_from=tmp_path / "missing.pt"))
