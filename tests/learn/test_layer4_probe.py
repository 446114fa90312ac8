"""scripts/layer4_probe.py: the split at layer3 reproduces the network, the control arm leaves layer4 untouched
while the L4 arm tunes it, and the cached maps are the stem's."""

import numpy as np
import torch

from trailnav import nets


def _net():
    torch.manual_seed(0)
    return nets.build("trailnet", seed=0).eval()


def test_stem_then_top_is_the_networks_lateral_head(layer4_probe):
    P = layer4_probe
    net = _net()
    x = torch.rand(2, 3, 180, 320) * 255
    with torch.no_grad():
        split = P.Top(net)(P.Stem(net)(x))
        whole = net(x)[:, 3:]
    torch.testing.assert_close(split, whole, rtol=1e-4, atol=1e-4)


def test_the_control_arm_trains_only_the_head_and_l4_also_layer4(layer4_probe):
    P = layer4_probe
    net = _net()
    with torch.no_grad():
        maps = P.Stem(net)(torch.rand(8, 3, 180, 320) * 255).numpy().astype(np.float16)
    labels = np.array([0, 1, 2, 0, 1, 2, 0, 1])
    top = P.Top(net)
    h = P.train_arm(top, maps, labels, tune_layer4=False, epochs=2, lr=1e-3, batch=4, seed=0)
    l4 = P.train_arm(top, maps, labels, tune_layer4=True, epochs=2, lr=1e-3, batch=4, seed=0)
    same = lambda a, b: all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    assert same(h.layer4, top.layer4) and not same(h.head, top.head)
    assert not same(l4.layer4, top.layer4) and not same(l4.head, top.head)
    assert same(top.layer4, net.layer4)  # the arms work on copies: the shipped network is untouched
    assert P.predict(l4, maps).shape == (8,)


def test_cached_maps_are_the_stems_and_are_read_back(layer4_probe, lateral_dir, tmp_path):
    from trailnav.learn import datasets as D

    P = layer4_probe
    net = _net()
    samples = D.scan(lateral_dir)[:3]
    calls = []

    def stem(x):
        calls.append(1)
        with torch.no_grad():
            return P.Stem(net)(torch.from_numpy(x)[None])[0].numpy()

    maps = P.cached_maps(stem, samples, tmp_path / "m.npy")
    assert maps.shape[0] == 3 and maps.dtype == np.float16
    want = stem(D.load_network_input(samples[1].path))
    np.testing.assert_allclose(maps[1], want, rtol=2e-3, atol=2e-3)
    n = len(calls)
    again = P.cached_maps(stem, samples, tmp_path / "m.npy")
    assert len(calls) == n and np.array_equal(np.asarray(again), np.asarray(maps))  # from the cache, no stem run


def test_the_openvino_stem_gives_the_torch_stems_maps(layer4_probe):
    P = layer4_probe
    net = _net()
    x = (np.random.default_rng(0).random((3, 180, 320)) * 255).astype(np.float32)
    with torch.no_grad():
        want = P.Stem(net)(torch.from_numpy(x)[None])[0].numpy()
    got = P.openvino_stem(net, threads=1)(x)
    assert got.shape == want.shape == (256, 11, 20)
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-3 * float(np.abs(want).max()))
