"""The detectors: redtail's yolo-relu to the parameter (spec 3.2, A4), yolo-small's shape and layout, and how
both are registered beside the trail networks."""

import pytest
import torch
from torch import nn

from trailnav import nets
from trailnav.errors import BadInputError
from trailnav.nets.detector import activate, to_redtail_layout
from trailnav.nets.yolo import conv_fc_params


def _meta(arch):
    with torch.device("meta"):
        return nets.build(arch)


def test_yolo_redtail_parameters_are_the_specs():
    m = _meta("yolo-redtail")
    assert conv_fc_params(m) == 61_649_534  # redtail-spec A4
    assert nets.count_params(m) == 61_675_902  # with the 24 batch norms' gamma and beta (spec 3.2)
    assert sum(p.numel() for p in m.fc25.parameters()) == 1_506_750
    convs = [c for c in m.modules() if isinstance(c, nn.Conv2d)]
    bns = [b for b in m.modules() if isinstance(b, nn.BatchNorm2d)]
    assert len(convs) == len(bns) == 24 and all(c.bias is None for c in convs)
    assert all(b.eps == 1e-5 for b in bns)
    assert not any(isinstance(a, nn.LeakyReLU) for a in m.modules())
    assert sum(isinstance(a, nn.ReLU) for a in m.modules()) == 24
    assert m.features.conv22.stride == (2, 2) and m.features.conv1.kernel_size == (7, 7)


def test_yolo_redtail_shapes_and_input_scale():
    """448x448 in, 1024x7x7 after conv24 (the stride-2 conv22 makes 7x7), 1470 out; conv1 sees x/256."""
    m = nets.build("yolo-redtail", seed=0)
    seen = {}
    # (a forward hook that returns a value replaces the output: update() returns None)
    m.features.conv1.register_forward_hook(lambda mod, inp, out: seen.update({"in": inp[0].clone()}))
    m.features.relu24.register_forward_hook(lambda mod, inp, out: seen.update({"c24": out.shape}))
    m.features.pool16.register_forward_hook(lambda mod, inp, out: seen.update({"p16": out.shape}))
    x = torch.full((1, 3, 448, 448), 128.0)
    with torch.no_grad():
        y = m(x)
    assert y.shape == (1, 1470)
    assert seen["p16"] == (1, 1024, 14, 14) and seen["c24"] == (1, 1024, 7, 7)
    assert torch.equal(seen["in"], torch.full_like(x, 0.5))


def test_yolo_small_shape_layout_and_value_ranges():
    m = nets.build("yolo-small", seed=0)
    assert nets.count_params(m) == 1_110_446
    x = torch.rand(2, 3, 192, 320, generator=torch.Generator().manual_seed(0)) * 255
    with torch.no_grad():
        y, raw = m(x), m.raw(x)
    assert y.shape == (2, 12 * 20 * 30) and raw.shape == (2, 30, 12, 20)
    cells = 240
    probs = y[:, :cells * 20].reshape(2, cells, 20)
    assert torch.allclose(probs.sum(-1), torch.ones(2, cells), atol=1e-5)  # one softmax per cell
    assert (y >= 0).all() and (y <= 1).all()
    # the flat layout: cell (row 5, col 7) = 107, box 1's sqrt h is raw channel 20 + 2 + 4 + 3
    cell = 5 * 20 + 7
    act = activate(raw, 20, 2)
    assert torch.equal(y[:, cell * 20 + 14], act[:, 14, 5, 7])
    assert torch.equal(y[:, cells * 20 + cell * 2 + 1], act[:, 21, 5, 7])
    assert torch.equal(y[:, cells * 22 + (cell * 2 + 1) * 4 + 3], act[:, 29, 5, 7])


def test_to_redtail_layout_of_a_7x7_grid_is_redtails_index_formula():
    grid = torch.arange(30 * 49, dtype=torch.float32).reshape(1, 30, 7, 7)
    flat = to_redtail_layout(grid, 20, 2)[0]
    for row, col, ch in ((3, 1, 14), (5, 6, 20), (1, 5, 21), (0, 0, 22), (6, 6, 29)):
        icell = row * 7 + col
        if ch < 20:
            i = icell * 20 + ch
        elif ch < 22:
            i = 980 + icell * 2 + (ch - 20)
        else:
            b, k = divmod(ch - 22, 4)
            i = 1078 + (icell * 2 + b) * 4 + k
        assert flat[i] == grid[0, ch, row, col]


def test_detectors_are_listed_apart_from_the_trail_networks():
    assert set(nets.DETECTOR_ARCHS) == {"yolo-redtail", "yolo-small"}
    assert not set(nets.DETECTOR_ARCHS) & set(nets.ARCHS)
    assert nets.ALL_ARCHS == nets.ARCHS + nets.DETECTOR_ARCHS
    info = nets.arch_info("yolo-redtail", task="detect")
    assert (info["task"], info["params"], info["outputs"], info["input"], info["grid"], info["boxes"],
            info["classes"]) == ("detect", 61_675_902, 1470, [3, 448, 448], [7, 7], 2, 20)
    small = nets.arch_info("yolo-small", task=None)
    assert (small["params"], small["outputs"], small["input"], small["grid"]) == (1_110_446, 7200, [3, 192, 320],
                                                                                   [12, 20])
    assert small["paper"]["params"] == "-"
    assert nets.arch_info("trailnet")["task"] == "trail"


def test_a_detector_where_a_trail_network_is_needed_is_one_line():
    """arch_info's default asks for a trail network: what training, weights and flights call."""
    with pytest.raises(BadInputError, match="yolo-small is an object detector, and this needs a trail network") as e:
        nets.arch_info("yolo-small")
    assert "\n" not in str(e.value)
    with pytest.raises(BadInputError, match="trailnet is a trail network, and this needs an object detector"):
        nets.check_task("trailnet", "detect")
    with pytest.raises(BadInputError, match="unknown network 'yolo'; choose one of yolo-redtail, yolo-small"):
        nets.arch_info("yolo", task="detect")
    with pytest.raises(BadInputError, match="unknown network 'vgg'"):
        nets.build("vgg")
    assert nets.build("yolo-small").arch == "yolo-small"


def test_training_a_detector_as_a_trail_network_is_refused():
    """`trailnav train --arch yolo-small` stops at the network check, with one line, before a run folder."""
    from trailnav.learn.module import check_network

    with pytest.raises(BadInputError, match="yolo-small is an object detector"):
        check_network("yolo-small", "vo")
