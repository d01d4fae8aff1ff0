"""The realism profile's parts: correlated noise, the fish's shape jitter, and the statistics that measure them."""

from __future__ import annotations

import math

import lurebot_sim  # noqa: F401  (sets the GL backend before MuJoCo loads)
import cv2
import numpy as np
import pytest

from lurebot_sim.perception import realism as R
from lurebot_sim.perception.render import Look


def _autocorr(img: np.ndarray, lag: int) -> float:
    return R.spatial_autocorrelation(img - img.mean(), lag)


def test_noise_model_has_its_sd_and_its_spatial_correlation():
    rng = np.random.default_rng(0)
    look = Look(noise_sd=3.0, noise_corr_fraction=0.5, noise_corr_px=2.0)
    frames = [look.noise(rng, (300, 300)) for _ in range(4)]
    sd = float(np.std(np.stack(frames)))
    # 360 000 samples, correlated over a few px: the SD's sampling error is well under 1 %
    assert sd == pytest.approx(3.0, rel=0.02)
    for lag in (1, 2, 4):
        want = 0.5 * math.exp(-lag * lag / (4 * 2.0 ** 2))
        got = float(np.mean([_autocorr(f, lag) for f in frames]))
        assert got == pytest.approx(want, abs=0.02), lag
    r1, r4 = (float(np.mean([_autocorr(f, lag) for f in frames])) for lag in (1, 4))
    fraction, sigma = R.fit_noise_correlation(r1, r4)
    assert fraction == pytest.approx(0.5, rel=0.1)
    assert sigma == pytest.approx(2.0, rel=0.1)


def test_white_noise_stays_white_and_fits_as_uncorrelated():
    rng = np.random.default_rng(1)
    f = Look(noise_sd=2.0).noise(rng, (400, 400))
    assert float(f.std()) == pytest.approx(2.0, rel=0.01)
    assert abs(_autocorr(f, 1)) < 0.01
    assert R.fit_noise_correlation(_autocorr(f, 1), _autocorr(f, 4)) == (0.0, 0.0)


def test_measure_finds_the_noise_correlation_of_frames_made_with_it():
    rng = np.random.default_rng(2)
    look = Look(noise_sd=3.0, noise_corr_fraction=0.8, noise_corr_px=3.0)
    T, H, W = 40, 200, 260
    frames = []
    for t in range(T):
        img = np.full((H, W), 180.0, np.float32)
        cv2.ellipse(img, (40 + 4 * t, 100), (15, 4), 0, 0, 360, 70.0, -1)
        frames.append(np.clip(np.rint(img + look.noise(rng, (H, W))), 0, 255).astype(np.uint8))
    s = R.measure_frames(np.stack(frames))
    assert s.noise_sd == pytest.approx(3.0, rel=0.1)
    assert s.noise_corr_lag1 == pytest.approx(0.8 * math.exp(-1 / 36), abs=0.04)
    assert s.noise_corr_fraction == pytest.approx(0.8, rel=0.1)
    assert s.noise_corr_px == pytest.approx(3.0, rel=0.15)


def test_look_rejects_bad_profile_values_by_name():
    with pytest.raises(ValueError, match="noise_corr_fraction"):
        Look(noise_corr_fraction=1.0)
    with pytest.raises(ValueError, match="noise_corr_px"):
        Look(noise_corr_fraction=0.3)
    with pytest.raises(ValueError, match="bend_jitter_corr"):
        Look(bend_jitter_corr=-0.1)
    with pytest.raises(ValueError, match="blur_px"):
        Look(blur_px=-1.0)
    with pytest.raises(ValueError, match="tail_rgb_scale"):
        Look(tail_rgb_scale=0.0)
    with pytest.raises(ValueError, match="no measured look 'fasttrack'"):
        R.look_of("fasttrack")


def test_static_look_is_the_measured_look_without_the_profile():
    full, static = R.look_of("fasttrack_14"), R.look_of("fasttrack_14_static")
    assert static.moves_fish is False and static.blur_px == 0 and static.noise_corr_fraction == 0
    assert full.moves_fish and full.blur_px == R.SHAPE["fasttrack_14"]["blur_px"]
    assert full.noise_corr_fraction == R.MEASURED["fasttrack_14"]["noise_corr_fraction"]
    for k in ("noise_sd", "texture_rel_sd", "vignetting", "flicker_rel_sd"):
        assert getattr(full, k) == getattr(static, k)
    assert "fasttrack_14_static" in R.look_names(512) and "zebrafish_8" not in R.look_names(512)


# ---------------------------------------------------------------------------------- statistics
def test_white_noise_sd_separates_measurement_noise_from_accelerations():
    """Track = a path with random accelerations (a velocity random walk) + white noise σ: the
    second differences' σ holds both, the lag-1 covariance only the noise."""
    rng = np.random.default_rng(3)
    T, sigma = 20000, 0.3
    vel = np.cumsum(0.4 * rng.standard_normal(T))  # white acceleration of SD 0.4 px / frame²
    x = np.cumsum(vel) + sigma * rng.standard_normal(T)
    d2 = x[2:] - 2 * x[1:-1] + x[:-2]
    pairs = np.stack([d2[:-1], d2[1:]], axis=1)
    assert R.white_noise_sd(pairs) == pytest.approx(sigma, rel=0.1)
    # the plain estimate: √(σ² + 0.4² / 6) = 0.36
    assert R._sigma_mad(d2) == pytest.approx(math.sqrt(sigma ** 2 + 0.16 / 6), rel=0.05)
    assert R.white_noise_sd(np.stack([vel[:-1], vel[1:]], axis=1)) == 0.0  # positively correlated: no noise


def _blob_frames(centres, half_axes, blur=0.0, grey=180.0, contrast=120.0, size=(120, 160)):
    frames = []
    for (cx, cy), (a, b) in zip(centres, half_axes):
        img = np.full(size, grey, np.float32)
        # sub-pixel ellipse: 4 fractional bits
        cv2.ellipse(img, (int(round(cx * 16)), int(round(cy * 16))), (int(round(a * 16)), int(round(b * 16))),
                    0, 0, 360, grey - contrast, -1, lineType=cv2.LINE_8, shift=4)
        if blur:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return np.stack(frames)


def test_shape_statistics_of_a_resting_blob_with_known_boundary_noise():
    """A resting animal whose outline changes every frame: its length jitters by a known relative SD
    (area ∝ length), its centroid by a known white σ per axis."""
    rng = np.random.default_rng(4)
    T, sigma, dl = 400, 0.4, 0.05
    centres = np.array([80.0, 60.0]) + sigma * rng.standard_normal((T, 2))
    length = 15.0 * (1 + dl * rng.standard_normal(T))
    frames = _blob_frames(centres, [(a, 4.0) for a in length])
    bg = np.full(frames.shape[1:], 180, np.uint8)
    px = centres[:, None, :]  # the tracker's centroid: exactly the drawn centre here
    st = R.shape_statistics(frames, px, bg, 60.0, None, single_area_px=math.pi * 15 * 4, body_length_px=30.0,
                            fps=5.0)  # 5 frames/s: the noise's apparent speed stays in the slow classes
    every = st["sigma_by_speed"][-1]
    assert every["sigma_px"] == pytest.approx(sigma, rel=0.12)
    assert every["white_px"] == pytest.approx(sigma, rel=0.15)
    # the area change is that of the drawn pixels (counted here by brute force) ...
    areas = (frames < 120).sum(axis=(1, 2)).astype(float)
    brute = R.robust_sd((areas[1:] - areas[:-1]) / (0.5 * (areas[1:] + areas[:-1])))
    assert st["area_change"]["rel_sd"] == pytest.approx(brute, rel=1e-9)
    # ... consecutive lengths differ by √2 × their relative SD, the pixel grid adds its own part
    assert math.sqrt(2) * dl < st["area_change"]["rel_sd"] < 1.5 * math.sqrt(2) * dl
    # a drawn edge: nothing outside, (almost) the core just inside
    assert st["edge_profile"]["-1"] < 0.05 and st["edge_profile"]["1"] > 0.9
    blurred = R.shape_statistics(_blob_frames(centres, [(a, 4.0) for a in length], blur=1.2), px, bg, 60.0, None,
                                 math.pi * 15 * 4, 30.0, 5.0)
    assert blurred["edge_profile"]["-1"] > 0.15 and blurred["edge_profile"]["1"] < 0.9


def test_block_bootstrap_se_of_a_mean_matches_its_formula():
    rng = np.random.default_rng(5)
    blocks = [rng.standard_normal(10) for _ in range(200)]  # independent blocks: SE = 1/√2000
    se = R.block_bootstrap_se(blocks, np.mean, n_boot=400)
    assert se == pytest.approx(1 / math.sqrt(2000), rel=0.15)
    assert math.isnan(R.block_bootstrap_se(blocks[:2], np.mean))


# ---------------------------------------------------------------------------------- the renderer
@pytest.fixture(scope="module")
def scene():
    import mujoco

    from lurebot_sim.perception.scene import TwinScene, load_scene_model

    model = load_scene_model()
    return model, TwinScene(model), mujoco.MjData(model)


def test_shape_jitter_is_drawn_in_the_renderer_only_with_its_sd_and_correlation(scene):
    from dataclasses import replace

    from lurebot_sim.perception.render import TOP_TRACKING, CameraRenderer
    from lurebot_sim.perception.scene import Pose2D

    model, sc, data = scene
    sc.set(data, fish=Pose2D(0.02, 0.01, 0.4), lure=Pose2D(50.0, 0.0, 0.0))
    before = data.mocap_pos.copy(), data.mocap_quat.copy()
    look = Look(bend_jitter_rad=0.2, bend_jitter_corr=0.6, seed=3)
    with CameraRenderer(model, "top", replace(TOP_TRACKING, look=look)) as r:
        bends = []
        for _ in range(3000):
            r.sync(data)  # the fish does not move: the SD is bend_jitter_rad alone
            bends.append(r._fish[0].bend)
            r.finish(np.zeros((4, 4), np.uint8))
        fin = r._fish[0].fish.mocap[-1]
        yaw_fin = 2 * math.atan2(r.data.mocap_quat[fin][3], r.data.mocap_quat[fin][0])
        assert math.remainder(yaw_fin - 0.4 - bends[-1], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        img = r.render_pinhole()
    b = np.asarray(bends[100:])
    assert b.std() == pytest.approx(0.2, rel=0.1)
    assert np.corrcoef(b[1:], b[:-1])[0, 1] == pytest.approx(0.6, abs=0.06)
    # the simulation's state is untouched
    assert np.array_equal(data.mocap_pos, before[0]) and np.array_equal(data.mocap_quat, before[1])
    # without a look, two renders of one state are identical (the default stays deterministic)
    with CameraRenderer(model, "top", TOP_TRACKING) as r0:
        r0.sync(data)
        a0 = r0.finish(r0.render_pinhole())
        r0.sync(data)
        assert np.array_equal(a0, r0.finish(r0.render_pinhole()))
    assert img.shape == a0.shape


def test_shape_jitter_grows_with_the_fish_speed(scene):
    from dataclasses import replace

    from lurebot_sim.perception.render import TOP_TRACKING, CameraRenderer
    from lurebot_sim.perception.scene import Pose2D

    model, sc, data = scene
    look = Look(bend_jitter_rad=0.05, bend_jitter_per_speed=0.1, frame_rate_hz=30.0, seed=1)
    with CameraRenderer(model, "top", replace(TOP_TRACKING, look=look)) as r:
        length = r._fish[0].fish.length
        bends = []
        for k in range(3000):
            # 2 body lengths per second along x
            sc.set(data, fish=Pose2D(-0.1 + 2 * length * k / 30.0 % 0.2, 0.0, 0.0), lure=Pose2D(50.0, 0.0, 0.0))
            r.sync(data)
            bends.append(r._fish[0].bend)
            r.finish(np.zeros((4, 4), np.uint8))
    b = np.asarray(bends[10:])
    # white jitter (corr 0) of SD 0.05 + 0.1 × 2; the wrap-around frames (1 in 86) are left in
    assert b.std() == pytest.approx(0.25, rel=0.1)


def test_ratio_carries_both_sampling_errors():
    r, se = R._ratio(2.0, 0.2, 1.0, 0.1)
    assert r == 2.0 and se == pytest.approx(2.0 * math.sqrt(0.1 ** 2 + 0.1 ** 2))
    assert R._ratio(1.0, None, 2.0, 0.1) == (0.5, None)
    assert R._ratio(1.0, 0.1, 0.0, 0.1) == (None, None)


def test_validation_takes_only_looks_rendered_at_the_twins_size():
    from lurebot_sim.perception.validation import ValidationConfig

    assert ValidationConfig(look="fasttrack_14_static").look == "fasttrack_14_static"
    with pytest.raises(ValueError, match="zebrafish_8"):
        ValidationConfig(look="zebrafish_8")


def test_renderer_noise_is_white_in_time_and_keeps_its_sd_and_spatial_correlation(scene):
    """The renderer takes each frame's noise from a bank at a random offset: per pixel, the frames'
    noise must still have the look's SD and no correlation from one frame to the next."""
    from dataclasses import replace

    from lurebot_sim.perception.render import TOP_TRACKING, CameraRenderer

    model = scene[0]
    look = Look(noise_sd=3.0, noise_corr_fraction=0.6, noise_corr_px=2.0, seed=7)
    with CameraRenderer(model, "top", replace(TOP_TRACKING, height=128, width=128, look=look)) as r:
        flat = np.full((128, 128), 100, np.uint8)
        f = np.stack([r.finish(flat).astype(float) - 100 for _ in range(400)])
    per_pixel = f.std(axis=0)
    # 8-bit rounding adds 1/12 DN² of variance
    assert float(np.median(per_pixel)) == pytest.approx(math.sqrt(9 + 1 / 12), rel=0.03)
    lag1_time = float(np.mean((f[1:] - f.mean(0)) * (f[:-1] - f.mean(0))) / f.var())
    assert abs(lag1_time) < 0.02
    spatial = float(np.mean([R.spatial_autocorrelation(x - x.mean(), 1) for x in f[:50]]))
    assert spatial == pytest.approx(0.6 * math.exp(-1 / 16) * 9 / (9 + 1 / 12), abs=0.03)


def test_flicker_line_finds_a_sampled_mains_flicker_and_not_white_flicker():
    """A line at 0.44 cycles per frame (100 Hz lights at 28 frames/s alias to 12.3 Hz) holding 80 % of
    the level's variance is found with its share; white flicker has no line."""
    rng = np.random.default_rng(8)
    k = np.arange(500)
    line = np.sqrt(2 * 0.8) * np.sin(2 * np.pi * 0.44 * k + 1.0) + np.sqrt(0.2) * rng.standard_normal(500)
    cpf, share = R.flicker_line(180 * (1 + 0.02 * line))
    assert cpf == pytest.approx(0.44, abs=0.002)
    assert share == pytest.approx(0.8, abs=0.05)
    assert R.flicker_line(180 * (1 + 0.02 * rng.standard_normal(500))) == (0.0, 0.0)


def test_renderer_flicker_has_its_line_and_its_sd(scene):
    """``flicker_line_fraction`` of the frame level's variance at ``flicker_cycles_per_frame``, the
    rest white, the level's SD ``flicker_rel_sd``: measured back from the finished frames; the
    same look without a line keeps the white flicker it had."""
    from dataclasses import replace

    from lurebot_sim.perception.render import TOP_TRACKING, CameraRenderer

    model = scene[0]
    flat = np.full((32, 32), 150, np.uint8)
    levels = {}
    for share in (0.0, 0.85):
        look = Look(flicker_rel_sd=0.03, flicker_cycles_per_frame=0.3, flicker_line_fraction=share, seed=5)
        with CameraRenderer(model, "top", replace(TOP_TRACKING, height=32, width=32, look=look)) as r:
            levels[share] = np.array([r.finish(flat).astype(float).mean() for _ in range(600)]) / 150 - 1
    for share, lv in levels.items():
        assert float(lv.std()) == pytest.approx(0.03, rel=0.12), share
    cpf, got = R.flicker_line(levels[0.85])
    assert cpf == pytest.approx(0.3, abs=0.002) and got == pytest.approx(0.85, abs=0.06)
    assert R.flicker_line(levels[0.0]) == (0.0, 0.0)
    with pytest.raises(ValueError, match="flicker_cycles_per_frame"):
        Look(flicker_rel_sd=0.03, flicker_line_fraction=0.5)
