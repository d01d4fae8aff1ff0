"""Damaged recordings: a truncated or corrupt file is refused naming it; a folder leaves it out with a warning."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from lurebot_sim.trajectories import DamagedFileError, read_folder, read_trajectories
from lurebot_sim.trajectories.recordings import load_recordings


def _idtracker_text(n=3000, seed=0) -> bytes:
    """An idTracker pair recording (header X1 Y1 ProbId1 ...), two fish along the wall of a 300 px arena."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    rows = ["X1\tY1\tProbId1\tX2\tY2\tProbId2"]
    for k in range(n):
        a, b = 0.7 * t[k] + rng.normal(0, 0.01), -0.5 * t[k] + 2.0
        r1, r2 = 290 + rng.normal(0, 3), 280 + rng.normal(0, 3)
        rows.append(f"{400 + r1 * np.cos(a):.3f}\t{400 + r1 * np.sin(a):.3f}\tNaN\t"
                    f"{400 + r2 * np.cos(b):.3f}\t{400 + r2 * np.sin(b):.3f}\tNaN")
    return ("\n".join(rows) + "\n").encode()


@pytest.fixture
def recordings(tmp_path):
    whole = gzip.compress(_idtracker_text())
    good = tmp_path / "one.txt.gz"
    good.write_bytes(whole)
    return tmp_path, whole


def test_truncated_gzip_raises_a_value_error_naming_the_file(recordings):
    d, whole = recordings
    bad = d / "cut.txt.gz"
    bad.write_bytes(whole[: len(whole) // 3])
    with pytest.raises(DamagedFileError, match="cut.txt.gz") as err:
        read_trajectories(bad, fps=30, verbose=False)
    assert isinstance(err.value, ValueError)
    assert "truncated" in str(err.value)


def test_corrupt_gzip_raises_a_value_error_naming_the_file(recordings):
    d, whole = recordings
    data = bytearray(whole)
    mid = len(data) // 2
    data[mid:mid + 64] = bytes(64)  # a block of the deflate stream overwritten
    bad = d / "corrupt.txt.gz"
    bad.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupt.txt.gz"):
        read_trajectories(bad, fps=30, verbose=False)


def test_real_recording_cut_short_names_the_file(shared_data, tmp_path):
    src = shared_data("rummy_pairs", "one.txt.gz")
    bad = tmp_path / "one_cut.txt.gz"
    bad.write_bytes(src.read_bytes()[:50_000])
    with pytest.raises(DamagedFileError, match="one_cut.txt.gz"):
        read_trajectories(bad, fps=30, verbose=False)


def test_folder_leaves_the_damaged_file_out_with_a_warning(recordings, capsys):
    d, whole = recordings
    (d / "two.txt.gz").write_bytes(whole[: len(whole) // 2])
    left = []
    eps = read_folder(d, fps=30, verbose=False, left_out=left)
    assert len(eps) == 1 and eps[0].metadata["source"]["path"].endswith("one.txt.gz")
    assert [e["path"] for e in left] == [str(d / "two.txt.gz")]
    assert "two.txt.gz" in capsys.readouterr().err


def test_folder_of_only_damaged_files_raises(tmp_path, recordings):
    _, whole = recordings
    d = tmp_path / "all_bad"
    d.mkdir()
    (d / "a.txt.gz").write_bytes(whole[:1000])
    with pytest.raises(DamagedFileError, match="a.txt.gz"):
        read_folder(d, fps=30, verbose=False)


def test_recordings_pipeline_reports_the_damaged_file(recordings):
    d, whole = recordings
    (d / "two.txt.gz").write_bytes(whole[: len(whole) // 2])
    warned = []
    eps, info = load_recordings([d], options={"fps": 30}, log=lambda m: None, warn=warned.append)
    assert len(eps) == 1
    assert info["left_out_damaged"] == [str(d / "two.txt.gz")]


def test_truncated_npy_names_the_file(tmp_path):
    p = tmp_path / "trajectories.npy"
    np.save(p, np.zeros((500, 2, 2)))
    p.write_bytes(p.read_bytes()[:2000])
    with pytest.raises(DamagedFileError, match="trajectories.npy"):
        read_trajectories(p, fps=30, verbose=False)


def test_the_fish_calibrations_folder_leaves_the_damaged_file_out(recordings):
    from lurebot_sim.fish.targets import load_experiments

    d, whole = recordings
    (d / "two.txt.gz").write_bytes(whole[: len(whole) // 2])
    with pytest.warns(UserWarning, match="two.txt.gz"):
        experiments = load_experiments([d], fps=30)
    assert [e.name for e in experiments] == ["one"]
    with pytest.raises(DamagedFileError, match="two.txt.gz"):  # named on its own: refused
        load_experiments([d / "two.txt.gz"], fps=30)
