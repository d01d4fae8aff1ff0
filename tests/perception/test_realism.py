"""Measuring how footage looks, rendering the twin to look the same, and the tracker's error statistics."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from lurebot_sim.perception import realism as R

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def _synthetic(T=60, grey=180.0, vig=0.08, tex=0.01, noise=3.0, length=30, contrast=0.6, seed=0):
    """Frames with a known look: white texture, vignetting, noise, and dark ellipses swimming across."""
    rng = np.random.default_rng(seed)
    H, W = 240, 320
    v, u = np.mgrid[0:H, 0:W].astype(float)
    r2 = ((u - (W - 1) / 2) ** 2 + (v - (H - 1) / 2) ** 2) / (((W - 1) / 2) ** 2 + ((H - 1) / 2) ** 2)
    floor = grey * (1 - vig * r2) * (1 + tex * rng.standard_normal((H, W)))
    frames = []
    for t in range(T):
        img = floor.copy()
        mask = np.zeros((H, W), np.uint8)
        for k in range(4):
            cx = (40 + 60 * k + 4 * t) % (W - 60) + 30
            cy = 50 + 45 * k
            cv2.ellipse(mask, (int(cx), int(cy)), (length // 2, 3), 20 * k, 0, 360, 1, -1)
        img[mask > 0] *= 1 - contrast
        img += noise * rng.standard_normal((H, W))
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return np.stack(frames)


def test_measure_recovers_a_known_look():
    s = R.measure_frames(_synthetic())
    assert s.background_grey == pytest.approx(180 * (1 - 0.08 * 0.25), abs=4)
    assert s.vignetting == pytest.approx(0.08, abs=0.01)
    assert s.noise_sd == pytest.approx(3.0, rel=0.1)
    assert s.texture_rel_sd == pytest.approx(0.01, rel=0.2)
    assert s.texture_length_px < 1.0  # white
    assert s.fish_rel_contrast == pytest.approx(0.6, abs=0.05)
    assert s.fish_length_px == pytest.approx(31, abs=2)  # 30 px axis + the pixel-edge allowance


def test_measure_refuses_footage_without_animals():
    frames = np.full((20, 50, 60), 180, np.uint8)
    with pytest.raises(ValueError, match="nothing stands out"):
        R.measure_frames(frames + np.random.default_rng(0).integers(0, 3, frames.shape).astype(np.uint8))


def test_look_parameters_are_checked_by_name():
    from lurebot_sim.perception.render import Look

    with pytest.raises(ValueError, match="noise_sd"):
        Look(noise_sd=-1.0)
    with pytest.raises(ValueError, match="vignetting"):
        Look(vignetting=1.5)
    with pytest.raises(ValueError, match="no measured look 'x'"):
        R.look_of("x")


def test_texture_has_the_requested_sd_and_correlation_length():
    from lurebot_sim.perception.render import Look

    for length in (0.0, 6.0, 17.0):
        tex = Look(texture_rel_sd=0.01, texture_length_px=length).texture(400, 400) - 1.0
        assert tex.std() == pytest.approx(0.01, rel=1e-3)
        got = R.correlation_length(tex, np.ones(tex.shape, bool))
        assert got == pytest.approx(max(length, 0.63), rel=0.15, abs=0.2)


def test_twin_rendered_with_a_measured_look_measures_like_it():
    pytest.importorskip("mujoco")
    frames, truth, heading, resting, mpp = R.render_twin("fasttrack_14", 8.0, with_lure=False)
    want = R.MEASURED["fasttrack_14"]
    s = R.measure_frames(frames)
    assert s.noise_sd == pytest.approx(want["noise_sd"], rel=0.1)
    assert s.vignetting == pytest.approx(want["vignetting"], abs=0.02)
    assert s.texture_rel_sd == pytest.approx(want["texture_rel_sd"], rel=0.3)
    assert s.background_grey == pytest.approx(want["background_grey"], abs=6)
    assert s.fish_rel_contrast == pytest.approx(want["fish_rel_contrast"], abs=0.06)
    assert s.fish_length_px == pytest.approx(want["fish_length_px"], rel=0.12)
    assert resting.any() and not resting.all()
    # the fish does not move while it rests (its clock creeps)
    rest = np.nonzero(resting)[0]
    assert np.ptp(truth[rest, 1], axis=0).max() < 0.5


def test_truth_stats_on_tracks_with_known_errors():
    rng = np.random.default_rng(1)
    T, L = 600, 30.0
    t = np.arange(T)
    truth = np.zeros((T, 2, 2))
    truth[:, 0] = [100.0, 100.0]  # animal 0 rests
    x = 100 + 150 * np.sin(2 * np.pi * t / 300)  # animal 1 passes it at frames 0, 150, 300, 450, 600
    truth[:, 1, 0], truth[:, 1, 1] = x, 105.0
    px = truth.copy()
    px[:, 0] += 0.5 * rng.standard_normal((T, 2))  # σ = 0.5 px per axis: RMS distance 0.5 √2
    th = np.zeros((T, 2))
    head = th.copy()
    flip = rng.random((T, 2)) < 0.1
    head[flip] += np.pi
    merges = [{"ids": [0, 1], "first_frame": 148, "last_frame": 152}]
    rest = np.zeros((T, 2), bool)
    rest[:, 0] = True
    s = R.truth_stats(px, head, merges, truth, th, rest, L)
    assert s["jitter_rms_px"] == pytest.approx(0.5 * math.sqrt(2), rel=0.1)
    assert s["rest_samples"] == T
    assert s["heading"]["flipped_fraction"] == pytest.approx(0.1, abs=0.03)
    assert s["close_passes"]["close_passes"] == 5
    assert s["close_passes"]["merged_passes"] == 1


@pytest.mark.skipif(not (DATA / "fasttrack_14" / "frames.mkv").is_file(),
                    reason="real footage ../shared/data/fasttrack_14 is not here (see ../shared/data/README.md)")
def test_measured_noise_on_real_footage_agrees_with_consecutive_frame_differences():
    frames = R.read_gray_frames(DATA / "fasttrack_14" / "frames.mkv")
    s = R.measure_frames(frames)
    bg, arena = R.background_and_arena(frames)
    # an independent estimator: SD of f(t+1) − f(t) is √2 σ, robust to the few fish pixels
    d = (frames[1:].astype(np.float32) - frames[:-1].astype(np.float32))[:, arena]
    assert s.noise_sd == pytest.approx(R.robust_sd(d) / math.sqrt(2), rel=0.15)
    assert s.frame_size == (524, 338)


def test_compare_refuses_a_named_recording_that_is_not_there_and_an_empty_profile_list(tmp_path, capsys):
    from lurebot_sim.cli import main
    from lurebot_sim.perception.realism import real_videos

    missing = tmp_path / "nonexist.avi"
    assert main(["realism", "compare", "--zebrafish-8", str(missing), "--out", str(tmp_path / "c")]) == 2
    assert f"--zebrafish-8 {missing}: no such video file" in capsys.readouterr().err
    assert main(["realism", "compare", "--profiles", "", "--out", str(tmp_path / "c")]) == 2
    assert "--profiles ''" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
    video = tmp_path / "v.avi"
    video.write_bytes(b"x")
    assert real_videos({"zebrafish_8": str(video), "fasttrack_14": None})["zebrafish_8"] == str(video)
