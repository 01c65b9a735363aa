"""The sign detector's second stage: crops, classifier, confidence calibration."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

pytestmark = pytest.mark.train


def test_square_rois_keep_the_centre_and_cover_the_longer_side():
    from edgedrive.learn.signs.classifier import square_rois

    r = square_rois(torch.tensor([[10.0, 20.0, 30.0, 60.0]]), margin=1.5)
    assert torch.allclose(r, torch.tensor([[-10.0, 10.0, 50.0, 70.0]]))


def test_crop_reads_the_box_and_zero_outside():
    from edgedrive.learn.signs.classifier import CROP_PX, crop

    img = torch.zeros(1, 3, 40, 80)
    img[:, :, 8:24, 40:56] = 1.0  # a 16x16 white square
    img[:, :, :, 0] = 1.0  # and a white left column
    idx = torch.zeros(1, dtype=torch.int64)
    out = crop(img, torch.tensor([[40.0, 8.0, 56.0, 24.0]]), idx)
    assert out.shape == (1, 3, CROP_PX, CROP_PX)
    # Bilinear samples within half a pixel of the box edge mix in the dark surround.
    inner = out[..., 2:-2, 2:-2]
    assert torch.allclose(inner, torch.ones_like(inner), atol=1e-6)
    assert float(out.min()) > 0.2
    # A crop beyond the border reads zeros, not the edge column repeated.
    beyond = crop(img, torch.tensor([[-40.0, 0.0, -8.0, 32.0]]), idx)
    assert float(beyond.abs().max()) == 0.0


def test_classifier_outputs_one_logit_per_class_plus_background():
    from edgedrive.learn.signs.classifier import CROP_PX, SignClassifier

    clf = SignClassifier(10).eval()
    with torch.no_grad():
        y = clf(torch.rand(5, 3, CROP_PX, CROP_PX))
    assert y.shape == (5, 11)


def test_crop_norm_takes_brightness_and_contrast_out():
    from edgedrive.learn.signs.classifier import CROP_PX, SignClassifier

    torch.manual_seed(0)
    x = 0.2 + 0.6 * torch.rand(4, 3, CROP_PX, CROP_PX)  # std ~0.17, far above the floor
    darker = 0.5 * x + 0.05  # half the contrast, another exposure
    crop_norm, fixed = SignClassifier(10).eval(), SignClassifier(10, norm="fixed").eval()
    fixed.load_state_dict(crop_norm.state_dict())  # same weights: only the scaling differs
    with torch.no_grad():
        assert torch.allclose(crop_norm(x + 0.1), crop_norm(x), atol=1e-4)
        # Gain is taken out up to the std floor: 0.17 + 0.02 vs 0.085 + 0.02 in the divisor.
        drift = (crop_norm(darker) - crop_norm(x)).abs().max()
        assert drift < 0.3 * (fixed(darker) - fixed(x)).abs().max()
        assert torch.isfinite(crop_norm(torch.zeros(2, 3, CROP_PX, CROP_PX))).all()
        assert crop_norm(torch.zeros(0, 3, CROP_PX, CROP_PX)).shape == (0, 11)
    with pytest.raises(ValueError, match="classifier norm"):
        SignClassifier(10, norm="imagenet")  # type: ignore[arg-type]


def test_fit_calibration_recovers_a_known_logistic_model():
    from edgedrive.learn.signs.classifier import fit_calibration

    rng = np.random.default_rng(0)
    s = rng.uniform(0.02, 0.98, 20000)
    p = rng.uniform(0.02, 0.98, 20000)
    logit = lambda v: np.log(v / (1 - v))  # noqa: E731
    true = 1.0 / (1.0 + np.exp(-(2.0 * logit(s) + 0.5 * logit(p) - 1.0)))
    y = rng.random(20000) < true
    a, b, k = fit_calibration(s, p, y, l2=0.0)
    assert a == pytest.approx(2.0, abs=0.1)
    assert b == pytest.approx(0.5, abs=0.1)
    assert k == pytest.approx(-1.0, abs=0.1)


def test_fit_calibration_refuses_data_without_right_and_wrong_detections():
    from edgedrive.learn.signs.classifier import fit_calibration

    with pytest.raises(ValueError, match="both right and wrong"):
        fit_calibration(np.full(20, 0.5), np.full(20, 0.5), np.zeros(20, dtype=bool))


def test_calibrated_confidence_increases_with_both_scores():
    from edgedrive.learn.signs.model import build_detector

    m = build_detector("fcos_cls")
    m.calibration.copy_(torch.tensor([1.5, 0.8, -0.3]))
    s = torch.linspace(0.05, 0.95, 7)
    assert bool((m.combine(s, torch.full_like(s, 0.7)).diff() > 0).all())
    assert bool((m.combine(torch.full_like(s, 0.7), s).diff() > 0).all())


def test_fit_calibration_stays_finite_on_separable_data():
    from edgedrive.learn.signs.classifier import fit_calibration

    rng = np.random.default_rng(1)
    s = rng.uniform(0.01, 0.99, 3000)
    p = rng.uniform(0.01, 0.99, 3000)
    y = s > 0.5  # perfectly separable by the detector score
    a, b, k = fit_calibration(s, p, y)
    assert all(np.isfinite([a, b, k]))
    assert 1.0 < a < 100.0 and abs(k) < 100.0
    # The fitted confidence still ranks right detections above wrong ones.
    z = a * np.log(s / (1 - s)) + b * np.log(p / (1 - p)) + k
    assert z[y].min() > np.median(z[~y])
