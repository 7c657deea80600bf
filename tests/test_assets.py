"""Object specs, generators, hull cache, variation splits and the assets CLI (fast, no simulator)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tac_maniskill import assets as A
from tac_maniskill.assets import hulls, variations
from tac_maniskill.assets.__main__ import main as cli_main
from tac_maniskill.assets.door import CONFIG_B_ROOT_HEIGHT
from tac_maniskill.assets.preview import link_origins, render_preview

REPO = Path(__file__).resolve().parents[1]
GRIPPER_OPENING = 0.08  #: Panda's maximum finger opening, m


def door(**overrides) -> A.DoorSpec:
    fields = dict(handle_family="cuboid", handle_length=0.12, handle_thickness=0.02, handle_height=0.3, handle_edge_offset=0.06)
    return A.DoorSpec(**{**fields, **overrides})


def button(**overrides) -> A.ButtonSpec:
    fields = dict(box_size=(0.15, 0.15, 0.08), button_shape="cylinder", button_radius=0.02, button_height=0.02, button_offset=(0.01, -0.02))
    return A.ButtonSpec(**{**fields, **overrides})


def sampled(n: int = 6, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    out = [A.sample_block_spec(rng) for _ in range(n)] + [A.sample_button_spec(rng) for _ in range(n)]
    return out + [A.sample_door_spec(rng, f) for f in A.HANDLE_FAMILIES]


# ------------------------------------------------------------------------------------------- specs
@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: A.BlockSpec(size=(0.05, 0.1, 0.1)), r"BlockSpec\.size\[0\]=0\.05 is out of range; allowed \[0\.07, 0\.16\]"),
        (lambda: A.BlockSpec(size=(0.1, 0.1, 0.2)), r"BlockSpec\.size\[2\]=0\.2 is out of range; allowed \[0\.07, 0\.16\]"),
        (lambda: A.BlockSpec(size=(0.1, float("nan"), 0.1)), r"BlockSpec\.size\[1\]=nan must be a finite number in \[0\.07, 0\.16\]"),
        (lambda: A.BlockSpec(size=(0.1, 0.1)), r"BlockSpec\.size=.* must have 3 entries"),
        (lambda: button(button_offset=(0.06, 0.0)), r"ButtonSpec\.button_offset\[0\]=0\.06 puts the button off the box top; allowed \[-0\.0500, 0\.0500\]"),
        (lambda: button(box_size=(0.1, 0.1, 0.08), button_offset=(0.0, -0.03)), r"ButtonSpec\.button_offset\[1\]=-0\.03 puts the button off the box top; allowed \[-0\.0250, 0\.0250\]"),
        (lambda: button(button_radius=0.05), r"ButtonSpec\.button_radius=0\.05 is out of range; allowed \[0\.015, 0\.035\]"),
        (lambda: button(button_height=0.01), r"ButtonSpec\.button_height=0\.01 is out of range; allowed \[0\.015, 0\.03\]"),
        (lambda: button(box_size=(0.15, 0.15, 0.2)), r"ButtonSpec\.box_size\[2\]=0\.2 is out of range; allowed \[0\.05, 0\.15\]"),
        (lambda: button(box_size=(0.06, 0.15, 0.08)), r"ButtonSpec\.box_size\[0\]=0\.06 is out of range; allowed \[0\.08, 0\.22\]"),
        (lambda: button(button_shape="sphere"), r"ButtonSpec\.button_shape='sphere' is not allowed; choose one of \['cylinder', 'cuboid'\]"),
        (lambda: button(travel=0.02), r"ButtonSpec\.travel=0\.02 must be below button_height=0\.02"),
        (lambda: button(button_radius="0.02"), r"ButtonSpec\.button_radius='0\.02' must be a finite number in \[0\.015, 0\.035\]"),
        (lambda: door(handle_family="spiral"), r"DoorSpec\.handle_family='spiral' is not allowed; choose one of \['cuboid', 'cylinder', 'cranked', 'curved', 'knob', 'config_a', 'config_b'\]"),
        (lambda: door(handle_length=0.2), r"DoorSpec\.handle_length=0\.2 is out of range; allowed \[0\.08, 0\.15\]"),
        (lambda: door(handle_height=0.5), r"DoorSpec\.handle_height=0\.5 is out of range; allowed \[0\.25, 0\.45\]"),
        (lambda: door(handle_standoff=0.01), r"DoorSpec\.handle_standoff=0\.01 is out of range; allowed \[0\.04, 0\.07\]"),
        (lambda: door(panel_width=0.3), r"DoorSpec\.panel_width=0\.3 is out of range; allowed \[0\.35, 0\.55\]"),
        (lambda: A.sample_door_spec(np.random.default_rng(0), "spiral"), r"handle_family='spiral' is not allowed; choose one of \["),
    ],
)
def test_invalid_specs_raise_naming_field_and_range(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize(
    "cls, data, match",
    [
        (A.BlockSpec, {"size": [0.1, 0.1, 0.1], "colour": "red"}, r"unknown BlockSpec fields \['colour'\]; allowed \['chamfer', 'size'\]"),
        (A.BlockSpec, {"kind": "door", "size": [0.1, 0.1, 0.1]}, r"spec kind 'door' does not match BlockSpec \(expected 'block'\)"),
        (A.BlockSpec, {}, r"BlockSpec spec is missing fields \['size'\]"),
        (A.BlockSpec, [0.1, 0.1, 0.1], r"BlockSpec spec must be a JSON object, got list"),
        (A.DoorSpec, {**door().to_dict(), "handle_family": "lever"}, r"DoorSpec\.handle_family='lever' is not allowed"),
        (A.ButtonSpec, {**button().to_dict(), "box_size": [0.15, 0.15, 0.3]}, r"ButtonSpec\.box_size\[2\]=0\.3 is out of range"),
    ],
)
def test_malformed_spec_dicts_raise(cls, data, match):
    with pytest.raises(ValueError, match=match):
        cls.from_dict(data)


def test_spec_from_dict_dispatch_errors():
    with pytest.raises(ValueError, match=r"unknown spec kind 'lamp'; allowed \['block', 'button', 'door'\]"):
        A.spec_from_dict({"kind": "lamp"})
    with pytest.raises(ValueError, match=r"must be a JSON object with a 'kind'"):
        A.spec_from_dict({"size": [0.1, 0.1, 0.1]})
    with pytest.raises(TypeError, match="generate\\(\\) needs one of"):
        A.generate({"kind": "block", "size": [0.1, 0.1, 0.1]})


def test_spec_round_trip_and_stable_hash():
    for spec in sampled():
        text = json.dumps(spec.to_dict())
        back = A.spec_from_dict(json.loads(text))
        assert back == spec and type(back) is type(spec)
        assert back.spec_hash() == spec.spec_hash()
        assert type(spec).from_dict(json.loads(text)) == spec
    # the hash keys on-disk caches: it must not change between runs or processes
    assert A.BlockSpec(size=(0.1, 0.12, 0.14)).spec_hash() == "b81834638989086a"
    assert door(handle_family="curved").spec_hash() == "22630a09be661fa7"
    assert button().spec_hash() == "8f69d58dbbaca901"
    assert A.BlockSpec(size=(0.1, 0.12, 0.14)).spec_hash() != A.BlockSpec(size=(0.1, 0.12, 0.141)).spec_hash()
    assert len({s.spec_hash() for s in sampled()}) == len(sampled())


# -------------------------------------------------------------------------------------- generators
@pytest.mark.parametrize("family", A.HANDLE_FAMILIES)
def test_every_handle_family_is_watertight_with_door_keypoints(family):
    rng = np.random.default_rng(7)
    for _ in range(3):
        spec = A.sample_door_spec(rng, family)
        geometry = A.generate(spec)
        assert set(geometry.links) == {"frame", "door", "handle"} and geometry.axes_link == "handle"
        for name, link in geometry.links.items():
            for shape in link.shapes:
                mesh = A.shape_to_trimesh(shape)
                assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0, (family, name, shape)
        assert set(geometry.keypoints) == {"handle_root", "handle_middle", "handle_end", "handle_top"}
        assert all(link == "handle" for link, _ in geometry.keypoints.values())
        kp = {name: np.asarray(p) for name, (_, p) in geometry.keypoints.items()}
        # the handle frame origin is the pivot
        assert np.linalg.norm(kp["handle_end"]) > np.linalg.norm(kp["handle_middle"]) + 0.01
        assert kp["handle_end"][1] > kp["handle_middle"][1] > 0  # the lever points from the pivot toward the hinge (+y)
        # handle_root is where the spindle meets the panel's robot-side face
        root_in_door = A.handle_pivot(spec) + kp["handle_root"]
        assert root_in_door[0] == pytest.approx(-spec.panel_thickness / 2)
        assert -spec.panel_width - 0.005 < root_in_door[1] < -0.005


def test_curved_handle_is_a_watertight_mesh_shape():
    geometry = A.generate(door(handle_family="curved"))
    meshes = [s for s in geometry.links["handle"].shapes if isinstance(s, A.MeshShape)]
    assert len(meshes) == 1 and meshes[0].mesh.is_watertight and not meshes[0].mesh.is_convex


def _surface_distance(geometry: A.ObjectGeometry, link: str, point) -> float:
    mesh = A.link_to_trimesh(geometry.links[link])
    return float(trimesh.proximity.closest_point_naive(mesh, np.asarray([point]))[1][0])


def test_button_and_block_keypoints_lie_on_the_surface():
    rng = np.random.default_rng(3)
    specs = [A.sample_button_spec(rng) for _ in range(8)] + [A.sample_block_spec(rng) for _ in range(8)]
    specs += list(A.load_variations("button_press", "test")) + list(A.load_variations("block_tumble", "test"))
    assert {s.button_shape for s in specs if isinstance(s, A.ButtonSpec)} == set(A.BUTTON_SHAPES)
    for spec in specs:
        geometry = A.generate(spec)
        expected = {"button_center", "button_rim"} if isinstance(spec, A.ButtonSpec) else set(A.block_keypoint_names())
        assert set(geometry.keypoints) == expected
        for name, (link, point) in geometry.keypoints.items():
            assert _surface_distance(geometry, link, point) < 1e-3, (spec, name)


def _height_at(mesh: trimesh.Trimesh, y: float) -> float:
    """Vertical extent (m) of the handle's cross-section at ``y`` along the lever."""
    section = mesh.section(plane_origin=[0.0, y, 0.0], plane_normal=[0.0, 1.0, 0.0])
    assert section is not None
    return float(np.ptp(section.vertices[:, 2]))


def test_config_b_root_is_too_tall_to_grasp_and_config_a_is_not():
    rng = np.random.default_rng(11)
    assert CONFIG_B_ROOT_HEIGHT > GRIPPER_OPENING
    for _ in range(4):
        a, b = A.sample_door_spec(rng, "config_a"), A.sample_door_spec(rng, "config_b")
        mesh_a = A.link_to_trimesh(A.generate(a).links["handle"])
        mesh_b = A.link_to_trimesh(A.generate(b).links["handle"])
        for f in (0.2, 0.4, 0.6):  # the root part
            assert _height_at(mesh_b, f * b.handle_length) > GRIPPER_OPENING
            assert _height_at(mesh_a, f * a.handle_length) < GRIPPER_OPENING
        # both are graspable near the tip, and that is where config_b's handle_middle is
        assert _height_at(mesh_b, 0.85 * b.handle_length) < GRIPPER_OPENING
        assert _height_at(mesh_a, 0.85 * a.handle_length) < GRIPPER_OPENING
        middle_b = A.generate(b).keypoints["handle_middle"][1]
        assert _height_at(mesh_b, middle_b[1]) < GRIPPER_OPENING


# -------------------------------------------------------------------------------------- hull cache
@pytest.fixture(scope="module")
def curved_mesh() -> A.MeshShape:
    (shape,) = [s for s in A.generate(door(handle_family="curved")).links["handle"].shapes if isinstance(s, A.MeshShape)]
    return shape


@pytest.fixture(scope="module")
def built_cache(tmp_path_factory, curved_mesh) -> Path:
    """A cache root holding a finished entry for ``curved_mesh`` (built once, copied by tests)."""
    root = tmp_path_factory.mktemp("hull_cache")
    A.hull_files(curved_mesh.mesh, curved_mesh.key, root=root)
    return root


@pytest.fixture
def count_builds(monkeypatch):
    calls = []
    real = hulls.decompose

    def counting(mesh):
        calls.append(1)
        return real(mesh)

    monkeypatch.setattr(hulls, "decompose", counting)
    return calls


def _check_entry(visual: Path, hull_paths: list[Path]) -> None:
    manifest = json.loads((visual.parent / hulls.MANIFEST).read_text())
    assert set(manifest["files"]) == {"visual.obj", *(p.name for p in hull_paths)}
    for path in [visual, *hull_paths]:
        assert hulls._sha256(path) == manifest["files"][path.name]
    for path in hull_paths:
        hull = trimesh.load(path, force="mesh")
        assert hull.is_convex and hull.volume > 0


def test_hull_cache_builds_then_hits(tmp_path, curved_mesh, count_builds):
    visual, hull_paths = A.hull_files(curved_mesh.mesh, curved_mesh.key, root=tmp_path)
    assert len(count_builds) == 1
    assert visual.parent.parent == tmp_path / "hulls" and visual.parent.name.startswith("curved_lever-")
    assert hull_paths and all(p.exists() for p in hull_paths)
    assert not [p for p in (tmp_path / "hulls").iterdir() if p.name.startswith(".")]  # no temporary folder left
    _check_entry(visual, hull_paths)
    start = time.perf_counter()
    again = A.hull_files(curved_mesh.mesh, curved_mesh.key, root=tmp_path)
    assert time.perf_counter() - start < 0.5
    assert again == (visual, hull_paths) and len(count_builds) == 1


@pytest.mark.parametrize("damage", ["truncate", "overwrite", "delete_hull", "delete_manifest", "garble_manifest"])
def test_hull_cache_detects_damage_and_rebuilds(tmp_path, built_cache, curved_mesh, count_builds, damage):
    shutil.copytree(built_cache, tmp_path, dirs_exist_ok=True)
    visual, hull_paths = A.hull_files(curved_mesh.mesh, curved_mesh.key, root=tmp_path)
    assert not count_builds  # the copied entry is valid
    target = hull_paths[0]
    data = target.read_bytes()
    if damage == "truncate":
        target.write_bytes(data[: len(data) // 2])
    elif damage == "overwrite":  # same length, different bytes
        middle = len(data) // 2
        target.write_bytes(data[:middle] + b"#" * 8 + data[middle + 8 :])
    elif damage == "delete_hull":
        target.unlink()
    elif damage == "delete_manifest":
        (visual.parent / hulls.MANIFEST).unlink()
    else:
        (visual.parent / hulls.MANIFEST).write_text("{not json")
    assert hulls._valid_entry(visual.parent) is None
    rebuilt = A.hull_files(curved_mesh.mesh, curved_mesh.key, root=tmp_path)
    assert len(count_builds) == 1
    assert rebuilt == (visual, hull_paths)
    _check_entry(*rebuilt)
    assert hulls._valid_entry(visual.parent) == hull_paths


def test_hull_cache_root_from_environment(tmp_path, monkeypatch, built_cache, curved_mesh, count_builds):
    monkeypatch.setenv("TAC_MANISKILL_CACHE", str(tmp_path))
    shutil.copytree(built_cache, tmp_path, dirs_exist_ok=True)
    visual, _ = A.hull_files(curved_mesh.mesh, curved_mesh.key)
    assert visual.is_relative_to(tmp_path / "hulls") and not count_builds
    # a different mesh gets its own entry
    other = A.generate(door(handle_family="curved", handle_length=0.1)).links["handle"].shapes[-1]
    visual_other, _ = A.hull_files(other.mesh, other.key)
    assert visual_other.parent != visual.parent and len(count_builds) == 1


def test_hull_cache_rejects_open_meshes(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    box.update_faces(np.arange(len(box.faces)) != 0)  # drop one triangle: no longer closed
    with pytest.raises(ValueError, match="watertight"):
        A.hull_files(box, "open_box", root=tmp_path)
    assert not list((tmp_path / "hulls").iterdir())  # no partial entry left behind


# -------------------------------------------------------------------------------- variation splits
def test_shipped_variations_are_disjoint_and_sized():
    for task in A.TASKS:
        for group in A.TASK_GROUPS[task]:
            train = A.load_variations(task, "train", group)
            test = A.load_variations(task, "test", group)
            assert len(test) == variations.TEST_SIZE == 15
            assert len(train) == variations.TRAIN_SIZE
            assert not {s.spec_hash() for s in train} & {s.spec_hash() for s in test}
            assert len({s.spec_hash() for s in train + test}) == len(train) + len(test)
            assert all(isinstance(s, A.TASK_SPECS[task]) for s in train + test)
            if task == "door_open":
                families = {s.handle_family for s in train + test}
                assert families <= set(A.DOOR_GROUPS[group])
    # the complex handle shapes are never used for training
    simple_train = A.load_variations("door_open", "train", "simple")
    assert {s.handle_family for s in simple_train} == set(A.SIMPLE_HANDLE_FAMILIES)


def test_shipped_variations_match_make_splits():
    for task in A.TASKS:
        shipped = json.loads((variations.assets_dir() / "variations" / f"{task}.json").read_text())
        assert json.loads(json.dumps(A.make_splits(task))) == shipped, f"{task}.json is stale; run `python -m tac_maniskill.assets splits`"


@pytest.mark.parametrize(
    "args, match",
    [
        (("door", "test"), r"unknown task 'door'; allowed \['button_press', 'block_tumble', 'door_open'\]"),
        (("door_open", "val"), r"unknown split 'val'; allowed \['train', 'test'\]"),
        (("door_open", "test", "fancy"), r"unknown variation group for door_open 'fancy'; allowed \['simple', 'complex', 'config_a', 'config_b', 'varied'\]"),
        (("block_tumble", "test", "simple"), r"unknown variation group for block_tumble 'simple'; allowed \['default', 'varied'\]"),
    ],
)
def test_load_variations_rejects_unknown_names(args, match):
    with pytest.raises(ValueError, match=match):
        A.load_variations(*args)


@pytest.fixture
def assets_dir(tmp_path, monkeypatch):
    """An empty assets folder in place of the shipped one."""
    monkeypatch.setenv("TAC_MANISKILL_ASSETS", str(tmp_path))
    (tmp_path / "variations").mkdir()
    variations._load_file.cache_clear()
    yield tmp_path / "variations"
    variations._load_file.cache_clear()


def _write(folder: Path, data) -> None:
    text = data if isinstance(data, str) else json.dumps(data)
    (folder / "block_tumble.json").write_text(text)


def test_valid_custom_variation_file_loads(assets_dir):
    data = A.make_splits("block_tumble", train_size=3, test_size=2)
    _write(assets_dir, data)
    assert list(A.load_variations("block_tumble", "test")) == [A.spec_from_dict(d) for d in data["groups"]["default"]["test"]]
    assert len(A.load_variations("block_tumble", "train")) == 3


def test_malformed_variation_files_give_clear_errors(assets_dir):
    base = json.loads(json.dumps(A.make_splits("block_tumble", train_size=3, test_size=2)))

    def expect(data, exc, match):
        _write(assets_dir, data)
        variations._load_file.cache_clear()
        with pytest.raises(exc, match=match):
            A.load_variations("block_tumble", "test")

    with pytest.raises(FileNotFoundError, match=r"block_tumble\.json is missing; regenerate it with `python -m tac_maniskill\.assets splits`"):
        A.load_variations("block_tumble", "test")

    expect('{"task": "block_tumble", "groups": {', ValueError, r"block_tumble\.json is not valid JSON")
    expect([1, 2], ValueError, r"must be an object with a 'groups' mapping")

    bad = json.loads(json.dumps(base))
    bad["groups"]["default"]["test"][1]["size"][0] = 0.05
    expect(bad, ValueError, r"default/test\[1\] is malformed: BlockSpec\.size\[0\]=0\.05 is out of range; allowed \[0\.07, 0\.16\]")

    bad = json.loads(json.dumps(base))
    bad["groups"]["default"]["train"][0]["weight"] = 1.0
    expect(bad, ValueError, r"default/train\[0\] is malformed: unknown BlockSpec fields \['weight'\]")

    bad = json.loads(json.dumps(base))
    bad["groups"]["default"]["train"].append(bad["groups"]["default"]["test"][0])
    expect(bad, ValueError, r"group 'default' has 1 specs in both train and test")

    bad = json.loads(json.dumps(base))
    del bad["groups"]["default"]["train"]
    expect(bad, ValueError, r"group 'default' must have exactly the splits \['train', 'test'\]")

    bad = json.loads(json.dumps(base))
    bad["groups"] = {"other": bad["groups"]["default"]}
    expect(bad, ValueError, r"variation group 'default' is missing from the block_tumble variation file; it has \['other'\]")


def test_make_splits_is_deterministic():
    for task in A.TASKS:
        assert A.make_splits(task) == A.make_splits(task)
    assert A.make_splits("door_open", seed=1) != A.make_splits("door_open", seed=2)
    with pytest.raises(ValueError, match=r"unknown task 'lamp'; allowed \["):
        A.make_splits("lamp")


# ------------------------------------------------------------------------------------- preview, CLI
def test_link_origins_place_the_links():
    spec = door()
    assert set(link_origins(spec)) == set(A.generate(spec).links)
    np.testing.assert_allclose(link_origins(spec)["handle"], A.handle_pivot(spec))
    np.testing.assert_allclose(link_origins(button())["button"], A.button_joint_origin(button()))
    # the button's frame is on the box top
    assert A.button_joint_origin(button())[2] == pytest.approx(A.link_to_trimesh(A.generate(button()).links["box"]).bounds[1, 2])


def test_render_preview_checks_its_arguments(tmp_path):
    spec = A.BlockSpec(size=(0.1, 0.1, 0.1))
    with pytest.raises(ValueError, match="at least one object"):
        render_preview([], None, tmp_path / "p.png")
    with pytest.raises(ValueError, match="got 1 objects but 2 titles"):
        render_preview([spec], ["a", "b"], tmp_path / "p.png")
    with pytest.raises(ValueError, match=r"a rest pose must be a position \(3,\) or a 4x4 transform"):
        render_preview([spec], None, tmp_path / "p.png", rest_poses=[{"block": [0.0, 0.0]}])
    path = render_preview([spec, (button(), A.generate(button()))], None, tmp_path / "p.png", rest_poses=[None, {"button": [0, 0, 0.09]}])
    assert path.stat().st_size > 10_000


def _png_is_drawn(path: Path) -> bool:
    import matplotlib.image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(path)
    return image.shape[0] > 200 and float(image[..., :3].std()) > 0.02


def test_cli_generate_writes_objects_and_preview(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "TAC_MANISKILL_CACHE": str(tmp_path / "cache")}
    cmd = [sys.executable, "-m", "tac_maniskill.assets", "generate", "--task", "door_open", "--split", "test", "--group", "complex", "--count", "2", "--out", str(out)]
    result = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "wrote 2 objects" in result.stdout
    specs = A.load_variations("door_open", "test", "complex")[:2]
    folders = sorted(p for p in out.iterdir() if p.is_dir())
    assert [p.name for p in folders] == [f"{i:03d}_{s.spec_hash()}" for i, s in enumerate(specs)]
    for folder, spec in zip(folders, specs):
        assert A.spec_from_dict(json.loads((folder / "spec.json").read_text())) == spec
        geometry = A.generate(spec)
        for name, link in geometry.links.items():
            mesh = trimesh.load(folder / f"mesh_{name}.obj", force="mesh")
            np.testing.assert_allclose(mesh.bounds, A.link_to_trimesh(link).bounds, atol=1e-6)
        keypoints = json.loads((folder / "keypoints.json").read_text())
        assert set(keypoints) == {"handle_root", "handle_middle", "handle_end", "handle_top"}
        for name, (link, point) in geometry.keypoints.items():
            assert keypoints[name]["link"] == link
            np.testing.assert_allclose(keypoints[name]["xyz"], point)
        links = json.loads((folder / "links.json").read_text())
        np.testing.assert_allclose(links["handle"]["origin"], A.handle_pivot(spec))
        if spec.handle_family == "curved":  # its coacd hulls were built into the cache
            assert links["handle"]["hulls"] and all(Path(p).is_relative_to(tmp_path / "cache") and Path(p).exists() for p in links["handle"]["hulls"])
    assert any(spec.handle_family == "curved" for spec in specs)
    index = json.loads((out / "index.json").read_text())
    assert [(e["group"], e["split"], e["index"]) for e in index] == [("complex", "test", 0), ("complex", "test", 1)]
    assert _png_is_drawn(out / "preview.png")


def test_cli_sample_and_splits(tmp_path, monkeypatch):
    monkeypatch.setenv("TAC_MANISKILL_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "sample"
    assert cli_main(["sample", "--task", "door_open", "--family", "knob", "--count", "2", "--seed", "5", "--out", str(out)]) == 0
    folders = sorted(p for p in out.iterdir() if p.is_dir())
    assert len(folders) == 2
    specs = [A.spec_from_dict(json.loads((f / "spec.json").read_text())) for f in folders]
    assert all(s.handle_family == "knob" for s in specs) and specs[0] != specs[1]
    assert _png_is_drawn(out / "preview.png")
    # same seed, same specs
    assert cli_main(["sample", "--task", "door_open", "--family", "knob", "--count", "2", "--seed", "5", "--out", str(tmp_path / "again"), "--no-preview"]) == 0
    assert sorted(p.name for p in (tmp_path / "again").iterdir() if p.is_dir()) == [f.name for f in folders]
    assert not (tmp_path / "again" / "preview.png").exists()

    assert cli_main(["sample", "--task", "button_press", "--family", "cuboid", "--count", "3", "--out", str(tmp_path / "buttons"), "--no-preview"]) == 0
    shapes = {json.loads(p.read_text())["button_shape"] for p in (tmp_path / "buttons").glob("*/spec.json")}
    assert shapes == {"cuboid"}

    assert cli_main(["splits", "--out", str(tmp_path / "splits")]) == 0
    for task in A.TASKS:
        shipped = variations.assets_dir() / "variations" / f"{task}.json"
        assert (tmp_path / "splits" / f"{task}.json").read_text() == shipped.read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["generate", "--task", "door"], "invalid choice: 'door' (choose from 'button_press', 'block_tumble', 'door_open')"),
        (["generate", "--task", "door_open", "--split", "val"], "invalid choice: 'val' (choose from 'train', 'test')"),
        (["generate", "--task", "door_open", "--group", "fancy"], "unknown door_open --group 'fancy'; allowed: simple, complex, config_a, config_b"),
        (["generate", "--task", "button_press", "--count", "16"], "--count 16 is more than the 15 variations in button_press/test/default"),
        (["sample", "--task", "door_open", "--family", "spiral"], "unknown door_open --family 'spiral'; allowed: cuboid, cylinder, cranked, curved, knob, config_a, config_b"),
        (["sample", "--task", "button_press", "--family", "knob"], "unknown button_press --family 'knob'; allowed: cylinder, cuboid"),
        (["sample", "--task", "block_tumble", "--count", "0"], "--count must be at least 1, got 0"),
        (["sample", "--task", "block_tumble", "--space", "wide"], "invalid choice: 'wide' (choose from 'sizes', 'varied')"),
        (["sample", "--task", "block_tumble", "--preview-links", "handle"], "unknown block_tumble --preview-links link 'handle'; allowed: block"),
        (["generate", "--task", "door_open", "--preview-links", "knob"], "unknown door_open --preview-links link 'knob'; allowed: frame, door, handle"),
    ],
)
def test_cli_rejects_bad_values(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli_main([*argv, "--out", str(tmp_path / "never")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


# ------------------------------------------------------------------------------------ shape fields
#: SHA-256 (first 16 hex digits) of each shipped group's JSON (``json.dumps(group, sort_keys=True)``)
#: as written before the shape fields existed: those groups must never change.
SHIPPED_GROUP_DIGESTS = {
    ("button_press", "default"): "d4e221494ee4cf2e",
    ("block_tumble", "default"): "cef5595c017fa516",
    ("door_open", "simple"): "7c52cf0d0b5b83e4",
    ("door_open", "complex"): "2b22e6d2968afa47",
    ("door_open", "config_a"): "f0ca404ddcf5ea75",
    ("door_open", "config_b"): "338ab614469f0688",
}
#: Digest of the sorted hull-cache entry names (``<key>-<mesh hash>``) of every mesh in the
#: shipped door groups (44 curved levers), as before the shape fields existed.
SHIPPED_HULL_KEYS = (44, "fca4081a00c3533a")


def _digest(data) -> str:
    import hashlib

    text = data if isinstance(data, str) else json.dumps(data, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def test_shipped_groups_regenerate_unchanged():
    regenerated = {task: json.loads(json.dumps(A.make_splits(task))) for task in A.TASKS}
    for (task, group), digest in SHIPPED_GROUP_DIGESTS.items():
        shipped = json.loads((variations.assets_dir() / "variations" / f"{task}.json").read_text())
        assert _digest(shipped["groups"][group]) == digest, f"the shipped {task}/{group} split changed"
        assert _digest(regenerated[task]["groups"][group]) == digest, f"make_splits no longer gives {task}/{group}"


def test_shipped_hull_cache_keys_unchanged():
    keys = set()
    for group in ("simple", "complex", "config_a", "config_b"):
        for split in A.SPLITS:
            for spec in A.load_variations("door_open", split, group):
                for shape in A.generate(spec).links["handle"].shapes:
                    if isinstance(shape, A.MeshShape):
                        keys.add(f"{shape.key}-{hulls.mesh_hash(shape.mesh)}")
    assert (len(keys), _digest("\n".join(sorted(keys)))) == SHIPPED_HULL_KEYS


def test_shape_fields_at_default_are_left_out_of_the_json():
    shape_fields = {
        "door": {"curve_bend", "crank_drop", "crank_position", "knob_radius_ratio", "knob_smooth_visual", "paddle_thickness", "paddle_height", "handle_section", "section_aspect", "handle_backing"},
        "button": {"cap_shape", "spring_stiffness"},
        "block": {"chamfer"},
    }
    for spec in (door(handle_family="curved"), button(), A.BlockSpec(size=(0.1, 0.12, 0.14))):
        assert set(type(spec).SHAPE_FIELDS) == shape_fields[spec.kind]
        data = spec.to_dict()
        assert not shape_fields[spec.kind] & set(data), data
        assert A.spec_from_dict(data) == spec
    # the same spec written with its defaults spelt out reads back equal, with the same hash
    spelt = {**door(handle_family="knob").to_dict(), "knob_radius_ratio": 0.9, "handle_backing": "rosette", "curve_bend": float(np.deg2rad(50.0))}
    assert A.spec_from_dict(spelt).spec_hash() == door(handle_family="knob").spec_hash()
    # a non-default shape field is written, read back and changes the hash
    knob = door(handle_family="knob", knob_radius_ratio=1.2, knob_smooth_visual=True, handle_backing="none")
    assert {"knob_radius_ratio", "knob_smooth_visual", "handle_backing"} <= set(knob.to_dict())
    assert A.spec_from_dict(json.loads(json.dumps(knob.to_dict()))) == knob
    assert knob.spec_hash() != door(handle_family="knob").spec_hash()
    block = A.BlockSpec(size=(0.1, 0.12, 0.14), chamfer=0.005)
    assert block.to_dict()["chamfer"] == 0.005 and block.spec_hash() != A.BlockSpec(size=(0.1, 0.12, 0.14)).spec_hash()


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: door(handle_family="curved", curve_bend=0.2), r"DoorSpec\.curve_bend=0\.2 is out of range; allowed \[0\.35, 1\.4\]"),
        (lambda: door(handle_family="cranked", crank_drop=0.7), r"DoorSpec\.crank_drop=0\.7 is out of range; allowed \[0\.2, 0\.6\]"),
        (lambda: door(handle_family="cranked", crank_position=0.4), r"DoorSpec\.crank_position=0\.4 is out of range; allowed \[0\.5, 1\.0\]"),
        (lambda: door(handle_family="cranked", crank_position=0.9), r"DoorSpec\.crank_position=0\.9 leaves less than 3 cm of grip past the crank; allowed \[0\.5, 0\.7500\] or 1\.0"),
        (lambda: door(handle_family="cranked", handle_thickness=0.03, crank_position=0.6, crank_drop=0.25), r"DoorSpec\.crank_drop=0\.25 is too small for a Z-shaped lever .*allowed \[0\.3000, 0\.6\]"),
        (lambda: door(handle_family="knob", knob_radius_ratio=2.0), r"DoorSpec\.knob_radius_ratio=2\.0 is out of range; allowed \[0\.7, 1\.5\]"),
        (lambda: door(handle_family="knob", knob_smooth_visual=1), r"DoorSpec\.knob_smooth_visual=1 must be true or false"),
        (lambda: door(handle_family="config_a", paddle_thickness=0.03), r"DoorSpec\.paddle_thickness=0\.03 is out of range; allowed \[0\.008, 0\.02\]"),
        (lambda: door(handle_family="config_b", paddle_height=0.01), r"DoorSpec\.paddle_height=0\.01 is out of range; allowed \[0\.022, 0\.05\]"),
        (lambda: door(handle_section="hexagon"), r"DoorSpec\.handle_section='hexagon' is not allowed; choose one of \['default', 'round', 'rectangular', 'rounded_rectangle'\]"),
        (lambda: door(handle_section="rectangular", section_aspect=2.5), r"DoorSpec\.section_aspect=2\.5 is out of range; allowed \[0\.6, 1\.8\]"),
        (lambda: door(handle_section="round", section_aspect=1.3), r"DoorSpec\.section_aspect=1\.3 must be 1\.0 for handle_section='round'"),
        (lambda: door(handle_backing="escutcheon"), r"DoorSpec\.handle_backing='escutcheon' is not allowed; choose one of \['rosette', 'back_plate', 'none'\]"),
        (lambda: door(handle_family="cuboid", curve_bend=1.0), r"DoorSpec\.curve_bend=1\.0 only applies to 'curved' handles, not 'cuboid'; leave it at its default"),
        (lambda: door(handle_family="knob", paddle_height=0.04), r"DoorSpec\.paddle_height=0\.04 only applies to config_a / config_b handles, not 'knob'"),
        (lambda: door(handle_family="config_a", handle_section="round"), r"DoorSpec\.handle_section='round' does not apply to handle_family='config_a'"),
        (lambda: button(cap_shape="concave"), r"ButtonSpec\.cap_shape='concave' is not allowed; choose one of \['flat', 'domed'\]"),
        (lambda: button(spring_stiffness=50.0), r"ButtonSpec\.spring_stiffness=50\.0 is out of range; allowed \[100\.0, 800\.0\]"),
        (lambda: A.BlockSpec(size=(0.1, 0.1, 0.1), chamfer=0.02), r"BlockSpec\.chamfer=0\.02 is out of range; allowed \[0\.0, 0\.012\]"),
        (lambda: A.BlockSpec(size=(0.08, 0.1, 0.1), chamfer=0.01), r"BlockSpec\.chamfer=0\.01 is too large for size=\(0\.08, 0\.1, 0\.1\); allowed \[0\.0, 0\.0080\]"),
    ],
)
def test_invalid_shape_fields_raise_naming_field_and_range(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def _varied_specs(n: int = 2, seed: int = 5) -> list:
    rng = np.random.default_rng(seed)
    specs = [A.sample_varied_door_spec(rng, f) for f in A.HANDLE_FAMILIES for _ in range(n)]
    specs += [A.sample_varied_button_spec(rng) for _ in range(3 * n)] + [A.sample_varied_block_spec(rng) for _ in range(3 * n)]
    # every section on every bar family, every backing, both cap shapes and the Z crank
    specs += [door(handle_family=f, handle_section=s, section_aspect=1.0 if s == "round" else 1.4) for f in A.BAR_HANDLE_FAMILIES for s in A.HANDLE_SECTIONS[1:]]
    specs += [door(handle_family="cranked", crank_position=0.6, crank_drop=0.5, handle_section=s) for s in A.HANDLE_SECTIONS]
    specs += [door(handle_backing=b) for b in A.HANDLE_BACKINGS]
    specs += [button(cap_shape="domed", button_shape=s) for s in A.BUTTON_SHAPES]
    return specs


def test_varied_shapes_are_watertight_with_consistent_winding_and_keypoints_on_the_surface():
    specs = _varied_specs()
    assert {s.section() for s in specs if isinstance(s, A.DoorSpec)} == {"round", "rectangular", "rounded_rectangle", "paddle"}
    assert {s.cap_shape for s in specs if isinstance(s, A.ButtonSpec)} == set(A.CAP_SHAPES)
    assert any(s.chamfer > 0 for s in specs if isinstance(s, A.BlockSpec))
    for spec in specs:
        geometry = A.generate(spec)
        for name, link in geometry.links.items():
            for shape in link.shapes:
                mesh = A.shape_to_trimesh(shape)
                assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0, (spec, name, shape)
        for name, (link, point) in geometry.keypoints.items():
            if name != "handle_middle":  # the lever's middle is on its axis, inside the bar
                assert _surface_distance(geometry, link, point) < 1e-3, (spec, name)


def test_shape_fields_change_the_geometry():
    def handle_bounds(spec):
        return A.link_to_trimesh(A.generate(spec).links["handle"]).bounds

    # curved: the tip drops by R (1 - cos bend) with R = L / bend
    for bend in (0.4, 0.87, 1.3):
        spec = door(handle_family="curved", curve_bend=bend)
        tip = A.generate(spec).keypoints["handle_end"][1]
        assert tip[2] == pytest.approx(-spec.handle_length / bend * (1 - np.cos(bend)))
    # cranked: the drop reaches crank_drop x L (+ half the bar); a Z's grip is below the bar
    for drop in (0.25, 0.5):
        assert handle_bounds(door(handle_family="cranked", crank_drop=drop))[0, 2] == pytest.approx(-drop * 0.12)
    z = door(handle_family="cranked", crank_position=0.6, crank_drop=0.5)
    kp = {k: p for k, (_, p) in A.generate(z).keypoints.items()}
    assert kp["handle_top"][1] > 0.6 * 0.12 and kp["handle_top"][2] == pytest.approx(-0.06 + 0.01)
    assert handle_bounds(z)[0, 2] == pytest.approx(-0.06 - 0.01) and handle_bounds(z)[1, 1] == pytest.approx(0.12)
    # knob: the ball's radius; a smooth visual has more faces, the same collision sphere
    coarse, smooth = (A.generate(door(handle_family="knob", knob_radius_ratio=1.2, knob_smooth_visual=v)).links["handle"].shapes[-1] for v in (False, True))
    assert coarse.radius == smooth.radius == pytest.approx(0.024)
    assert len(A.shape_to_trimesh(smooth).faces) >= 16 * len(A.shape_to_trimesh(coarse).faces)
    # paddles: thickness along x, height along z (config_b's root keeps its height)
    for family in ("config_a", "config_b"):
        paddle = A.generate(door(handle_family=family, paddle_thickness=0.016, paddle_height=0.04)).links["handle"].shapes[1:]
        assert {s.half_size[0] for s in paddle if isinstance(s, A.BoxShape)} == {0.008}
        assert 0.02 in {s.half_size[2] for s in paddle if isinstance(s, A.BoxShape)} and paddle[-1].radius == 0.02
    # sections: a rectangular bar's height is section_aspect x thickness; rounded corners cut its volume
    rect = door(handle_section="rectangular", section_aspect=1.5)
    rounded = door(handle_section="rounded_rectangle", section_aspect=1.5)
    assert handle_bounds(rect)[1, 2] == pytest.approx(0.015) and handle_bounds(rounded)[1, 2] == pytest.approx(0.015)
    bar = lambda spec: A.shape_to_trimesh(A.generate(spec).links["handle"].shapes[1])  # noqa: E731
    assert 0.9 * bar(rect).volume < bar(rounded).volume < 0.99 * bar(rect).volume
    # backing: rosette, back plate or nothing on the panel
    panel = lambda spec: A.generate(spec).links["door"].shapes  # noqa: E731
    assert [type(s).__name__ for s in panel(door())] == ["BoxShape", "CylinderShape"]
    assert [type(s).__name__ for s in panel(door(handle_backing="back_plate"))] == ["BoxShape", "BoxShape"]
    assert len(panel(door(handle_backing="none"))) == 1
    # domed button: the centre keeps button_height, the rim is lower
    dome = A.generate(button(cap_shape="domed"))
    assert dome.keypoints["button_center"][1][2] == pytest.approx(0.02) and dome.keypoints["button_rim"][1][2] < 0.02 - 0.005
    # chamfered block: the closed-form volume (the density's) is the mesh's
    for size, chamfer in (((0.1, 0.12, 0.14), 0.01), ((0.07, 0.16, 0.09), 0.007)):
        spec = A.BlockSpec(size=size, chamfer=chamfer)
        (shape,) = A.generate(spec).links["block"].shapes
        assert isinstance(shape, A.MeshShape) and shape.mesh.is_convex
        assert shape.mesh.volume == pytest.approx(spec.volume(), rel=1e-9) and spec.volume() < np.prod(size)
    assert A.BlockSpec(size=(0.1, 0.12, 0.14)).volume() == float(np.prod((0.1, 0.12, 0.14)))


def test_convex_meshes_get_one_hull_without_coacd(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "coacd", None)  # importing coacd now fails
    for spec in (A.BlockSpec(size=(0.1, 0.12, 0.14), chamfer=0.01), button(cap_shape="domed"), door(handle_section="rounded_rectangle")):
        meshes = [s for link in A.generate(spec).links.values() for s in link.shapes if isinstance(s, A.MeshShape)]
        assert meshes
        for shape in meshes:
            _, hull_paths = A.hull_files(shape.mesh, shape.key, root=tmp_path)
            assert len(hull_paths) == 1
            hull = trimesh.load(hull_paths[0], force="mesh")
            assert hull.volume == pytest.approx(shape.mesh.volume, rel=1e-6)
    # a non-convex mesh still needs coacd
    with pytest.raises(ImportError):
        curved = A.generate(door(handle_family="curved", curve_bend=1.2)).links["handle"].shapes[-1]
        A.hull_files(curved.mesh, curved.key, root=tmp_path)


# ----------------------------------------------------------------------- sampling, the varied group
def test_sample_families_draw_from_their_own_streams():
    from tac_maniskill.assets.__main__ import sample_specs

    sizes = lambda specs: [(s.handle_length, s.handle_thickness, s.handle_height) for s in specs]  # noqa: E731
    cuboid, cylinder = sample_specs("door_open", "cuboid", 3, 0), sample_specs("door_open", "cylinder", 3, 0)
    assert sizes(cuboid) != sizes(cylinder)
    assert not set(sizes(cuboid)) & set(sizes(cylinder))
    assert sample_specs("door_open", "cuboid", 3, 0) == cuboid  # still deterministic
    domed = sample_specs("button_press", "cylinder", 2, 0)
    assert [s.box_size for s in domed] != [s.box_size for s in sample_specs("button_press", "cuboid", 2, 0)]
    # each task its own stream too, and the random family is a stream of its own
    assert sample_specs("door_open", None, 3, 0) != sample_specs("door_open", "cuboid", 3, 0)
    assert variations.sample_rng(0, "sample", "door_open", "knob").uniform() == variations.sample_rng(0, "sample", "door_open", "knob").uniform()
    assert variations.sample_rng(0, "a").uniform() != variations.sample_rng(0, "b").uniform()
    # --space varied draws shape fields, --space sizes never does
    for task in A.TASKS:
        sized = sample_specs(task, None, 12, 1)
        assert all(s.is_default(f) for s in sized for f in type(s).SHAPE_FIELDS)
        varied = sample_specs(task, None, 12, 1, "varied")
        assert any(not s.is_default(f) for s in varied for f in type(s).SHAPE_FIELDS)
    with pytest.raises(ValueError, match=r"unknown --space 'wide'; allowed: sizes, varied"):
        sample_specs("door_open", None, 1, 0, "wide")


def test_varied_groups_span_the_shape_space():
    doors = A.load_variations("door_open", "train", "varied") + A.load_variations("door_open", "test", "varied")
    assert {s.handle_family for s in doors} == set(A.specs.VARIED_HANDLE_FAMILIES)
    assert {s.section() for s in doors} == {"round", "rectangular", "rounded_rectangle", "paddle"}
    assert {s.handle_backing for s in doors} == set(A.HANDLE_BACKINGS)
    assert {s.knob_smooth_visual for s in doors if s.handle_family == "knob"} == {True}
    assert any(s.crank_position < 1.0 for s in doors) and any(s.crank_position == 1.0 for s in doors if s.handle_family == "cranked")
    test_doors = A.load_variations("door_open", "test", "varied")
    assert len({s.handle_family for s in test_doors}) >= 5
    for field, family in (("curve_bend", "curved"), ("crank_drop", "cranked"), ("knob_radius_ratio", "knob"), ("paddle_height", "config_a"), ("section_aspect", None)):
        values = [getattr(s, field) for s in doors if family in (None, s.handle_family)]
        assert len(set(values)) > 5, field
    buttons = A.load_variations("button_press", "train", "varied")
    assert {s.cap_shape for s in buttons} == set(A.CAP_SHAPES)
    assert np.ptp([s.travel for s in buttons]) > 0.005 and np.ptp([s.spring_stiffness for s in buttons]) > 300
    blocks = A.load_variations("block_tumble", "train", "varied")
    assert 0.3 < np.mean([s.chamfer > 0 for s in blocks]) < 0.7
    ratios = [s.size[2] / s.size[0] for s in blocks]
    assert min(ratios) < 0.9 and max(ratios) > 1.8  # flatter and taller than the default group's blocks
    assert all(s.size[2] >= s.size[0] - 0.02 - 1e-9 for s in blocks)


def test_varied_group_has_its_own_stream(monkeypatch):
    full = A.make_splits("door_open")["groups"]["varied"]
    monkeypatch.setitem(variations.TASK_GROUPS, "door_open", ("varied",))
    assert A.make_splits("door_open")["groups"] == {"varied": full}
    assert A.make_splits("door_open", seed=1)["groups"]["varied"] != full


def test_cli_sample_varied_space(tmp_path, monkeypatch):
    monkeypatch.setenv("TAC_MANISKILL_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "varied"
    assert cli_main(["sample", "--task", "block_tumble", "--space", "varied", "--count", "3", "--seed", "0", "--out", str(out)]) == 0
    specs = [A.spec_from_dict(json.loads(p.read_text())) for p in sorted(out.glob("*/spec.json"))]
    assert len(specs) == 3 and {s.chamfer > 0 for s in specs} == {True, False}
    index = json.loads((out / "index.json").read_text())
    assert {e["space"] for e in index} == {"varied"}
    # a handle-only contact sheet of varied knobs
    knobs = tmp_path / "knobs"
    assert cli_main(["sample", "--task", "door_open", "--family", "knob", "--space", "varied", "--count", "2", "--out", str(knobs), "--preview-links", "handle"]) == 0
    assert _png_is_drawn(knobs / "preview.png")
    for folder in sorted(p for p in out.iterdir() if p.is_dir()):
        spec = A.spec_from_dict(json.loads((folder / "spec.json").read_text()))
        hulls_listed = json.loads((folder / "links.json").read_text())["block"]["hulls"]
        assert len(hulls_listed) == (1 if spec.chamfer > 0 else 0)
    assert _png_is_drawn(out / "preview.png")
