"""The line models: the heatmap linecnn's decode, its ONNX graph, and checkpoint compatibility."""

from __future__ import annotations

from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from edgedrive.learn import export, models  # noqa: E402
from edgedrive.perception import preprocess as pp  # noqa: E402

pytestmark = pytest.mark.train
torch.set_num_threads(1)


def _randomized(net: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """Give every parameter and BN statistic non-trivial values (the refinement starts at 0)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.1)
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_var.uniform_(0.5, 1.5, generator=g)
    return net.eval()


def test_linecnn_is_the_heatmap_model_with_40_columns() -> None:
    net, spec = models.build_model("fast")
    assert isinstance(net, models.LineCNN) and spec == pp.FAST_SPEC
    assert net.arch["head"] == "heatmap"
    f = net.features(torch.zeros(1, 3, spec.height, spec.width))
    assert f.shape[2:] == (4, 40)  # stride 16 down, 4 across: one column per 24 frame px
    flat, _ = models.build_model("linecnn", head="flat")
    assert isinstance(flat, models.FlatLineCNN)
    assert flat(torch.zeros(2, 3, spec.height, spec.width)).shape == (2, 2)
    with pytest.raises(ValueError, match="head: expected one of heatmap, flat"):
        models.build_model("linecnn", head="pooled")


def test_heatmap_decode_is_a_soft_argmax_plus_refinement() -> None:
    net = _randomized(models.build_model("fast")[0])
    x = torch.randn(3, 3, 64, 160)
    with torch.no_grad():
        f = net.features(x)
        n, c, h, w = f.shape
        p = torch.softmax(net.score(f).flatten(1), dim=1)  # (N, W)
        g = (torch.arange(w) + 0.5) / w * 2 - 1
        cols = f.reshape(n, c * h, w)
        pooled = (cols * p[:, None, :]).sum(2)
        r = net.refine(pooled)
        ref_x = (p * g).sum(1) - r[:, 0] / net.REFINE_SCALE
        ref = torch.stack([ref_x, -r[:, 1]], 1).clamp(-1, 1)
        got = net(x)
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)


def test_untrained_heatmap_model_starts_at_the_soft_argmax_with_yn_zero() -> None:
    net, _ = models.build_model("fast")
    out = net.eval()(torch.randn(2, 3, 64, 160))
    assert torch.all(out[:, 1] == 0)
    assert torch.all(out[:, 0].abs() < 1)


def test_outputs_are_clamped_to_the_crop_in_eval_only() -> None:
    net, _ = models.build_model("fast")
    with torch.no_grad():
        net.refine.bias.copy_(torch.tensor([-100.0, 50.0]))  # dx = +6.25, yn = -50
    x = torch.zeros(1, 3, 64, 160)
    with torch.no_grad():
        assert net.eval()(x).tolist() == [[1.0, -1.0]]
        raw = net.train()(x)
    assert raw[0, 0] > 5 and float(raw[0, 1]) == pytest.approx(-50.0)


def test_heatmap_onnx_keeps_the_decode_out_of_the_quantizer(tmp_path: Path) -> None:
    net, spec = models.build_model("fast")
    ckpt = models.save_checkpoint(tmp_path / "m.pt", _randomized(net), "fast", spec)
    path = export.export_onnx(ckpt, tmp_path / "m.onnx", opset=11)
    ops = {n.op_type for n in onnx.load(str(path)).graph.node}
    # ORT's static quantizer puts an 8-bit Q/DQ pair after each of these (3.8 px steps in x).
    assert not ops & {"Softmax", "Mul", "Add", "Concat", "Clip"}
    assert {"Conv", "Exp", "ReduceSum", "Div", "Max", "Min"} <= ops


def test_checkpoint_stores_arch_and_old_linecnn_checkpoints_load_flat(tmp_path: Path) -> None:
    net, spec = models.build_model("fast", channels=(8, 8, 16, 16, 16))
    path = models.save_checkpoint(tmp_path / "a.pt", _randomized(net), "fast", spec)
    back, _, ckpt = models.load_checkpoint(path)
    assert ckpt["arch"] == {"head": "heatmap", "channels": [8, 8, 16, 16, 16]}
    x = torch.randn(2, 3, 64, 160)
    torch.testing.assert_close(back(x), net(x))

    flat, _ = models.build_model("fast", head="flat")
    path = models.save_checkpoint(tmp_path / "old.pt", _randomized(flat), "linecnn", spec)
    old = torch.load(path, weights_only=True)
    del old["arch"]  # as written before checkpoints had "arch"
    torch.save(old, path)
    back, _, _ = models.load_checkpoint(path)
    assert isinstance(back, models.FlatLineCNN)
    torch.testing.assert_close(back(x), flat(x))


def test_resnet18_checkpoint_has_no_arch_options(tmp_path: Path) -> None:
    net, spec = models.build_model("resnet18")
    assert net.fc.out_features == 2 and spec == pp.RESNET18_224_SPEC
    path = models.save_checkpoint(tmp_path / "r.pt", net, "resnet18", spec)
    back, _, ckpt = models.load_checkpoint(path)
    assert ckpt["arch"] == {} and back.fc.in_features == 512
