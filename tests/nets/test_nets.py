"""The networks: exact parameter counts, redtail's shapes, SReLU, heads, init."""

import json
import math

import pytest
import torch

from trailnav import nets
from trailnav.errors import BadInputError
from trailnav.nets.layers import InputNorm, SReLU, count_params

# redtail-spec section 1.7 (derived from the prototxts) and our documented baselines.
EXPECTED_PARAMS = {
    "trailnet": 11_270_022,
    "trailnet-gap": 11_174_790,
    "giusti": 922_019,
    "resnet18": 11_179_590,
    "resnet18-3class": 11_178_051,  # resnet18 less its 512->3 lateral head (1,539)
    "mini-alexnet": 27_521_414,
    "squeezenet": 738_502,
}


@pytest.mark.parametrize("arch", nets.ARCHS)
def test_parameter_counts_and_info(arch):
    info = nets.arch_info(arch)
    assert info["params"] == EXPECTED_PARAMS[arch]
    assert count_params(nets.build(arch)) == EXPECTED_PARAMS[arch]
    assert info["input"] == [3, 180, 320]
    assert info["outputs"] == (3 if arch in ("giusti", "resnet18-3class") else 6)


def test_resnet18_3class_is_resnet18_with_the_orientation_head_only(tmp_path):
    """The disturbance experiment's 3-class ResNet-18 (Fig. 7): the same trunk as resnet18 (same state-dict keys
    and shapes but the missing lateral head), one 512->3 head, 3 logits per frame, and its weights file loads
    back as a 3-output network."""
    from trailnav.deploy.weights import load_for_inference, save_weights

    m3, m6 = nets.build("resnet18-3class", seed=0), nets.build("resnet18", seed=0)
    s3, s6 = m3.state_dict(), m6.state_dict()
    assert set(s6) - set(s3) == {"head_lo.weight", "head_lo.bias"} and set(s3) <= set(s6)
    assert all(s3[k].shape == s6[k].shape for k in s3)
    assert m3.head_lo is None and tuple(m3.head_vo.weight.shape) == (3, 512)
    assert any(isinstance(mod, torch.nn.BatchNorm2d) for mod in m3.modules())
    with torch.no_grad():
        assert m3(torch.rand(4, 3, 180, 320) * 255).shape == (4, 3)
    p = save_weights(tmp_path / "r3.safetensors", m3, "resnet18-3class", provenance={"source": "test"})
    back, meta = load_for_inference(p)
    assert meta["arch"] == "resnet18-3class" and back.outputs == 3 and meta["outputs"] == 3


def test_model_list_shows_the_3class_resnet18():
    from typer.testing import CliRunner

    from trailnav.cli import app

    r = CliRunner().invoke(app, ["model", "list", "--json"])
    assert r.exit_code == 0, r.output
    rows = {json.loads(line)["arch"]: json.loads(line) for line in r.output.splitlines() if line.strip()}
    assert rows["resnet18-3class"]["outputs"] == 3 and rows["resnet18-3class"]["params"] == 11_178_051
    # the detectors are listed too, as task "detect" (redtail's YOLO: 1470 outputs, 7x7x30)
    assert rows["yolo-redtail"]["task"] == "detect" and rows["yolo-redtail"]["outputs"] == 1470
    assert rows["trailnet"]["task"] == "trail" and rows["yolo-small"]["task"] == "detect"


def test_trailnet_stage1_and_conv_counts():
    # srelu-resnet-18 (stage 1, one 512->3 head) and the conv-only count of the spec.
    assert count_params(nets.build("trailnet-gap", outputs=3)) == 11_173_251
    m = nets.build("trailnet")
    convs = sum(p.numel() for n, mod in m.named_modules() if isinstance(mod, torch.nn.Conv2d)
                for p in mod.parameters())
    assert convs == 11_171_712
    assert not any(isinstance(mod, torch.nn.BatchNorm2d) for mod in m.modules())
    assert all(mod.bias is not None for mod in m.modules() if isinstance(mod, torch.nn.Conv2d))


def test_trailnet_feature_map_sizes():
    m = nets.build("trailnet", seed=0)
    with torch.no_grad():
        maps = m.feature_maps(torch.full((1, 3, 180, 320), 128.0))
    shapes = {k: tuple(v.shape[1:]) for k, v in maps.items()}
    assert shapes == {"conv1": (64, 87, 157), "pool1": (64, 43, 78), "res1": (64, 43, 78),
                      "res2": (128, 22, 39), "res3": (256, 11, 20), "res4": (512, 6, 10), "pool_avg": (512, 4, 8)}
    assert m.head_vo.in_features == m.head_lo.in_features == 16384


def test_trailnet_downsampling_block_strides_second_conv():
    block = nets.build("trailnet").layer2[0]
    assert block.conv1.stride == (1, 1) and block.conv2.stride == (2, 2)
    assert block.downsample[0].kernel_size == (1, 1) and block.downsample[0].stride == (2, 2)
    assert block.downsample[0].bias is not None
    std = nets.build("resnet18").layer2[0]
    assert std.conv1.stride == (2, 2) and std.conv2.stride == (1, 1)


def test_srelu_and_input_norm():
    x = torch.tensor([-3.0, -1.0, -0.5, 0.0, 2.0])
    assert SReLU()(x).tolist() == [-1.0, -1.0, -0.5, 0.0, 2.0]
    assert InputNorm()(torch.tensor([0.0, 128.0, 255.0])).tolist() == [-0.5, 0.0, 0.49609375]
    m = nets.build("trailnet")
    assert sum(isinstance(mod, SReLU) for mod in m.modules()) == 17  # as the spec counts
    assert not any(isinstance(mod, torch.nn.ReLU) for mod in m.modules())


def test_srelu_gradient_passes_below_zero():
    x = torch.tensor([-0.5, -2.0], requires_grad=True)
    SReLU()(x).sum().backward()
    assert x.grad.tolist() == [1.0, 0.0]


@pytest.mark.parametrize("arch", nets.ARCHS)
def test_heads_sum_to_one(arch):
    m = nets.build(arch, seed=1)
    x = torch.rand(2, 3, 180, 320) * 255
    with torch.no_grad():
        logits = m(x)
        probs = nets.probabilities(logits)
    assert logits.shape == probs.shape == (2, m.outputs)
    assert torch.allclose(probs.reshape(2, -1, 3).sum(-1), torch.ones(2, m.outputs // 3), atol=1e-6)
    with torch.no_grad():  # the first head alone is the orientation softmax
        vo = torch.softmax(m.head_vo(_feat(m, x)), -1)
    assert torch.allclose(vo, probs[:, :3], atol=1e-6)


def test_deploy_wrapper_is_the_per_head_softmax_of_probabilities():
    m = nets.build("trailnet", seed=1).eval()
    x = torch.rand(2, 3, 180, 320) * 255
    with torch.no_grad():
        assert torch.equal(nets.WithProbabilities(m)(x), nets.probabilities(m(x)))
        bf16 = nets.probabilities(m(x).bfloat16())  # a bf16 network's logits: the softmax runs in float32
    assert bf16.dtype == torch.float32
    with pytest.raises(ValueError, match="3 or 6 columns"):
        nets.probabilities(torch.zeros(1, 4))


def _feat(m, x):
    # The vector the heads read, for the non-ResNet nets: capture it with a hook on head_vo.
    seen = {}
    h = m.head_vo.register_forward_hook(lambda mod, inp, out: seen.setdefault("f", inp[0]))
    m(x)
    h.remove()
    return seen["f"]


def test_caffe_xavier_init_bounds():
    m = nets.build("trailnet", seed=0)
    for mod in (m.conv1, m.layer4[1].conv2, m.head_lo):
        fan_in = mod.weight[0].numel()
        a = math.sqrt(3.0 / fan_in)
        w = mod.weight.detach()
        assert w.abs().max() <= a and w.abs().max() > 0.95 * a  # uniform on (-a, a)
        assert abs(w.std().item() - a / math.sqrt(3)) < 0.05 * a
        assert torch.count_nonzero(mod.bias) == 0


def test_seed_reproducible():
    a, b, c = (nets.build("giusti", seed=s) for s in (3, 3, 4))
    assert torch.equal(a.head_vo.weight, b.head_vo.weight)
    assert not torch.equal(a.head_vo.weight, c.head_vo.weight)


def test_unknown_arch_is_a_clear_error():
    with pytest.raises(BadInputError, match="unknown network 'vgg'"):
        nets.build("vgg")


def test_mini_alexnet_runs_in_bfloat16():
    """The torch-bf16 backend casts the whole network; its LRN has to work there (it used to raise)."""
    m = nets.build("mini-alexnet", seed=0).eval()
    x = torch.rand(1, 3, 180, 320) * 255
    with torch.no_grad():
        ref = m(x).float()
        out = m.to(torch.bfloat16)(x.to(torch.bfloat16)).float()
    assert torch.isfinite(out).all() and torch.allclose(out, ref, atol=0.1, rtol=0.1)


@pytest.mark.parametrize("arch", ["giusti", "mini-alexnet", "squeezenet", "trailnet"])
def test_untrained_networks_see_their_input(arch):
    """Without batch norm a poor init makes the logits the same for every image, and training never starts
    (squeezenet sat at chance in a Table I run). At init, a bright-left and a bright-right frame must differ."""
    x = torch.full((2, 3, 180, 320), 60.0)
    x[0, :, :, :160] = 200.0
    x[1, :, :, 160:] = 200.0
    with torch.no_grad():
        y = nets.build(arch, seed=0).eval()(x)
    assert (y[0] - y[1]).abs().max() > 1e-3


def test_mirror_permutation_swaps_left_and_right_per_head():
    assert nets.mirror_permutation(6) == [2, 1, 0, 5, 4, 3]
    assert nets.mirror_permutation(3) == [2, 1, 0]
    with pytest.raises(ValueError):
        nets.mirror_permutation(4)


@pytest.mark.parametrize("arch,outputs", [("trailnet", 6), ("giusti", 3)])
def test_mirror_averaged_is_the_mean_of_both_views_and_mirror_symmetric(arch, outputs):
    model = nets.build(arch, seed=3)
    avg = nets.MirrorAveraged(model).eval()
    x = torch.rand(2, 3, 180, 320) * 255
    perm = nets.mirror_permutation(outputs)
    with torch.no_grad():
        by_hand = (model(x) + model(x.flip(-1))[:, perm]) / 2
        got, got_mirrored = avg(x), avg(x.flip(-1))
        plain, plain_mirrored = model(x), model(x.flip(-1))
    assert avg.outputs == outputs and avg.arch == arch
    assert torch.allclose(got, by_hand, atol=1e-5)
    # the averaged net sees a frame and its mirror as mirror images of one another; the bare net does not
    assert torch.allclose(got_mirrored, got[:, perm], atol=1e-5)
    assert not torch.allclose(plain_mirrored, plain[:, perm], atol=1e-3)
