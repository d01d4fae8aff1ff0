"""The one recordings pipeline behind `report` and `gap --reference`: read, leave out all-NaN episodes, preprocess."""

import numpy as np
import pytest

from lurebot_sim.trajectories import Trajectories, write_trajectories
from lurebot_sim.trajectories.recordings import load_recordings


def _write(path, n=600, seed=0, nan=False):
    rng = np.random.default_rng(seed)
    p = np.cumsum(rng.normal(0, 0.002, (n, 2, 2)), axis=0)
    p /= np.maximum(1.0, np.linalg.norm(p, axis=2, keepdims=True) / 0.2)
    if nan:
        p[:] = np.nan
    write_trajectories(path, Trajectories(positions=p, dt=0.12, agents=("a", "b"), roles={"a": "fish", "b": "fish"}))
    return p


def test_all_nan_episodes_are_named_counted_and_the_rest_kept(tmp_path):
    good = _write(tmp_path / "good.parquet", seed=1)
    _write(tmp_path / "blank.parquet", nan=True)
    warnings = []
    eps, info = load_recordings([tmp_path], what="condition 'x'", log=lambda m: None, warn=warnings.append)
    assert len(eps) == 1 and info["left_out_empty"] == 1
    assert len(warnings) == 1 and "blank.parquet" in warnings[0] and warnings[0].startswith("warning: condition 'x':")
    np.testing.assert_allclose(eps[0].positions, good)  # this project's episode files are not preprocessed (auto)
    assert info["usable_seconds"] == pytest.approx(600 * 0.12)


def test_errors_name_the_set_and_the_bad_input(tmp_path):
    with pytest.raises(ValueError, match=r"^reference: .*nowhere does not exist"):
        load_recordings([tmp_path / "nowhere"], what="reference")
    _write(tmp_path / "blank.parquet", nan=True)
    with pytest.raises(ValueError, match=r"no episode with a finite position .*1 all-NaN"):
        load_recordings([tmp_path], warn=lambda m: None)
    _write(tmp_path / "good.parquet")
    # An option no file takes: refused before reading when strict, reported as not taken otherwise.
    with pytest.raises(ValueError, match=r"--fps applies to none of the files"):
        load_recordings([tmp_path], options={"fps": 30.0}, strict=True)
    _, info = load_recordings([tmp_path], options={"fps": 30.0}, warn=lambda m: None)
    assert info["options"] == {}
