"""Models, training, ONNX export and the INT8 gate, on tiny synthetic data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from edgedrive import contract  # noqa: E402
from edgedrive.learn import export, latency, models, quantize, x3_toolchain  # noqa: E402
from edgedrive.learn.configs import TrainLineConfig  # noqa: E402
from edgedrive.learn.line import train as train_line  # noqa: E402
from edgedrive.perception import preprocess as pp  # noqa: E402
from edgedrive.runconfig import build_config  # noqa: E402

# The OriginBot write-up's training choices (constant schedule, its ColorJitter, MSE): a 2-epoch
# run then repeats the first 2 epochs of a 4-epoch one exactly.
ORIGINBOT_CHOICES = {"lr_schedule": "constant", "augment": "originbot", "loss": "mse"}

pytestmark = pytest.mark.train
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train_line.write_synthetic_line_dataset(
        tmp_path_factory.mktemp("data"), n=40, seed=1, val_fraction=0.3
    )


@pytest.fixture(scope="module")
def trained(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("run")
    cfg = TrainLineConfig(epochs=4, batch_size=8, seed=0, **ORIGINBOT_CHOICES)
    return train_line.train_line(data_dir, out, cfg, progress=False)


@pytest.fixture(scope="module")
def fp32_onnx(trained: dict, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export.export_onnx(trained["checkpoint"], tmp_path_factory.mktemp("x") / "model.onnx")


def test_label_round_trip_file_name_to_pixels() -> None:
    x, y = train_line.xy_name_to_crop("xy_412_112_6f1c2a3e-1d2b-11ee-9c3a-0242ac120002.jpg")
    assert (x, y) == (412.0, 112.0)
    xn, yn = contract.crop_to_norm(x, y)
    assert xn == pytest.approx((412 * 224 / 960 - 112) / 112)
    assert yn == pytest.approx(0.0)
    assert contract.norm_to_crop(xn, yn) == pytest.approx((x, y))
    # The OriginBot runtime parser lands on the same point in the full frame.
    assert contract.norm_to_frame(xn, yn) == pytest.approx(contract.crop_to_frame(x, y))
    assert contract.crop_to_norm(contract.ORIGINBOT_CENTER_X_PX, 0)[0] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="xy_XXX_YYY"):
        train_line.xy_name_to_crop("frame_0001.jpg")


def test_old_augment_name_seed_reads_as_originbot(tmp_path: Path) -> None:
    """Configs and flags written before the rename say ``augment: seed``."""
    from edgedrive.cli import build_parser
    from edgedrive.cli.common import config_from_args

    f = tmp_path / "old.yaml"
    f.write_text("augment: seed\nepochs: 2\n")
    assert build_config(TrainLineConfig, f).augment == "originbot"
    assert TrainLineConfig(augment="seed") == TrainLineConfig(augment="originbot")
    for given in ("seed", "originbot"):
        a = build_parser().parse_args(["train", "line", "--data", "d", "--out", "r",
                                       "--augment", given])  # fmt: skip
        assert config_from_args(TrainLineConfig, a).augment == "originbot"
    with pytest.raises(ValueError, match="originbot, wide"):
        TrainLineConfig(augment="wild")
    # The dataset's jitter takes the old name too, with the same ColorJitter.
    samples = [train_line.LineSample("a", Path("x.jpg"), 480.0, 112.0, "train", "s")]
    old = train_line.LineTorchDataset(samples, pp.FAST_SPEC, jitter="seed").jitter
    new = train_line.LineTorchDataset(samples, pp.FAST_SPEC, jitter="originbot").jitter
    assert repr(old) == repr(new)
    assert "seed" not in train_line.JITTERS


def test_model_registry_and_shapes() -> None:
    for name, spec in (("fast", pp.FAST_SPEC), ("linecnn", pp.FAST_SPEC)):
        net, got = models.build_model(name)
        assert got == spec
        assert net.eval()(torch.zeros(2, *spec.shape[1:])).shape == (2, 2)
    assert models.model_info("resnet18").spec == pp.RESNET18_224_SPEC
    with pytest.raises(ValueError, match="known: fast, linecnn, resnet18, seed"):
        models.build_model("yolo")
    assert models.training_throughput("fast", batch_size=2, steps=1, threads=1) > 0


def test_resnet18_is_seed_exact_and_loads_local_weights(tmp_path: Path) -> None:
    from torchvision.models import resnet18

    net, spec = models.build_model("resnet18")
    assert spec == pp.InputSpec(224, 224)
    assert net.fc.out_features == 2 and net.fc.in_features == 512
    donor = resnet18(weights=None)  # an ImageNet-shaped file: fc has 1000 outputs
    torch.nn.init.constant_(donor.conv1.weight, 0.125)
    torch.save(donor.state_dict(), tmp_path / "r18.pth")
    loaded, _ = models.build_model("resnet18", weights=tmp_path / "r18.pth")
    assert torch.equal(loaded.conv1.weight, donor.conv1.weight)
    assert loaded.fc.out_features == 2
    torch.save({"conv1.weight": torch.zeros(1)}, tmp_path / "bad.pth")
    with pytest.raises((ValueError, RuntimeError)):
        models.build_model("resnet18", weights=tmp_path / "bad.pth")


def test_training_run(trained: dict) -> None:
    hist = trained["epochs"]
    assert len(hist) == 4
    assert hist[-1]["train_loss"] < hist[0]["train_loss"]
    assert trained["best"]["val_loss"] <= hist[0]["val_loss"]
    assert trained["n_train"] + trained["n_val"] == 40 and trained["n_val"] > 0
    assert trained["skipped"] == {}
    assert all(h["train_images_per_s"] > 0 and h["val_px_p95"] >= h["val_px_mean"] for h in hist)
    on_disk = json.loads(Path(trained["metrics_path"]).read_text())
    assert on_disk["best_epoch"] == trained["best_epoch"]
    assert Path(trained["plot_path"]).stat().st_size > 1000

    ckpt = torch.load(trained["checkpoint"], weights_only=True)
    assert ckpt["model"] == "linecnn" and ckpt["label"] == models.LABEL_CONVENTION
    assert ckpt["metrics"]["epoch"] == trained["best_epoch"]
    net, spec, _ = models.load_checkpoint(trained["checkpoint"])
    assert spec == pp.FAST_SPEC
    # The reloaded best model reproduces the best epoch's validation loss.
    ds = train_line.LineTorchDataset(
        [s for s in train_line.read_line_samples(trained["data_dir"]) if s.split == "val"], spec
    )
    loader = torch.utils.data.DataLoader(ds, batch_size=8)
    pred = train_line.predict(net, loader, torch.device("cpu"))
    val_loss = float(np.mean((pred - ds.targets.numpy()) ** 2))
    assert val_loss == pytest.approx(trained["best"]["val_loss"], rel=1e-4)


def test_training_is_reproducible(data_dir: Path, trained: dict, tmp_path: Path) -> None:
    cfg = TrainLineConfig(epochs=2, batch_size=8, **ORIGINBOT_CHOICES)
    again = train_line.train_line(data_dir, tmp_path, cfg, progress=False)
    assert [h["train_loss"] for h in again["epochs"]] == [
        h["train_loss"] for h in trained["epochs"][:2]
    ]


def test_training_needs_a_val_split(tmp_path: Path) -> None:
    d = train_line.write_synthetic_line_dataset(tmp_path / "d", n=8)
    lines = (d / "samples.jsonl").read_text().splitlines()
    recs = [json.loads(s) | {"split": "train"} for s in lines]
    (d / "samples.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    with pytest.raises(ValueError, match="lr_schedule"):
        build_config(TrainLineConfig, None, {"lr_schedule": "step"})
    with pytest.raises(ValueError, match="has no val split"):
        train_line.train_line(d, tmp_path / "o", TrainLineConfig(epochs=1), progress=False)
    recs[0]["label"] = {"x": 2000.0, "y": 10.0}
    (d / "samples.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    with pytest.raises(ValueError, match=r"samples.jsonl:1: label"):
        train_line.read_line_samples(d)


def test_hflip_negates_x(data_dir: Path) -> None:
    samples = train_line.read_line_samples(data_dir)[:1]
    ds = train_line.LineTorchDataset(samples, pp.FAST_SPEC, augment=True, hflip=True)
    x0 = float(ds.targets[0, 0])
    torch.manual_seed(0)
    xs = {round(float(ds[0][1][0]), 6) for _ in range(16)}
    assert xs == {round(x0, 6), round(-x0, 6)}


def test_missing_image_is_counted_not_silent(data_dir: Path, tmp_path: Path) -> None:
    import shutil

    d = tmp_path / "d"
    shutil.copytree(data_dir, d)
    first = json.loads((d / "samples.jsonl").read_text().splitlines()[0])
    (d / first["image"]).unlink()
    # Also covers a loader worker process and the cosine schedule.
    cfg = TrainLineConfig(epochs=1, batch_size=16, workers=1, lr_schedule="cosine")
    m = train_line.train_line(d, tmp_path / "o", cfg, progress=False)
    assert m["skipped"] == {"missing image file": 1} and m["lr_schedule"] == "cosine"
    assert m["n_train"] + m["n_val"] == 39


@pytest.mark.parametrize("opset", [11, 13, 17])
def test_export_matches_torch(trained: dict, data_dir: Path, tmp_path: Path, opset: int) -> None:
    path = export.export_onnx(trained["checkpoint"], tmp_path / "m.onnx", opset=opset)
    assert export.onnx_opset(path) == opset
    sess = export.ort_session(path)
    assert [i.name for i in sess.get_inputs()] == [contract.ONNX_INPUT_NAME]
    assert [o.name for o in sess.get_outputs()] == [contract.ONNX_OUTPUT_NAME]
    meta = sess.get_modelmeta().custom_metadata_map
    assert pp.InputSpec.from_metadata(meta) == pp.FAST_SPEC
    net, spec, _ = models.load_checkpoint(trained["checkpoint"])
    _, imgs = quantize.dataset_images(data_dir, spec, "val", 4)
    with torch.no_grad():
        ref = net(torch.from_numpy(imgs)).numpy()
    np.testing.assert_allclose(export.run_onnx(sess, imgs), ref, atol=export.EXPORT_ATOL)


def test_export_check_catches_a_mismatch(trained: dict, fp32_onnx: Path) -> None:
    other, spec = models.build_model("fast")
    with pytest.raises(export.ExportMismatchError, match="differs from torch"):
        export.check_matches_torch(other, fp32_onnx, spec)


def test_int8_accepts_a_good_model(fp32_onnx: Path, data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "model.int8.onnx"
    rep = quantize.quantize_from_dataset(fp32_onnx, out, data_dir, pp.FAST_SPEC, 20)
    assert rep.passed and out.is_file() and rep.path == str(out)
    assert rep.mean_px <= quantize.GATE_MAX_MEAN_PX and rep.p95_px <= quantize.GATE_MAX_P95_PX
    assert rep.n_gate == 12 and rep.n_calibration == 20
    assert any(n.op_type == "QuantizeLinear" for n in onnx.load(str(out)).graph.node)


def test_int8_gate_rejects_garbage_calibration(
    fp32_onnx: Path, data_dir: Path, tmp_path: Path
) -> None:
    _, calib = quantize.dataset_images(data_dir, pp.FAST_SPEC, "train", 20)
    _, gate = quantize.dataset_images(data_dir, pp.FAST_SPEC, "val", None)
    out = tmp_path / "model.int8.onnx"
    out.write_bytes(b"stale")  # an old accepted model must not survive a rejection
    with pytest.raises(quantize.Int8GateError, match="INT8 REJECTED") as err:
        # Calibrating on near-black frames squeezes every activation range: heavy clipping.
        quantize.quantize_int8(fp32_onnx, out, calib * 1e-3, gate_images=gate)
    rep = err.value.report
    assert not rep.passed and rep.p95_px > quantize.GATE_MAX_P95_PX
    assert not out.exists()
    assert rep.path == str(tmp_path / "model.int8.rejected.onnx")
    assert Path(rep.path).is_file()
    export.ort_session(rep.path)  # it is a loadable model, just not a deployable one
    saved = json.loads((tmp_path / "model.int8.rejected.report.json").read_text())
    assert saved["passed"] is False
    rep2 = quantize.quantize_int8(
        fp32_onnx, out, calib * 1e-3, gate_images=gate, raise_on_fail=False
    )
    assert not rep2.passed and not out.exists()


def test_int8_per_channel_on_opset11_loads(fp32_onnx: Path, data_dir: Path, tmp_path: Path) -> None:
    assert export.onnx_opset(fp32_onnx) == 11
    _, calib = quantize.dataset_images(data_dir, pp.FAST_SPEC, "train", 10)
    rep = quantize.quantize_int8(
        fp32_onnx, tmp_path / "pc.onnx", calib, per_channel=True, raise_on_fail=False
    )
    assert rep.quantized_opset >= quantize.PER_CHANNEL_MIN_OPSET
    assert any("opset" in n for n in rep.notes)
    export.ort_session(rep.path)


def test_latency_table(fp32_onnx: Path, tmp_path: Path) -> None:
    rows = latency.latency_table({"fp32": fp32_onnx}, threads=(1, 2), runs=3)
    assert [(r["model"], r["threads"]) for r in rows] == [("fp32", 1), ("fp32", 2)]
    assert all(r["median_ms"] > 0 for r in rows)
    table = latency.format_latency_table(rows)
    assert table.splitlines()[0] == "| model | 1 thread (ms) | 2 threads (ms) |"


def test_hb_mapper_files(fp32_onnx: Path, data_dir: Path, tmp_path: Path) -> None:
    import yaml

    rgb, _ = quantize.dataset_images(data_dir, pp.FAST_SPEC, "train", 5)
    cfg_path = x3_toolchain.write_hb_mapper_files(fp32_onnx, tmp_path, rgb, pp.FAST_SPEC)
    cfg = yaml.safe_load(cfg_path.read_text())
    inp = cfg["input_parameters"]
    assert inp["input_type_rt"] == "nv12" and inp["input_type_train"] == "rgb"
    assert inp["input_layout_train"] == "NCHW"
    assert [float(v) for v in inp["mean_value"].split()] == list(contract.VENDOR_MEAN_255)
    assert [float(v) for v in inp["scale_value"].split()] == list(contract.VENDOR_SCALE_255)
    assert inp["input_shape"] == "1x3x64x160"
    assert cfg["calibration_parameters"]["calibration_type"] == "kl"
    files = sorted((tmp_path / "calibration_data_rgb").glob("*.rgb"))
    assert len(files) == 5
    raw = np.fromfile(files[2], dtype=np.uint8).reshape(3, 64, 160)
    np.testing.assert_array_equal(raw, rgb[2].transpose(2, 0, 1))
    # The vendor scale is 1/(255*std): the toolchain's normalization equals ours.
    scale = np.asarray(contract.VENDOR_SCALE_255)
    np.testing.assert_allclose(scale, 1 / (255 * np.asarray(contract.IMAGENET_STD)), rtol=1e-4)
