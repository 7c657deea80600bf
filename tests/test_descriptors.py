"""Dense descriptors: network shapes, checkpoints (and their rejection), the contrastive loss,
reference files (and their rejection), the provider's matching / lifting / invalid results,
and the shipped models plugged into a task env. Tiny nets and images; fast."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from torch import nn

from tac_maniskill.keypoints import geometry as G
from tac_maniskill.keypoints.descriptor_net import DescriptorCheckpointError, DescriptorNet, descriptor_to_rgb, load_checkpoint, save_checkpoint
from tac_maniskill.keypoints.descriptor_provider import DescriptorKeypoints, KeypointNotFoundError, default_checkpoint
from tac_maniskill.keypoints.losses import PairSamples, pixelwise_contrastive_loss, sample_pair_pixels
from tac_maniskill.keypoints.reference import Reference, ReferenceError, load_reference, load_reference_views, save_reference

torch.set_num_threads(1)
H = W = 32
K = torch.tensor([[30.0, 0.0, W / 2], [0.0, 30.0, H / 2], [0.0, 0.0, 1.0]])
E = torch.tensor([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # camera = world


# ------------------------------------------------------------------------------ network
@pytest.mark.parametrize("dim", [1, 3, 8])
def test_net_shapes_and_inputs(dim):
    net = DescriptorNet(descriptor_dim=dim, width=4).eval()
    rgb = torch.randint(0, 255, (2, H, W, 3), dtype=torch.uint8)
    with torch.no_grad():
        out = net(rgb)
        out_chw = net(rgb.permute(0, 3, 1, 2).float() / 255.0)
    assert out.shape == (2, dim, H, W)
    assert torch.allclose(out, out_chw, atol=1e-5)
    with pytest.raises(ValueError):
        net(torch.zeros(1, 30, 30, 3, dtype=torch.uint8))  # not a multiple of 8
    img = descriptor_to_rgb(out[0])
    assert img.shape == (H, W, 3) and img.dtype == np.uint8


def test_default_net_is_small():
    net = DescriptorNet()
    n = sum(p.numel() for p in net.parameters())
    assert n * 2 < 2e6  # fp16 checkpoint under 2 MB


def test_checkpoint_roundtrip_and_rejections(tmp_path):
    net = DescriptorNet(3, 4)
    path = tmp_path / "door.pt"
    save_checkpoint(path, net, "door", {"note": "test"}, half=True)
    loaded, ckpt = load_checkpoint(path, family="door", descriptor_dim=3)
    x = torch.randint(0, 255, (1, H, W, 3), dtype=torch.uint8)
    with torch.no_grad():
        assert torch.allclose(loaded(x), net.eval()(x), atol=5e-2)
    assert ckpt["info"]["note"] == "test"
    with pytest.raises(DescriptorCheckpointError, match="door"):
        load_checkpoint(path, family="button")
    with pytest.raises(DescriptorCheckpointError, match="dimension"):
        load_checkpoint(path, descriptor_dim=16)
    bad = torch.load(path, weights_only=False)
    bad["config"]["width"] = 8  # weights no longer fit
    torch.save(bad, tmp_path / "shape.pt")
    with pytest.raises(DescriptorCheckpointError, match="do not fit"):
        load_checkpoint(tmp_path / "shape.pt")
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(DescriptorCheckpointError, match="not a dense-descriptor"):
        load_checkpoint(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(DescriptorCheckpointError):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")


# ------------------------------------------------------------------------------ loss
def _plane_views():
    """Two views of a fronto-parallel plane at 1 m: b is a shifted by 0.1 m (3 px)."""
    depth = torch.ones(H, W)
    E_b = E.clone()
    E_b[0, 3] = -0.1
    mask = torch.zeros(H, W, dtype=torch.bool)
    mask[8:24, 8:24] = True
    return depth, mask, E_b


def test_sample_pair_pixels_on_known_shift():
    depth, mask, E_b = _plane_views()
    s = sample_pair_pixels(depth, mask, K, E, depth, mask, K, E_b, n_matches=50, generator=torch.Generator().manual_seed(0))
    assert 0 < s.n_matches <= 50
    assert torch.equal(s.match_b[:, 0], s.match_a[:, 0] - 3) and torch.equal(s.match_b[:, 1], s.match_a[:, 1])
    assert mask[s.match_a[:, 1], s.match_a[:, 0]].all() and mask[s.match_b[:, 1], s.match_b[:, 0]].all()
    assert mask[s.masked_b[:, 1], s.masked_b[:, 0]].all()
    assert not mask[s.background_b[:, 1], s.background_b[:, 0]].any()
    empty = sample_pair_pixels(depth, torch.zeros_like(mask), K, E, depth, mask, K, E_b)
    assert empty.n_matches == 0


def test_contrastive_loss_values():
    d = 2
    desc_a = torch.zeros(d, 4, 4)
    desc_b = torch.zeros(d, 4, 4)
    desc_b[0, 0, 1] = 1.0  # pixel (u=1, v=0) is far from everything
    uv = lambda *p: torch.tensor(p, dtype=torch.long)  # noqa: E731
    s = PairSamples(uv([0, 0]), uv([0, 0]), uv([0, 0], [0, 0]), uv([1, 0], [2, 0]), uv([0, 0]), uv([1, 0]))
    loss, st = pixelwise_contrastive_loss(desc_a, desc_b, s, margin=0.5)
    # match 0; masked: one easy (dist 1 > margin), one hard (dist 0): 0.25 / 1 hard; background easy
    assert st["match"] == 0.0
    assert math.isclose(st["masked_nonmatch"], 0.25)
    assert st["background_nonmatch"] == 0.0
    assert math.isclose(float(loss), 0.25)
    s2 = PairSamples(uv([0, 0]), uv([1, 0]), uv(), uv(), uv(), uv())
    s2.masked_a = s2.masked_b = s2.background_a = s2.background_b = torch.zeros(0, 2, dtype=torch.long)
    loss2, st2 = pixelwise_contrastive_loss(desc_a, desc_b, s2)
    assert math.isclose(st2["match"], 1.0) and math.isclose(float(loss2), 1.0)


def test_tiny_training_reduces_loss():
    torch.manual_seed(0)
    depth, mask, E_b = _plane_views()
    g = torch.Generator().manual_seed(0)
    rgb_a = torch.randint(0, 255, (H, W, 3), dtype=torch.uint8)
    rgb_b = torch.roll(rgb_a, shifts=-3, dims=1)  # the same texture seen 3 px to the left
    net = DescriptorNet(3, 4)
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    losses = []
    for _ in range(40):
        s = sample_pair_pixels(depth, mask, K, E, depth, mask, K, E_b, n_matches=100, generator=g)
        desc = net(torch.stack([rgb_a, rgb_b]))
        loss, _ = pixelwise_contrastive_loss(desc[0], desc[1], s)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])


# ------------------------------------------------------------------------------ reference
def _reference(pixels, family="button", names=("button_center", "button_rim")):
    return Reference(family, np.zeros((H, W, 3), np.uint8), list(names), np.asarray(pixels), {"mode": "projected"})


def test_reference_roundtrip_and_rejections(tmp_path):
    ref = _reference([[3, 4], [10, 20]])
    save_reference(ref, tmp_path / "button")
    back = load_reference(tmp_path / "button", family="button")
    assert back.names == ref.names and np.array_equal(back.pixels, ref.pixels) and back.annotation["mode"] == "projected"
    with pytest.raises(ReferenceError, match="block"):
        load_reference(tmp_path / "button", family="block")
    with pytest.raises(ReferenceError, match="outside"):
        _reference([[3, 4], [W, 2]])
    with pytest.raises(ReferenceError, match="outside"):
        _reference([[-1, 4], [2, 2]])
    doc = json.loads((tmp_path / "button" / "reference_pixels.json").read_text())
    doc["keypoints"][1]["pixel"] = [5, 99]  # edited by hand: off the 32x32 image
    (tmp_path / "button" / "reference_pixels.json").write_text(json.dumps(doc))
    with pytest.raises(ReferenceError, match="outside"):
        load_reference(tmp_path / "button")
    doc["keypoints"][1]["pixel"] = [5.5, 9]
    (tmp_path / "button" / "reference_pixels.json").write_text(json.dumps(doc))
    with pytest.raises(ReferenceError, match="integer"):
        load_reference(tmp_path / "button")
    with pytest.raises(ReferenceError, match="one"):
        _reference([[1, 1]])
    with pytest.raises(FileNotFoundError):
        load_reference(tmp_path / "nowhere")


def test_reference_views_load_and_rejections(tmp_path):
    first = _reference([[3, 4], [10, 20]])
    first.more_views = ["views/a", "views/b"]
    save_reference(first, tmp_path / "button")
    save_reference(_reference([[5, 6], [11, 21]]), tmp_path / "button" / "views" / "a")
    with pytest.raises(FileNotFoundError, match="views/b"):
        load_reference_views(tmp_path / "button")
    save_reference(_reference([[7, 8], [12, 22]]), tmp_path / "button" / "views" / "b")
    refs = load_reference_views(tmp_path / "button", family="button")
    assert [r.pixels.tolist() for r in refs] == [[[3, 4], [10, 20]], [[5, 6], [11, 21]], [[7, 8], [12, 22]]]
    assert load_reference(tmp_path / "button").more_views == ["views/a", "views/b"]  # the first alone still loads
    save_reference(_reference([[7, 8], [12, 22]], names=("button_rim", "button_center")), tmp_path / "button" / "views" / "b")
    with pytest.raises(ReferenceError, match="same names"):
        load_reference_views(tmp_path / "button")
    save_reference(_reference([[7, 8], [12, 22]], family="block"), tmp_path / "button" / "views" / "b")
    with pytest.raises(ReferenceError, match="block"):
        load_reference_views(tmp_path / "button")
    nested = _reference([[7, 8], [12, 22]])
    nested.more_views = ["../a"]
    save_reference(nested, tmp_path / "button" / "views" / "b")
    with pytest.raises(ReferenceError, match="more views itself"):
        load_reference_views(tmp_path / "button")
    doc = json.loads((tmp_path / "button" / "reference_pixels.json").read_text())
    doc["more_views"] = "views/a"  # a string, not a list
    (tmp_path / "button" / "reference_pixels.json").write_text(json.dumps(doc))
    with pytest.raises(ReferenceError, match="more_views"):
        load_reference(tmp_path / "button")


def test_provider_averages_reference_descriptors_over_views(tmp_path, monkeypatch):
    """With the coordinate network a reference descriptor is its pixel's coordinates, so the
    mean over two views is the mean pixel, which is where the match lands; surface offsets are
    averaged too; views=False uses the first reference only."""
    import tac_maniskill.keypoints.descriptor_provider as dp

    monkeypatch.setattr(dp, "load_checkpoint", lambda path, family: (CoordNet(), {}))
    first = _reference([[4, 6], [20, 8]])
    first.more_views = ["views/b"]
    first.extra = [{"surface_offset_object": [0.0, 0.0, 0.01]}, {"surface_offset_object": [0.0, 0.0, 0.0]}]
    second = _reference([[8, 10], [24, 12]])
    second.extra = [{"surface_offset_object": [0.0, 0.0, 0.03]}, {"surface_offset_object": [0.02, 0.0, 0.0]}]
    save_reference(first, tmp_path / "ref")
    save_reference(second, tmp_path / "ref" / "views" / "b")
    rgb = torch.zeros(1, H, W, 3, dtype=torch.uint8)
    depth = torch.full((1, H, W), 0.8)
    p = DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=tmp_path / "ref")
    assert len(p.references) == 2 and p.reference.pixels.tolist() == [[4, 6], [20, 8]]
    assert p.find(rgb, depth, K[None], E[None]).pixels[0].tolist() == [[6, 8], [22, 10]]
    assert torch.allclose(p.surface_offsets, torch.tensor([[0.0, 0.0, 0.02], [0.01, 0.0, 0.0]]))
    only_first = DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=tmp_path / "ref", views=False)
    assert len(only_first.references) == 1
    assert only_first.find(rgb, depth, K[None], E[None]).pixels[0].tolist() == [[4, 6], [20, 8]]
    # an explicit list of references is averaged the same way; an empty one is refused
    listed = DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=[first, second])
    assert listed.find(rgb, depth, K[None], E[None]).pixels[0].tolist() == [[6, 8], [22, 10]]
    with pytest.raises(ReferenceError, match="empty"):
        DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=[])


def test_reference_part_mask_and_views_combine_roundtrip(tmp_path):
    ref = _reference([[3, 4], [10, 20]])
    before = save_reference(ref, tmp_path / "plain").read_text()
    assert "part_mask" not in before and "views_combine" not in before  # files without them stay as they were
    ref.part_mask = np.zeros((H, W), bool)
    ref.part_mask[2:9, 1:12] = True
    ref.views_combine = "nearest"
    save_reference(ref, tmp_path / "masked")
    back = load_reference(tmp_path / "masked")
    assert back.views_combine == "nearest" and np.array_equal(back.part_mask, ref.part_mask)
    assert load_reference(tmp_path / "plain").views_combine == "mean" and load_reference(tmp_path / "plain").part_mask is None
    path = tmp_path / "masked" / "reference_pixels.json"
    doc = json.loads(path.read_text())
    path.write_text(json.dumps(doc | {"views_combine": "median"}))
    with pytest.raises(ReferenceError, match="views_combine 'median'.*allowed"):
        load_reference(tmp_path / "masked")
    import imageio.v2 as imageio

    path.write_text(json.dumps(doc))
    imageio.imwrite(tmp_path / "masked" / "part_mask.png", np.zeros((H, W + 1), np.uint8))
    with pytest.raises(ReferenceError, match="part mask"):
        load_reference(tmp_path / "masked")
    with pytest.raises(ReferenceError, match="views_combine 'median'"):  # built in memory: checked the same way
        Reference("button", np.zeros((H, W, 3), np.uint8), ["button_center"], np.asarray([[3, 4]]), views_combine="median")
    with pytest.raises(ReferenceError, match="part mask is empty"):
        Reference("button", np.zeros((H, W, 3), np.uint8), ["button_center"], np.asarray([[3, 4]]), part_mask=np.zeros((H, W), bool))


def test_provider_matches_each_image_against_the_nearest_view(tmp_path, monkeypatch):
    """``views_combine="nearest"``: with the coordinate network a part's descriptors are its
    pixels' coordinates, so an image whose part lies where view b's part mask is gets view b
    (its reference pixels and surface offsets), one whose part lies where view a's is gets a."""
    import tac_maniskill.keypoints.descriptor_provider as dp

    monkeypatch.setattr(dp, "load_checkpoint", lambda path, family: (CoordNet(), {}))
    a, b = _reference([[4, 6], [8, 10]]), _reference([[22, 20], [26, 24]])
    a.part_mask, b.part_mask = np.zeros((H, W), bool), np.zeros((H, W), bool)
    a.part_mask[2:14, 2:14] = True
    b.part_mask[18:30, 18:30] = True
    a.extra = [{"surface_offset_object": [0.0, 0.0, 0.01]}] * 2
    b.extra = [{"surface_offset_object": [0.0, 0.0, 0.03]}] * 2
    a.more_views, a.views_combine = ["views/b"], "nearest"
    save_reference(a, tmp_path / "ref")
    save_reference(b, tmp_path / "ref" / "views" / "b")
    p = DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=tmp_path / "ref")
    assert p.views_combine == "nearest" and "nearest" in repr(p)
    rgb = torch.zeros(2, H, W, 3, dtype=torch.uint8)
    depth = torch.full((2, H, W), 0.8)
    parts = torch.zeros(2, 2, H, W, dtype=torch.bool)  # per keypoint masks: image 0's part bottom right, image 1's top left
    parts[0, :, 16:32, 16:32] = True
    parts[1, :, 0:16, 0:16] = True
    res = p.find(rgb, depth, K[None].expand(2, 3, 3), E[None].expand(2, 3, 4), parts)
    assert res.view.tolist() == [1, 0]
    assert res.pixels[0].tolist() == [[22, 20], [26, 24]] and res.pixels[1].tolist() == [[4, 6], [8, 10]]
    assert torch.allclose(p.view_offsets[res.view][:, 0, 2], torch.tensor([0.03, 0.01]))
    # "mean" (asked for explicitly) averages the two views as before
    mean = DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=tmp_path / "ref", views_combine="mean")
    assert mean.find(rgb, depth, K[None].expand(2, 3, 3), E[None].expand(2, 3, 4), parts).view is None
    with pytest.raises(ValueError, match="needs the mask"):
        p.find(rgb, depth, K[None].expand(2, 3, 3), E[None].expand(2, 3, 4))
    with pytest.raises(ValueError, match='mask="keypoint_link", not \'object\''):
        DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=tmp_path / "ref", mask="object")
    with pytest.raises(ValueError, match="views_combine must be"):
        DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=tmp_path / "ref", views_combine="median")
    b.part_mask = None
    save_reference(b, tmp_path / "ref" / "views" / "b")
    with pytest.raises(ReferenceError, match="needs a part_mask in every reference"):
        DescriptorKeypoints("button", checkpoint=tmp_path / "x.pt", reference=tmp_path / "ref")


# ------------------------------------------------------------------------------ provider
class CoordNet(nn.Module):
    """Stand-in network whose descriptor is the pixel's own coordinates: the argmin of a
    reference pixel is that same pixel, so matching and lifting are checked exactly."""

    config = {"descriptor_dim": 2}

    def forward(self, rgb):
        b, h, w = rgb.shape[0], rgb.shape[1], rgb.shape[2]
        v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
        return torch.stack([u, v])[None].expand(b, 2, h, w) / w


def _provider(tmp_path, pixels, **kw):
    net = DescriptorNet(3, 4)
    save_checkpoint(tmp_path / "button.pt", net, "button")
    save_reference(_reference(pixels), tmp_path / "ref")
    kw.setdefault("surface_offset", False)  # the synthetic reference has no offsets
    p = DescriptorKeypoints("button", checkpoint=tmp_path / "button.pt", reference=tmp_path / "ref", **kw)
    p.net = CoordNet()
    with torch.no_grad():
        desc = p.net(torch.from_numpy(p.reference.image)[None])[0]
    px = torch.as_tensor(p.reference.pixels)
    p.reference_descriptors = desc[:, px[:, 1], px[:, 0]].T
    return p


def test_provider_finds_and_lifts(tmp_path):
    p = _provider(tmp_path, [[5, 6], [20, 9]])
    rgb = torch.zeros(1, H, W, 3, dtype=torch.uint8)
    depth = torch.full((1, H, W), 0.8)
    mask = torch.ones(1, H, W, dtype=torch.bool)
    res = p.find(rgb, depth, K[None], E[None], mask)
    assert res.valid.all()
    assert res.pixels[0].tolist() == [[5, 6], [20, 9]]
    expect = G.backproject(G.pixel_centres(torch.tensor([[5, 6], [20, 9]])), torch.tensor([0.8, 0.8]), K)
    assert torch.allclose(res.points[0], expect, atol=1e-6)
    assert torch.allclose(res.distance[0], torch.zeros(2), atol=1e-6)
    # restricted to a mask that excludes the true pixel: nearest allowed pixel instead, larger distance
    mask2 = mask.clone()
    mask2[0, 6, 5] = False
    res2 = p.find(rgb, depth, K[None], E[None], mask2)
    assert res2.pixels[0, 0].tolist() != [5, 6] and res2.distance[0, 0] > 0
    # top-k averaging of the k best pixels stays near the argmin
    p.topk = 4
    res3 = p.find(rgb, depth, K[None], E[None], mask)
    assert (res3.points[0] - expect).norm(dim=1).max() < 0.05


def test_provider_flags_image_without_object(tmp_path):
    p = _provider(tmp_path, [[5, 6], [20, 9]], on_invalid="nan")
    rgb = torch.zeros(2, H, W, 3, dtype=torch.uint8)
    depth = torch.full((2, H, W), 0.8)
    mask = torch.ones(2, H, W, dtype=torch.bool)
    mask[1] = False  # env 1 sees no object
    res = p.find(rgb, depth, K[None].expand(2, 3, 3), E[None].expand(2, 3, 4), mask)
    assert res.valid[0].all() and not res.valid[1].any()
    assert torch.isnan(res.points[1]).all() and torch.isfinite(res.points[0]).all()
    assert "no object pixels" in res.reason[1]
    # no valid depth at the object either
    depth0 = depth.clone()
    depth0[0] = 0.0
    assert not p.find(rgb, depth0, K[None].expand(2, 3, 3), E[None].expand(2, 3, 4), mask).valid[0].any()
    # max_distance: a match farther than it in descriptor space is not valid
    p.max_distance = 1e-3
    mask3 = mask.clone()
    mask3[0, 6, 5] = False
    assert not p.find(rgb, depth, K[None].expand(2, 3, 3), E[None].expand(2, 3, 4), mask3).valid[0, 0]


def test_provider_rejects_wrong_family_checkpoint(tmp_path):
    save_checkpoint(tmp_path / "block.pt", DescriptorNet(3, 4), "block")
    with pytest.raises(DescriptorCheckpointError, match="block"):
        DescriptorKeypoints("button", checkpoint=tmp_path / "block.pt")
    with pytest.raises(ValueError):
        DescriptorKeypoints("kettle")
    save_checkpoint(tmp_path / "button.pt", DescriptorNet(3, 4), "button")
    save_reference(_reference([[1, 2], [3, 4]]), tmp_path / "ref")  # no surface offsets recorded
    with pytest.raises(ReferenceError, match="surface_offset"):
        DescriptorKeypoints("button", checkpoint=tmp_path / "button.pt", reference=tmp_path / "ref", surface_offset=True)
    save_reference(_reference([[1, 2], [3, 4]], family="block"), tmp_path / "ref_block")
    with pytest.raises(ReferenceError, match="block"):
        DescriptorKeypoints("button", checkpoint=tmp_path / "button.pt", reference=tmp_path / "ref_block", surface_offset=False)


# ------------------------------------------------------------------------------ shipped models in an env
def test_shipped_provider_in_env_state_obs():
    """The shipped button model + reference on a test object, in a state-obs env (the provider
    renders the camera itself): K points in the env's order, finite, near the ground truth;
    an env of another family is refused; an image with the object hidden raises."""
    import gymnasium as gym

    import tac_maniskill  # noqa: F401
    from tac_maniskill.keypoints.provider import provider_refresh

    assert default_checkpoint("button").exists(), "the shipped button descriptor checkpoint is missing"

    env = gym.make("TAC-ButtonPress-v1", obs_mode="state", split="test", variation=0)
    try:
        obs, _ = env.reset(seed=1)
        u = env.unwrapped
        p = DescriptorKeypoints()
        assert provider_refresh(p) == "reset"
        pts = p(u, obs)
        assert pts.shape == (1, len(u.keypoint_names), 3) and torch.isfinite(pts).all()
        assert (pts - u.semantic_keypoints()).norm(dim=-1).max() < 0.05
        axes = p.object_axes(u, obs)
        assert axes.shape == (1, 3, 3)
        est = DescriptorKeypoints(axes="estimate").object_axes(u, obs)
        assert est.shape == (1, 3, 3) and torch.allclose(est[0] @ est[0].T, torch.eye(3), atol=1e-4)
        with pytest.raises(ValueError, match="family"):
            DescriptorKeypoints("door")(u, obs)
        for obj in u._object_links.values():  # hide the object: no object pixels
            for o in obj._objs:
                import sapien

                body = o.entity.find_component_by_type(sapien.render.RenderBodyComponent)
                body.visibility = 0.0
        with pytest.raises(KeypointNotFoundError):
            p(u, None)
        flagged = DescriptorKeypoints(on_invalid="nan")
        assert torch.isnan(flagged(u, None)).all() and not flagged.last.valid.any()
    finally:
        env.close()
