"""Videos that cannot be tracked as asked: no animals, fewer animals than asked for, a still image; each named."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lurebot_sim.cli import main
from lurebot_sim.perception.synthetic import draw_top_frame


def _write(path, frames, fps=25.0):
    h, w = frames[0].shape
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h), False)
    for f in frames:
        vw.write(f)
    vw.release()
    return path


def test_blank_noisy_video_says_there_are_no_animals(tmp_path, capsys):
    rng = np.random.default_rng(0)
    src = _write(tmp_path / "blank.avi",
                 [np.clip(180 + rng.normal(0, 3, (240, 320)), 0, 255).astype(np.uint8) for _ in range(60)])
    rc = main(["track", str(src), "--out", str(tmp_path / "o"), "--n-targets", "2", "--video-seconds", "0"])
    err = capsys.readouterr().err
    assert rc != 0
    assert "blank.avi" in err and "no animals to track" in err
    assert not (tmp_path / "o" / "tracker.json").exists()


def test_uniform_video_says_there_are_no_animals(tmp_path, capsys):
    src = _write(tmp_path / "grey.avi", [np.full((240, 320), 180, np.uint8) for _ in range(30)])
    rc = main(["track", str(src), "--out", str(tmp_path / "o"), "--n-targets", "2", "--video-seconds", "0"])
    err = capsys.readouterr().err
    assert rc != 0 and "grey.avi" in err and "no animals to track" in err


def test_more_targets_than_animals_is_refused_with_what_was_found(tmp_path, capsys):
    # three fish drawn by the project's synthetic top camera, moving on circles
    t = np.arange(40) / 30.0
    frames = []
    for k in range(40):
        pos = np.array([[0.12 * np.cos(t[k] + a), 0.12 * np.sin(t[k] + a)] for a in (0.0, 2.1, 4.2)])
        frames.append(draw_top_frame(pos, t[k] + np.array([0.0, 2.1, 4.2]) + np.pi / 2))
    src = _write(tmp_path / "three.avi", frames)
    rc = main(["track", str(src), "--out", str(tmp_path / "o"), "--n-targets", "12", "--video-seconds", "0"])
    err = capsys.readouterr().err
    assert rc != 0
    assert "three.avi" in err and "found at most 3 animals" in err and "asked for 12" in err
    # the count found is the count that works
    rc = main(["track", str(src), "--out", str(tmp_path / "o3"), "--n-targets", "3", "--video-seconds", "0"])
    assert rc == 0


def test_fasttrack_with_100_targets_is_refused(shared_data, tmp_path, capsys):
    src = shared_data("fasttrack_14", "frames.mkv")
    rc = main(["track", str(src), "--out", str(tmp_path / "o"), "--n-targets", "100", "--video-seconds", "0"])
    err = capsys.readouterr().err
    assert rc != 0 and "frames.mkv" in err and "asked for 100" in err
    assert "--n-targets 14" in err


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_still_image_names_the_file(tmp_path, capsys, suffix):
    img = tmp_path / f"still{suffix}"
    cv2.imwrite(str(img), np.full((120, 160), 180, np.uint8))
    rc = main(["track", str(img), "--out", str(tmp_path / "o"), "--n-targets", "2", "--video-seconds", "0"])
    err = capsys.readouterr().err
    assert rc != 0 and f"still{suffix}" in err and "at least 3 frames" in err
