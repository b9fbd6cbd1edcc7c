"""The per-apple covariance and confidence (fruitloc.stereo._uncertainty): its geometry, its
known answers, and that locate reports it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.special import gammainc

from fruitloc.stereo import _uncertainty as U


def test_the_covariance_is_long_along_the_ray_and_grows_with_distance():
    p = np.array([0.2, -0.1, 1.0])
    cov = U.position_covariance_m2(p, 1000.0, 0.1, 0.02)
    assert np.allclose(cov, cov.T) and np.linalg.eigvalsh(cov).min() > 0
    ray = p / np.linalg.norm(p)
    s_ray = U.K_RAY * 0.02 * 1.0 / (1000.0 * 0.1)
    s_across = U.K_ACROSS * 0.02 * 1.0 / 1000.0
    assert ray @ cov @ ray == pytest.approx(s_ray ** 2)
    across = np.cross(ray, [0, 0, 1.0])
    across /= np.linalg.norm(across)
    assert across @ cov @ across == pytest.approx(s_across ** 2)
    far = U.position_covariance_m2(2 * p, 1000.0, 0.1, 0.02)
    assert (ray @ far @ ray) / (ray @ cov @ ray) == pytest.approx(16.0)      # z^2 -> z^4
    worse = U.position_covariance_m2(p, 1000.0, 0.1, 0.04)
    assert np.allclose(worse, 4 * cov)
    assert np.isnan(U.position_covariance_m2([0, 0, -1.0], 1000.0, 0.1, 0.02)).all()


def test_the_spread_follows_the_fit():
    assert U.fit_spread([0.9, 0.5], [400, 100]) == pytest.approx((1 - 0.5 + U.C_INLIER) / 10)
    assert U.fit_spread([np.nan, 0.5], [400, 100]) == U.G_UNKNOWN
    assert U.fit_spread([1.0, 1.0], [0, 0]) == U.G_UNKNOWN
    plain = U.fit_spread([0.9, 0.5], [400, 100])
    # the noisier view's inlier RMS and the scene's brightness scale it, about their references
    assert U.fit_spread([0.9, 0.5], [400, 100], [0.1, 2 * U.RMS_REF_PX]) == pytest.approx(2 * plain)
    assert U.fit_spread([0.9, 0.5], [400, 100], [np.nan, np.nan]) == pytest.approx(plain)
    assert U.fit_spread([0.9, 0.5], [400, 100], [0.0, 0.0]) == pytest.approx(
        plain * U.MIN_RMS_PX / U.RMS_REF_PX)                 # a perfect outline stays bounded
    assert U.fit_spread([0.9, 0.5], [400, 100], grey=U.GREY_REF / 3) == pytest.approx(3 * plain)
    assert U.fit_spread([0.9, 0.5], [400, 100], grey=0.0) == pytest.approx(
        plain * U.GREY_REF / U.MIN_GREY)                     # a black frame stays bounded


def test_mean_grey_is_opencvs_grey_level():
    import cv2

    image = np.random.default_rng(0).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).mean() / 255
    assert U.mean_grey(image) == pytest.approx(grey, abs=2e-3)     # (OpenCV rounds per pixel)


@pytest.mark.parametrize("sigma_mm", [1.0, 2.5, 5.0, 10.0])
def test_confidence_matches_the_chi_distribution_for_a_round_error(sigma_mm):
    s = sigma_mm * 1e-3
    exact = gammainc(1.5, U.CONFIDENCE_RADIUS_M ** 2 / (2 * s * s))
    assert U.confidence(np.eye(3) * s * s) == pytest.approx(exact, abs=0.015)
    assert np.isnan(U.confidence(np.full((3, 3), np.nan)))


def test_locate_reports_covariances_that_hold_the_true_centres(tmp_path):
    from fruitloc.cli import main
    from fruitloc.synth import load_scene, synth_stereo

    scene = synth_stereo(tmp_path / "s", 1, 11, image_wh=(320, 240), progress=False, n_apples=3,
                         rectified=True, occluders=False, lighting="overcast",
                         distance_range_m=(0.5, 0.7))[0]
    (tmp_path / "base.yaml").write_text("translation: [0, 0, 1]\nrotation: [0, 0, 0.7071068, "
                                        "0.7071068]\n")
    assert main(["locate", "--left", str(scene / "left.png"), "--right", str(scene / "right.png"),
                 "--rig", str(scene / "rig.yaml"), "--segmenter", "color", "--json",
                 str(tmp_path / "r.json"), "--base-from-camera", str(tmp_path / "base.yaml")]) == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    truth = np.array([a["center_m"] for a in load_scene(scene).truth["apples"]])
    assert doc["fruits"]
    for f in doc["fruits"]:
        cov = np.array(f["position_cov_m2"])
        assert cov.shape == (3, 3) and np.allclose(cov, cov.T) and 0 <= f["confidence"] <= 1
        e = truth[np.argmin(np.linalg.norm(truth - f["position_m"], axis=1))] - f["position_m"]
        assert e @ np.linalg.solve(cov, e) < 16.3          # inside the 99.9 % ellipsoid
        # rotated into the base: the same ellipsoid (90 degrees about z)
        base = np.array(f["position_base_cov_m2"])
        assert np.trace(base) == pytest.approx(np.trace(cov), rel=1e-3)
        assert base[0, 0] == pytest.approx(cov[1, 1], rel=1e-3)
