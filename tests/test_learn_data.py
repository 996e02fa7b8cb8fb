"""The learning dataset (Jacquard ours and real, Cornell), splits, collation and the device choice."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from jacquard.errors import DataError, JacquardError
from jacquard.formats.cornell import write_sample
from jacquard.formats.jacquard import JacquardDataset, write_scene
from jacquard.grasp import Grasp
from jacquard.learn.augment import Augment
from jacquard.learn.data import (
    CHANNELS,
    INPUT_KINDS,
    GraspDataset,
    collate,
    first_jaws,
    label_jaw,
    list_images,
)
from jacquard.learn.device import pick_device
from jacquard.learn.split import Split, make_split
from tests.conftest import make_scene_arrays

DEPTHS = ("perfect", "stereo")


@pytest.fixture
def synthetic(tmp_path: Path) -> Path:
    """Six objects, two scenes each, 64 px, through the Jacquard writer."""
    root = tmp_path / "data"
    for o in range(6):
        for k in range(2):
            write_scene(root, f"obj{o}", k, **make_scene_arrays(64, seed=10 * o + k))
    return root


def same_grasp(a: Grasp, b: Grasp, tol: float = 1e-6) -> bool:
    return np.allclose(a.normalized().as_tuple(), b.normalized().as_tuple(), atol=tol)


# --- listing --------------------------------------------------------------------------------------


def test_list_images_names_and_objects(synthetic, tmp_path):
    refs = list_images(synthetic)
    assert [r.name for r in refs] == sorted(f"{k}_obj{o}" for o in range(6) for k in range(2))
    assert all(r.object_id == r.name.split("_", 1)[1] and r.fmt == "jacquard" for r in refs)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no labelled images"):
        list_images(tmp_path / "empty")
    with pytest.raises(DataError, match="does not exist"):
        list_images(tmp_path / "nowhere")


# --- Jacquard samples -----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", INPUT_KINDS)
@pytest.mark.parametrize("depth", DEPTHS)
def test_sample_channels_and_exact_grasps(synthetic, kind, depth):
    ref = list_images(synthetic)[0]
    scene = JacquardDataset(synthetic).scene(ref.name)
    s = GraspDataset([ref], kind, size=32, depth=depth)[0]
    assert s.image.shape == (CHANNELS[kind], 32, 32) and s.image.dtype == torch.float32
    assert s.scale == 0.5 and s.offset == (0.0, 0.0) and s.mask.shape == (32, 32)
    if kind != "depth":  # RGB: the 2×2 block mean /255 − 0.5
        block = scene.rgb.reshape(32, 2, 32, 2, 3).mean(axis=(1, 3)).transpose(2, 0, 1)
        assert np.allclose(s.image[:3].numpy(), block / 255 - 0.5, atol=1 / 255)
    if kind != "rgb":  # depth: metres from the image's median depth (the table's)
        d = s.image[-1].numpy()
        raw = scene.perfect_depth if depth == "perfect" else scene.stereo_depth
        block = np.where(raw > 0, raw, np.nan).reshape(32, 2, 32, 2)
        block = np.nanmean(block, axis=(1, 3))
        assert np.allclose(d, block - np.median(block), atol=1e-4 if depth == "perfect" else 3e-3)
        assert d[s.mask].mean() < -0.01  # the 5 cm box stands above the table
    # Grasps move exactly as Grasp.resized says, and to_original brings them back.
    assert len(s.grasps) == len(scene.grasps)
    for row, g in zip(s.grasp_list(), scene.grasps, strict=True):
        assert same_grasp(row, g.resized(0.5))
        assert same_grasp(s.to_original(row), g)


def test_stereo_invalid_pixels_do_not_leak_into_depth(synthetic):
    ref = list_images(synthetic)[0]
    scene = JacquardDataset(synthetic).scene(ref.name)
    assert (scene.stereo_depth == -1.0).any()
    perfect = GraspDataset([ref], "depth", 32, "perfect")[0].image[0].numpy()
    stereo = GraspDataset([ref], "depth", 32, "stereo")[0].image[0].numpy()
    # One -1 m pixel in a 2×2 block would pull it by ~0.6 m; valid-only averaging keeps the noise level.
    assert np.abs(stereo - perfect).max() < 0.03


def test_samples_are_deterministic_per_seed_epoch_index(synthetic):
    refs = list_images(synthetic)
    aug = Augment(background_prob=1.0)
    a = GraspDataset(refs, "rgbd", 48, augment=aug, seed=3)
    b = GraspDataset(refs, "rgbd", 48, augment=aug, seed=3)
    later_first = [b[i] for i in (5, 2)]  # order does not matter
    for i, s in zip((5, 2), later_first, strict=True):
        assert torch.equal(a[i].image, s.image) and np.array_equal(a[i].grasps, s.grasps)
    a.set_epoch(1)
    assert not torch.equal(a[2].image, b[2].image)
    a.set_epoch(0)
    assert torch.equal(a[2].image, b[2].image)
    other = GraspDataset(refs, "rgbd", 48, augment=aug, seed=4)
    assert not torch.equal(other[2].image, b[2].image)


def test_augmented_grasps_go_back_to_the_file(synthetic):
    refs = list_images(synthetic)
    ds = GraspDataset(refs, "rgb", 48, augment=Augment(), seed=0)
    checked = 0
    for i, ref in enumerate(refs[:4]):
        s = ds[i]
        assert s.augmentation is not None
        originals = JacquardDataset(synthetic).scene(ref.name).grasps
        for row in s.grasp_list():
            back = s.to_original(row)
            assert any(same_grasp(back, g, 1e-6) for g in originals)
            checked += 1
    assert checked > 0


def test_collate_and_dataloader(synthetic):
    refs = list_images(synthetic)
    ds = GraspDataset(refs, "rgbd", 32, augment=Augment(), cache=True)
    loader = torch.utils.data.DataLoader(ds, batch_size=5, shuffle=False, collate_fn=collate)
    batches = list(loader)
    assert [len(b) for b in batches] == [5, 5, 2]
    b = batches[0]
    assert b.images.shape == (5, 4, 32, 32)
    assert [s.ref.name for s in b.samples] == [r.name for r in refs[:5]]
    assert all(g.shape[1] == 5 for g in b.grasps) and all(m.shape == (32, 32) for m in b.masks)
    assert torch.equal(b.images[1], ds[1].image)  # the cache gives the same sample as a fresh load
    with pytest.raises(ValueError):
        collate([])


def test_bad_files_are_named(synthetic):
    refs = list_images(synthetic)
    grasps = synthetic / "obj0" / "0_obj0_grasps.txt"
    grasps.write_text("1;2;3\n")
    with pytest.raises(DataError, match=r"0_obj0_grasps\.txt:1"):
        GraspDataset(refs, "rgb", 32)[0]
    (synthetic / "obj1" / "0_obj1_stereo_depth.tiff").unlink()
    with pytest.raises(DataError, match=r"0_obj1_stereo_depth\.tiff"):
        GraspDataset(refs, "depth", 32, "stereo")[[r.name for r in refs].index("0_obj1")]
    with pytest.raises(ValueError, match="input kind"):
        GraspDataset(refs, "rgbdx")


def test_real_samples_all_kinds_and_depths(samples_root):
    refs = list_images(samples_root)
    assert len(refs) == 48 and len({r.object_id for r in refs}) == 10
    ref = refs[0]
    scene = JacquardDataset(samples_root).scene(ref.name)
    for kind in INPUT_KINDS:
        for depth in DEPTHS:
            s = GraspDataset([ref], kind, 224, depth)[0]
            assert s.image.shape == (CHANNELS[kind], 224, 224)
            assert s.scale == 224 / 1024 and s.mask.any()
            assert torch.isfinite(s.image).all() and s.image.abs().max() <= 0.5
            if kind != "rgb":
                d = s.image[-1].numpy()
                assert np.median(d[s.mask]) < -0.005  # the object is above the table
    assert len(s.grasps) == len(scene.grasps)
    for row, g in zip(s.grasp_list(), scene.grasps, strict=True):
        assert same_grasp(s.to_original(row), g, 1e-6)


# --- our generated data ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "data"
    env = {**os.environ, "COLUMNS": "300"}
    r = subprocess.run([sys.executable, "-m", "jacquard.cli", "generate", "--objects", "builtin:2",
                        "--scenes-per-object", "1", "--resolution", "128", "--candidates", "60",
                        "--seed", "0", "--out", str(out)], capture_output=True, text=True, env=env)
    assert r.returncode in (0, 2), r.stdout + r.stderr
    return out


@pytest.mark.slow
def test_generated_dataset_loads_in_every_kind(generated):
    """(At 128 px our stereo depth is almost all invalid, which the loader inpaints.)"""
    refs = list_images(generated)
    assert refs and all(r.object_id.startswith("builtin-") for r in refs)
    for kind in INPUT_KINDS:
        for depth in DEPTHS:
            batch = collate([GraspDataset(refs, kind, 32, depth, augment=Augment())[i]
                             for i in range(len(refs))])
            assert batch.images.shape == (len(refs), CHANNELS[kind], 32, 32)
            assert torch.isfinite(batch.images).all()
            assert all(len(g) for g in batch.grasps) and all(m.any() for m in batch.masks)


# --- Cornell --------------------------------------------------------------------------------------


def write_cornell(root: Path, ids: list[str]) -> None:
    """Cornell-layout samples: 640×480 RGB, a sparse point cloud (every 4th pixel), 2 rectangles."""
    rows, cols = np.mgrid[0:480:4, 0:640:4]
    index = (rows * 640 + cols).ravel()
    z = np.where((np.abs(rows - 240) < 40) & (np.abs(cols - 320) < 60), 560.0, 600.0).ravel()
    points = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    rgb = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    for i, sid in enumerate(ids):
        inside, outside = Grasp(330.0, 250.0, 20.0 + i, 60.0, 20.0), Grasp(30.0, 200.0, 0.0, 20.0, 10.0)
        write_sample(root / "01", sid, rgb=rgb, points=points, index=index, positives=[inside, outside])


def test_cornell_centre_crop_depth_and_objects(tmp_path):
    root = tmp_path / "cornell"
    write_cornell(root, ["pcd0100", "pcd0101", "pcd0102"])
    refs = list_images(root, "cornell")
    assert [r.name for r in refs] == ["pcd0100", "pcd0101", "pcd0102"]
    assert [r.object_id for r in refs] == [r.name for r in refs]  # no z.txt: image-wise
    s = GraspDataset(refs, "rgbd", 96)[0]
    assert s.image.shape == (4, 96, 96) and s.offset == (80.0, 0.0) and s.scale == 96 / 480
    assert s.mask is None
    assert len(s.grasps) == 1  # the rectangle at x = 30 is outside the centred 480² crop
    assert same_grasp(s.to_original(s.grasp_list()[0]), Grasp(330.0, 250.0, 20.0, 60.0, 20.0))
    d = s.image[3].numpy()
    assert d[48, 48] == pytest.approx(-0.04, abs=0.005) and d[5, 5] == pytest.approx(0.0, abs=0.005)
    # Cornell's z.txt names each image's object: then splits group by it.
    (root / "z.txt").write_text("100 7 mug\n101 7 mug\n102 8 banana\n")
    refs = list_images(root, "cornell")
    assert [r.object_id for r in refs] == ["object-7", "object-7", "object-8"]
    split = make_split(refs, "object", folds=2, seed=0)
    assert {tuple(split.train), tuple(split.test)} == {("pcd0100", "pcd0101"), ("pcd0102",)}
    (root / "z.txt").write_text("100 7 mug\nbanana\n")
    with pytest.raises(DataError, match=r"z\.txt:2"):
        list_images(root, "cornell")


# --- splits ---------------------------------------------------------------------------------------


def test_object_split_is_disjoint_covering_and_seeded(synthetic, tmp_path):
    refs = list_images(synthetic)
    obj = {r.name: r.object_id for r in refs}
    splits = [make_split(refs, "object", folds=3, fold=f, seed=1) for f in range(3)]
    tested = [n for s in splits for n in s.test]
    assert sorted(tested) == sorted(obj)  # every image is tested exactly once over the folds
    for s in splits:
        assert s.test and s.train and sorted(s.train + s.test) == sorted(obj)
        assert not {obj[n] for n in s.train} & {obj[n] for n in s.test}  # object-disjoint
    assert make_split(refs, "object", 3, 1, seed=1) == splits[1]
    assert any(make_split(refs, "object", 3, 0, seed=s).test != splits[0].test for s in range(2, 6))
    path = splits[2].save(tmp_path / "run" / "split.json")
    assert Split.load(path) == splits[2]
    assert [r.name for r in splits[2].select(refs, "test")] == splits[2].test


def test_image_split_may_share_objects(synthetic):
    refs = list_images(synthetic)
    s = make_split(refs, "image", folds=4, fold=0, seed=0)
    assert len(s.test) == 3 and len(s.train) == 9
    folds = [set(make_split(refs, "image", 4, f, 0).test) for f in range(4)]
    assert set.union(*folds) == {r.name for r in refs} and sum(map(len, folds)) == len(refs)


def test_split_errors(synthetic, tmp_path):
    refs = list_images(synthetic)
    with pytest.raises(DataError, match="6 objects cannot fill 7 folds") as e:
        make_split(refs, "object", folds=7)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="fold must be"):
        make_split(refs, folds=3, fold=3)
    bad = tmp_path / "split.json"
    Split("object", 5, 0, 0, ["0_obj0"], []).save(bad)
    with pytest.raises(DataError, match="empty test part"):
        Split.load(bad)
    bad.write_text("{not json")
    with pytest.raises(DataError, match="invalid JSON"):
        Split.load(bad)
    stale = Split("object", 2, 0, 0, ["0_obj0"], ["0_gone"])
    with pytest.raises(DataError, match="not in this dataset"):
        stale.select(refs, "test")


# --- device ---------------------------------------------------------------------------------------


def test_pick_device():
    assert pick_device("cpu") == torch.device("cpu")
    assert pick_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(JacquardError, match="expected one of"):
        pick_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(JacquardError, match="no CUDA GPU"):
            pick_device("cuda")
    else:
        assert pick_device("cuda").type == "cuda"
        with pytest.raises(JacquardError, match="only"):
            pick_device(f"cuda:{torch.cuda.device_count()}")


def test_cached_samples_equal_fresh_loads_across_epochs(synthetic):
    """The cache keeps the image before augmentation: later epochs augment it anew, as a fresh load does."""
    refs = list_images(synthetic)[:3]
    cached = GraspDataset(refs, "rgbd", 32, augment=Augment(), seed=4, cache=True)
    fresh = GraspDataset(refs, "rgbd", 32, augment=Augment(), seed=4, cache=False)
    images = []
    for epoch in range(3):
        cached.set_epoch(epoch)
        fresh.set_epoch(epoch)
        for i in range(len(refs)):
            a, b = cached[i], fresh[i]
            assert torch.equal(a.image, b.image)
            assert np.array_equal(a.grasps, b.grasps)
            images.append(a.image)
    assert not torch.equal(images[0], images[len(refs)])  # epochs differ: the cache did not freeze them


def test_label_jaw_is_the_first_jaw_of_each_position(tmp_path):
    """Jacquard writes a position's jaw variants as consecutive rows, the pass-1 (2 cm) jaw first: the
    jaw a detector writes is the median of those first rows, not of every row (which the wider
    variants would pull up) and not half the opening."""
    rows = np.array([[10, 10, 5, 30, 20], [10, 10, 5, 30, 10], [10, 10, 5, 30, 40], [10, 10, 5, 30, 60],
                     [20, 12, 5, 30, 20], [20, 12, 5, 30, 40], [30, 30, -5, 20, 30]], dtype=float)
    assert first_jaws(rows).tolist() == [20.0, 20.0, 30.0]
    for k in range(2):
        arrays = make_scene_arrays(64, seed=k)
        arrays["grasps"] = [Grasp(*row) for row in rows]
        write_scene(tmp_path, "box", k, **arrays)
    data = GraspDataset(list_images(tmp_path), "depth", size=32)
    assert label_jaw(data) == pytest.approx(20.0 * 32 / 64 / 32)  # 10 input px of 32
    assert np.median(rows[:, 4]) * 32 / 64 / 32 != label_jaw(data)
    assert label_jaw(GraspDataset([], "depth", size=32)) is None

