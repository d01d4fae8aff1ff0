"""Pickled .npy files are read without running code from them."""

import os
import re
from pathlib import Path

import numpy as np
import pytest

import lurebot_sim
from lurebot_sim import read_trajectories
from lurebot_sim.trajectories import UnsafePickleError, load_npy, read_folder


class Payload:
    """Unpickling this calls os.system: what a crafted trajectories.npy would carry."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def crafted(path, marker):
    px = np.zeros((10, 1, 2))
    np.save(path, {"trajectories": px, "frames_per_second": 30.0, "stats": Payload(marker)}, allow_pickle=True)


def test_a_crafted_npy_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    f = tmp_path / "trajectories.npy"
    crafted(f, marker)
    # The payload is real: numpy's own loader would run it.
    np.load(f, allow_pickle=True)
    assert marker.exists()
    marker.unlink()
    with pytest.raises(UnsafePickleError, match=re.escape(str(f)) + r".*refused to unpickle (posix|nt|os)\.system"):
        read_trajectories(f, scale=1e-3, center=(0, 0))
    assert not marker.exists()
    with pytest.raises(UnsafePickleError):
        read_folder(tmp_path, scale=1e-3, center=(0, 0))  # what `lurebot-sim report FOLDER` reads
    assert not marker.exists()


def test_the_restricted_unpickler_reads_what_idtrackerai_writes(tmp_path):
    d = {"trajectories": np.arange(12.0).reshape(3, 2, 2), "frames_per_second": 25, "body_length": np.float64(41.5),
         "version": "5.2.3", "video_paths": ["a.avi"], "setup_points": {"border": np.ones((4, 2))},
         "stats": {"estimated_accuracy": 0.99}, "identities_labels": None, "id_probabilities": np.ones((3, 2, 1)),
         "areas": {"mean": np.array([1.0, 2.0])}, "ids": (1, 2), "names": {"x"}}
    f = tmp_path / "ok.npy"
    np.save(f, d, allow_pickle=True)
    back = load_npy(f)
    assert back.keys() == d.keys()
    np.testing.assert_array_equal(back["trajectories"], d["trajectories"])
    assert back["body_length"] == 41.5 and back["setup_points"]["border"].shape == (4, 2) and back["ids"] == (1, 2)
    np.save(tmp_path / "plain.npy", np.zeros((4, 2, 2)))
    assert load_npy(tmp_path / "plain.npy").shape == (4, 2, 2)
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(ValueError, match="junk.npy: not a .npy file"):
        load_npy(tmp_path / "junk.npy")


def test_no_unrestricted_unpickling_of_user_data_in_the_package():
    # Writing a pickle (np.save(allow_pickle=True)) is harmless; loading one unrestricted is not.
    root = Path(lurebot_sim.__file__).parent
    offenders = []
    for p in [*root.rglob("*.py"), *(root.parent / "controllers").rglob("*.py")]:
        for line in p.read_text().splitlines():
            if "``" in line:  # prose in a docstring
                continue
            if re.search(r"np\.load\(.*allow_pickle\s*=\s*True", line) or re.search(r"\bpickle\.loads?\(", line):
                offenders.append(f"{p.relative_to(root.parent)}: {line.strip()}")
    assert offenders == []


def test_a_npy_cut_inside_its_header_is_named_as_damaged(tmp_path):
    import numpy as np
    import pytest

    from lurebot_sim.trajectories.safe_npy import load_npy
    from lurebot_sim.trajectories.text_table import DamagedFileError

    whole = tmp_path / "whole.npy"
    np.save(whole, np.zeros((10, 2, 2)))
    cut = tmp_path / "cut.npy"
    cut.write_bytes(whole.read_bytes()[:100])  # the header is 128 bytes
    with pytest.raises(DamagedFileError, match=r"cut\.npy: truncated or damaged \.npy file: its header"):
        load_npy(cut)
    assert load_npy(whole).shape == (10, 2, 2)
