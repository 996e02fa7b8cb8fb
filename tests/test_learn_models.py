"""The grasp detectors: angle encoding, the paper's loss, torchvision weights, GR-ConvNet maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from jacquard.errors import DataError
from jacquard.grasp import Grasp, angle_difference
from jacquard.learn.alexnet import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    AlexNetGrasp,
    load_pretrained_alexnet,
    min_annotation_loss,
)
from jacquard.learn.data import Batch
from jacquard.learn.encoding import decode_angle, decode_vectors, encode_angle, encode_grasps
from jacquard.learn.grconv import GRConvNet, draw_targets, maps_to_grasps
from jacquard.learn.models import (
    DEFAULT_INPUT_SIZE,
    build_model,
    load_checkpoint_state,
    model_from_config,
)
from jacquard.metrics import is_correct

KINDS = {"rgb": 3, "depth": 1, "rgbd": 4}


def batch_of(images: torch.Tensor, grasps: list[np.ndarray]) -> Batch:
    return Batch(images=images, grasps=grasps, masks=[None] * len(grasps), samples=[])


# --- angle encoding -------------------------------------------------------------------------------
def test_angle_encoding_round_trip_modulo_180():
    special = [0.0, 89.99, -89.99, 90.0, -90.0, 45.0, -45.0, 179.99, -179.99, 180.0, 270.0, 1e-9, -1e-9]
    theta = np.concatenate([special, np.random.default_rng(0).uniform(-720, 720, 2000)])
    decoded = decode_angle(*encode_angle(theta).T)
    assert np.all((decoded > -90.0) & (decoded <= 90.0))
    errors = [angle_difference(a, b) for a, b in zip(decoded, theta, strict=True)]
    assert max(errors) < 1e-9
    # θ and θ + 180° are the same grasp, so the same code; ±90° both decode to 90°.
    assert np.allclose(encode_angle(theta), encode_angle(theta + 180.0), atol=1e-12)
    assert decode_angle(*encode_angle(-90.0)) == pytest.approx(90.0)
    assert decode_angle(*encode_angle(-89.99)) == pytest.approx(-89.99)
    # 89.99° and −89.99° are 0.02° apart: their codes are close, unlike the angles themselves.
    assert np.linalg.norm(encode_angle(89.99) - encode_angle(-89.99)) < 1e-3


def test_grasp_vector_round_trip():
    grasps = np.array([[10.25, 200.5, 89.99, 40.0, 20.0], [0.0, 223.0, -90.0, 3.5, 1.5],
                       [111.5, 7.0, 12.3, 150.0, 30.0]])
    vectors = encode_grasps(grasps, 224)
    assert vectors.shape == (3, 6)
    assert vectors[0, 0] == pytest.approx(10.75 / 224) and vectors[0, 2] == pytest.approx(40 / 224)
    for g, want in zip(decode_vectors(vectors, 224), grasps, strict=True):
        assert np.allclose([g.x, g.y, g.opening, g.jaw], want[[0, 1, 3, 4]], atol=1e-9)
        assert angle_difference(g.theta, want[2]) < 1e-9


# --- the paper's loss -----------------------------------------------------------------------------
def test_min_annotation_loss_hand_computed_and_gradient_goes_to_nearest():
    size = 10
    # Annotation A encodes to (0.5, 0.5, 0.5, 0.2, 1, 0); B to (0, 0, 1, 1, -1, 0).
    a = [4.5, 4.5, 0.0, 5.0, 2.0]
    b = [-0.5, -0.5, 90.0, 10.0, 10.0]
    predicted = torch.tensor([[0.5, 0.5, 0.5, 0.2, 1.0, 0.1],  # 0.01 from A, 5.4 from B
                              [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # 3 from B
                              [0.3, 0.3, 0.3, 0.3, 0.3, 0.3]],  # no annotation: left out
                             dtype=torch.float64, requires_grad=True)
    grasps = [np.array([b, a]), np.array([b]), np.zeros((0, 5))]
    loss = min_annotation_loss(predicted, grasps, size)
    assert loss.item() == pytest.approx((0.01 + 3.0) / 2)
    loss.backward()
    want = torch.zeros(3, 6, dtype=torch.float64)
    want[0, 5] = 2 * 0.1 / 2  # only towards A, the nearest: B's pull on every other output is absent
    want[1] = 2 * (torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]) - torch.tensor([0, 0, 1, 1, -1, 0.0])) / 2
    assert torch.allclose(predicted.grad, want)
    # No image with annotations: a zero that still backpropagates.
    empty = min_annotation_loss(predicted, [np.zeros((0, 5))] * 3, size)
    assert empty.item() == 0.0 and empty.requires_grad


# --- torchvision weights --------------------------------------------------------------------------
# torchvision's AlexNet (from its documentation): names and shapes, independent of our own layers.
TORCHVISION_ALEXNET = {
    "features.0.weight": (64, 3, 11, 11), "features.0.bias": (64,),
    "features.3.weight": (192, 64, 5, 5), "features.3.bias": (192,),
    "features.6.weight": (384, 192, 3, 3), "features.6.bias": (384,),
    "features.8.weight": (256, 384, 3, 3), "features.8.bias": (256,),
    "features.10.weight": (256, 256, 3, 3), "features.10.bias": (256,),
    "classifier.1.weight": (4096, 9216), "classifier.1.bias": (4096,),
    "classifier.4.weight": (4096, 4096), "classifier.4.bias": (4096,),
    "classifier.6.weight": (1000, 4096), "classifier.6.bias": (1000,),
}


@pytest.fixture(scope="module")
def torchvision_file(tmp_path_factory):
    g = torch.Generator().manual_seed(3)
    state = {k: torch.randn(shape, generator=g) for k, shape in TORCHVISION_ALEXNET.items()}
    path = tmp_path_factory.mktemp("tv") / "alexnet-owt.pth"
    torch.save(state, path)
    return path, state


@pytest.mark.parametrize("kind", ["rgbd", "rgb", "depth"])
def test_load_torchvision_alexnet_state_dict(torchvision_file, kind):
    path, state = torchvision_file
    torch.manual_seed(0)
    model = AlexNetGrasp(kind, 96, hidden=32)
    head_before = {k: v.clone() for k, v in model.head.state_dict().items()}
    loaded = load_pretrained_alexnet(model, path)
    assert sorted(loaded) == sorted(k for k in TORCHVISION_ALEXNET if k.startswith("features."))
    own = model.state_dict()
    for name in loaded:
        if name not in ("features.0.weight", "features.0.bias"):
            assert torch.equal(own[name], state[name]), name
    conv1, imagenet = own["features.0.weight"], state["features.0.weight"]
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    blue = (imagenet / std)[:, 2]
    if kind == "depth":
        assert torch.allclose(conv1[:, 0], blue)
        assert torch.equal(own["features.0.bias"], state["features.0.bias"])
    else:
        assert torch.allclose(conv1[:, :3], imagenet / std)
    if kind == "rgbd":
        assert torch.allclose(conv1[:, 3], blue)  # the depth channel got the blue filters
    for k, v in model.head.state_dict().items():  # the classifier is ignored, the head untouched
        assert torch.equal(v, head_before[k])


def test_pretrained_conv1_on_our_rgb_equals_imagenet_conv1_on_imagenet_normalised_rgb(torchvision_file):
    """The folded conv1 sees ``v − ½`` and answers what ImageNet's conv1 answers on ``(v − mean)/std``."""
    path, state = torchvision_file
    model = AlexNetGrasp("rgb", 96, hidden=32)
    load_pretrained_alexnet(model, path)
    v = torch.rand(1, 3, 96, 96, generator=torch.Generator().manual_seed(5))
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    conv = model.features[0]
    ours = conv(v - 0.5)
    imagenet = torch.nn.functional.conv2d((v - mean) / std, state["features.0.weight"],
                                          state["features.0.bias"], stride=conv.stride, padding=conv.padding)
    inner = (slice(None), slice(None), slice(1, -1), slice(1, -1))  # away from the zero padding
    assert torch.allclose(ours[inner], imagenet[inner], atol=1e-3 * float(imagenet.abs().max()))
    assert not torch.allclose(conv(v - 0.5)[inner], torch.nn.functional.conv2d(
        v - 0.5, state["features.0.weight"], state["features.0.bias"], stride=conv.stride,
        padding=conv.padding)[inner], atol=1e-2)  # without the fold the answer would differ


def test_load_pretrained_rejects_files_that_are_not_alexnet(tmp_path, torchvision_file):
    model = AlexNetGrasp("rgb", 96, hidden=32)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    text = tmp_path / "notes.pth"
    text.write_text("not weights\n")
    other = tmp_path / "grconv.pth"
    torch.save(GRConvNet("rgb", 64).state_dict(), other)
    wrong_shape = tmp_path / "wrong.pth"
    state = dict(torchvision_file[1])
    state["features.3.weight"] = torch.zeros(192, 64, 3, 3)
    torch.save(state, wrong_shape)
    for path, words in ((text, "not a PyTorch state dict"), (other, "not a torchvision AlexNet"),
                        (wrong_shape, "features.3.weight has shape (192, 64, 3, 3)")):
        with pytest.raises(DataError) as info:
            load_pretrained_alexnet(model, path)
        assert str(path) in str(info.value) and words in str(info.value)
        assert "\n" not in str(info.value)
    for k, v in model.state_dict().items():
        assert torch.equal(v, before[k]), k


# --- GR-ConvNet maps ------------------------------------------------------------------------------
@pytest.mark.parametrize("grasp", [
    (100.3, 80.7, 30.0, 60.0, 20.0),
    (50.0, 150.5, 89.99, 40.0, 30.0),
    (160.2, 120.9, -90.0, 90.0, 10.0),
    (112.0, 112.0, -89.99, 12.0, 40.0),
    (70.6, 60.1, 0.0, 8.0, 4.0),
])
def test_grconv_targets_round_trip_to_the_rectangle(grasp):
    size, max_opening = 224, 112.0
    maps = draw_targets(np.array([grasp]), size, max_opening)
    x, y, theta, opening, _ = grasp
    quality, cos2t, sin2t, width = maps
    owned = quality > 0
    assert 0.9 < quality.max() <= 1.0  # the peak is 1 at the (sub-pixel) centre
    assert np.allclose(cos2t[owned], math.cos(math.radians(2 * theta)), atol=1e-6)
    assert np.allclose(sin2t[owned], math.sin(math.radians(2 * theta)), atol=1e-6)
    assert np.allclose(width[owned], opening / max_opening) and not width[~owned].any()
    # Only the central third of the length is marked: a point at 0.3 × opening along the closing
    # direction is outside, while the centre is inside.
    t = math.radians(theta)
    far = (round(x + 0.3 * opening * math.cos(t)), round(y + 0.3 * opening * math.sin(t)))
    if opening / 6 > 2.5:
        assert quality[far[1], far[0]] == 0.0
    assert quality[round(y), round(x)] > 0.5
    (g,) = maps_to_grasps(torch.from_numpy(maps)[None], 1, max_opening)[0]
    assert math.hypot(g.x - x, g.y - y) < 1.0
    assert angle_difference(g.theta, theta) < 1.0
    assert g.opening == pytest.approx(opening, abs=1e-3) and g.jaw == pytest.approx(opening / 2, abs=1e-3)


def test_grconv_writes_the_jaw_it_was_given():
    """``jaw`` (a fraction of the input size, set from the training labels) is every grasp's jaw; a
    model without it (a run trained before the option) writes half the opening, and both rebuild
    from their configs as they were."""
    maps = torch.from_numpy(draw_targets(np.array([[40.0, 40.0, 20.0, 50.0, 20.0]]), 128, 64.0))[None]
    (g,) = maps_to_grasps(maps, 1, 64.0, jaw_px=9.0)[0]
    assert g.jaw == 9.0 and g.opening == pytest.approx(50.0, abs=1e-3)
    model = build_model("grconv", "depth", 64, jaw=0.125)
    images = torch.zeros(2, 1, 64, 64)
    assert all(p.jaw == pytest.approx(8.0) for p in model.predict(images))
    rebuilt = model_from_config(model.config())
    assert rebuilt.options["jaw"] == 0.125
    before = {"blocks": 3, "max_opening": 0.5, "blur_sigma": 2.0}
    old = model_from_config({**model.config(), "options": before})
    assert "jaw" not in old.options
    assert all(p.jaw == pytest.approx(p.opening / 2) for p in old.predict(images))
    with pytest.raises(ValueError, match="jaw"):
        build_model("grconv", "depth", 64, jaw=0.0)


def test_grconv_top_k_finds_each_rectangle():
    grasps = np.array([[40.0, 40.0, 20.0, 50.0, 20.0], [90.0, 100.0, -60.0, 30.0, 14.0]])
    maps = torch.from_numpy(draw_targets(grasps, 128, 64.0))[None]
    (top,) = maps_to_grasps(maps, 5, 64.0)
    assert 2 <= len(top) <= 5
    for want in grasps:
        best = min(top[:2], key=lambda g: math.hypot(g.x - want[0], g.y - want[1]))
        assert math.hypot(best.x - want[0], best.y - want[1]) < 1.0
        assert angle_difference(best.theta, want[2]) < 1.0
        assert best.opening == pytest.approx(want[3], abs=1e-3)
    assert top[0].x == maps_to_grasps(maps, 1, 64.0)[0][0].x  # top-1 is the first of top-k


# --- both models ----------------------------------------------------------------------------------
def synthetic_batch(kind: str, size: int, count: int = 3) -> Batch:
    """Images with a bright bar where the one annotated grasp is."""
    rng = np.random.default_rng(7)
    images = torch.zeros(count, KINDS[kind], size, size)
    grasps = []
    for i in range(count):
        x, y = rng.uniform(0.3, 0.7, 2) * size
        theta = rng.uniform(-90, 90)
        grasps.append(np.array([[x, y, theta, size * 0.3, size * 0.12]]))
        cols, rows = np.meshgrid(np.arange(size) - x, np.arange(size) - y)
        t = math.radians(theta)
        across = np.abs(-cols * math.sin(t) + rows * math.cos(t))
        bar = (across < size * 0.08) & (np.hypot(cols, rows) < size * 0.2)
        images[i, :, torch.from_numpy(bar)] = 0.5
    return batch_of(images, grasps)


@pytest.fixture
def one_thread():
    """One torch thread: on a shared 2-core machine, two threads are several times slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize(("name", "options", "lr"), [
    ("grconv", {"blocks": 1}, 2e-3),
    ("alexnet", {"hidden": 64, "dropout": 0.0}, 5e-4),
])
def test_models_overfit_a_tiny_batch(one_thread, name, options, lr):
    """A few seconds each: the loss falls by more than 50× and the predictions are correct by the
    rectangle metric on the images trained on."""
    torch.manual_seed(0)
    model = build_model(name, "rgbd", 64, **options)
    batch = synthetic_batch("rgbd", 64)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    first = model.loss(batch).item()
    for _ in range(150):
        optimiser.zero_grad()
        loss = model.loss(batch)
        loss.backward()
        optimiser.step()
    assert loss.item() < first / 50, (first, loss.item())
    predicted = model.predict(batch.images)
    assert model.training  # predict ran in eval mode and restored the mode
    for g, want in zip(predicted, batch.grasps, strict=True):
        assert math.hypot(g.x - want[0, 0], g.y - want[0, 1]) < 2.0
        assert is_correct(g, [Grasp(*want[0])])


@pytest.mark.parametrize("name", ["grconv", "alexnet"])
@pytest.mark.parametrize("kind", ["rgb", "depth", "rgbd"])
def test_shapes_config_and_checkpoint_for_every_input_kind(name, kind):
    torch.manual_seed(1)
    model = build_model(name, kind, 64)
    images = torch.randn(2, KINDS[kind], 64, 64)
    out = model(images)
    assert out.shape == ((2, 4, 64, 64) if name == "grconv" else (2, 6))
    predicted = model.predict(images)
    assert len(predicted) == 2 and all(g.opening >= 1.0 and g.jaw > 0 for g in predicted)
    batch = batch_of(images, [np.array([[30.0, 20.0, 45.0, 20.0, 10.0]])] * 2)
    assert model.loss(batch).ndim == 0
    with pytest.raises(ValueError, match="takes images"):
        model.predict(torch.zeros(1, KINDS[kind] + 1, 64, 64))
    # The config rebuilds the same model; its weights load into it.
    rebuilt = model_from_config(model.config())
    assert rebuilt.config() == model.config()
    load_checkpoint_state(rebuilt, model.state_dict())
    rebuilt.eval()
    model.eval()
    assert torch.equal(rebuilt(images), model(images))


def test_checkpoint_of_another_model_or_input_kind_is_a_one_line_error():
    rgbd = build_model("grconv", "rgbd", 64)
    for config in ({"name": "grconv", "input_kind": "rgb", "input_size": 64},
                   {"name": "alexnet", "input_kind": "rgbd", "input_size": 64}):
        model = model_from_config(config)
        before = {k: v.clone() for k, v in model.state_dict().items()}
        with pytest.raises(DataError) as info:
            load_checkpoint_state(model, rgbd.state_dict(), source="run/checkpoint.pt")
        message = str(info.value)
        assert message.startswith("run/checkpoint.pt: the weights are not those of a")
        assert "\n" not in message
        if config["input_kind"] == "rgb":
            assert "down1.0.weight has shape (32, 4, 5, 5), the model's is (32, 3, 5, 5)" in message
        else:
            assert "missing features.0.weight" in message
        assert all(torch.equal(v, before[k]) for k, v in model.state_dict().items())
    with pytest.raises(DataError, match="unknown model 'resnet'"):
        model_from_config({"name": "resnet", "input_kind": "rgb", "input_size": 64}, source="c.json")
    with pytest.raises(DataError, match=r"c\.json: not a model config"):
        model_from_config({"name": "grconv"}, source="c.json")
    with pytest.raises(ValueError, match="unknown input kind"):
        build_model("grconv", "ir")


def test_defaults_and_documented_parameter_counts():
    assert DEFAULT_INPUT_SIZE == {"grconv": 224, "alexnet": 224}
    counts = {(name, kind): build_model(name, kind).parameter_count()
              for name in ("grconv", "alexnet") for kind in KINDS}
    assert counts == {
        ("grconv", "rgb"): 1_154_116, ("grconv", "depth"): 1_152_516, ("grconv", "rgbd"): 1_154_916,
        ("alexnet", "rgb"): 7_454_534, ("alexnet", "depth"): 7_439_046, ("alexnet", "rgbd"): 7_462_278,
    }
    assert build_model().name == "grconv" and build_model().input_kind == "rgbd"
    assert build_model("alexnet").input_size == 224


def test_same_seed_same_model():
    torch.manual_seed(5)
    a = build_model("grconv", "rgb", 64)
    torch.manual_seed(5)
    b = build_model("grconv", "rgb", 64)
    assert all(torch.equal(a.state_dict()[k], b.state_dict()[k]) for k in a.state_dict())
