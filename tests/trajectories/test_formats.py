"""Each tracker format, on files written here in that format around a known arena.

The positions are a synthetic pair (persistent random walkers that explore the whole
tank) drawn in pixels with a known centre and radius, y down as in an image, with gaps
cut in. Each reader must give back the shape, the frame rate, the gaps (NaN, not
filled) and the positions in metres; the scale found from the arena must be within
1 % of the true one (the fitted radius is the radius of the outermost centres, a
fraction of a per cent inside the wall for these walkers).
"""

import gzip
import json

import numpy as np
import pytest

from lurebot_sim import read_trajectories
from lurebot_sim.constants import TANK_RADIUS
from lurebot_sim.trajectories import FORMATS, detect_format, read_folder
from lurebot_sim.trajectories.synthetic import random_walk_pair

FPS = 30.0
CENTRE = (642.0, 517.0)  # px
RADIUS_PX = 331.0
M_PER_PX = TANK_RADIUS / RADIUS_PX
GAP0 = slice(200, 230)  # fish0 missing
GAP1 = slice(4000, 4003)  # fish1 missing


@pytest.fixture(scope="module")
def truth():
    ep = random_walk_pair(300.0, dt=1 / FPS, substeps=1, seed=3)[0]
    m = ep.positions.copy()
    m[GAP0, 0] = np.nan
    m[GAP1, 1] = np.nan
    px = np.empty_like(m)
    px[..., 0] = CENTRE[0] + m[..., 0] / M_PER_PX
    px[..., 1] = CENTRE[1] - m[..., 1] / M_PER_PX  # image rows grow downwards
    prob = np.where(np.isfinite(m[..., 0]), 0.9, np.nan)
    return m, px, prob


def check(tr, m, *, scale_tol=0.01, centre_tol=0.01, fps=FPS, scale=M_PER_PX):
    assert tr.positions.shape == m.shape
    assert tr.dt == pytest.approx(1 / fps, rel=1e-6)
    assert np.isnan(tr.positions[GAP0, 0]).all() and np.isnan(tr.positions[GAP1, 1]).all()
    assert np.isfinite(tr.positions[GAP0, 1]).all()
    assert int(np.isnan(tr.positions[..., 0]).sum()) == int(np.isnan(m[..., 0]).sum())  # no gap filled or made
    rec = tr.metadata["import"]
    assert rec["scale_m_per_unit"] == pytest.approx(scale, rel=scale_tol)
    ok = np.isfinite(m).all(axis=2)
    # Positions agree to the scale error times the distance from the centre, plus the centre error,
    # plus the rounding of the file (2 decimals of a pixel in the text formats).
    err = np.abs(tr.positions[ok] - m[ok]).max()
    assert err < (scale_tol + centre_tol) * TANK_RADIUS + 0.006 * M_PER_PX
    assert tr.metadata["assumptions"] and tr.metadata["import"]["fps_source"]
    return rec


def test_idtracker_txt_plain_and_gzip(tmp_path, truth, capsys):
    m, px, prob = truth
    rows = ["X1\tY1\tProbId1\tX2\tY2\tProbId2\t"]
    for t in range(len(px)):
        vals = [px[t, 0, 0], px[t, 0, 1], prob[t, 0], px[t, 1, 0], px[t, 1, 1], prob[t, 1]]
        rows.append("\t".join("NaN" if not np.isfinite(v) else f"{v:.2f}" for v in vals) + "\t")
    text = "\n".join(rows) + "\n"
    plain = tmp_path / "trajectories.txt"
    plain.write_text(text)
    gz = tmp_path / "one.txt.gz"
    gz.write_bytes(gzip.compress(text.encode()))
    for f in (plain, gz):
        assert detect_format(f) == "idtracker-txt"
        with pytest.raises(ValueError, match="fps="):
            read_trajectories(f)
        tr = read_trajectories(f, fps=FPS)
        rec = check(tr, m)
        assert rec["fps_source"] == "given" and rec["arena"]["method"] == "circle fit to the data"
        assert rec["arena"]["radius"] == pytest.approx(RADIUS_PX, rel=0.01)
        np.testing.assert_allclose(rec["arena"]["center"], CENTRE, atol=0.01 * RADIUS_PX)
        np.testing.assert_allclose(tr.extra["id_probability"], prob, equal_nan=True)
    assert "radius" in capsys.readouterr().err  # the assumptions are printed
    # A given scale and centre are used as given.
    tr = read_trajectories(plain, fps=FPS, scale=M_PER_PX, center=CENTRE, verbose=False)
    np.testing.assert_allclose(tr.positions, m, atol=0.006 * M_PER_PX, equal_nan=True)  # 2-decimal pixels


def idtrackerai_dict(px, prob, with_border=False):
    d = {"trajectories": px, "frames_per_second": FPS, "body_length": 30.0, "version": "5.2.3",
         "id_probabilities": prob[..., None], "setup_points": {}, "identities_groups": {}, "areas": {"mean": [1, 2]}}
    if with_border:
        a = np.linspace(0, 2 * np.pi, 40, endpoint=False)
        d["setup_points"] = {"border": np.column_stack([CENTRE[0] + RADIUS_PX * np.cos(a),
                                                        CENTRE[1] + RADIUS_PX * np.sin(a)])}
    return d


def test_idtracker_npy_and_its_setup_points(tmp_path, truth):
    m, px, prob = truth
    f = tmp_path / "trajectories.npy"
    np.save(f, idtrackerai_dict(px, prob), allow_pickle=True)
    assert detect_format(f) == "idtracker-npy"
    tr = read_trajectories(f)
    rec = check(tr, m)
    assert rec["fps_source"] == "from the file" and rec["tracker_version"] == "5.2.3"
    np.testing.assert_allclose(tr.extra["id_probability"], prob, equal_nan=True)
    g = tmp_path / "with_border.npy"
    np.save(g, idtrackerai_dict(px, prob, with_border=True), allow_pickle=True)
    tr = read_trajectories(g)
    rec = check(tr, m, scale_tol=1e-9, centre_tol=1e-9)
    assert "setup points" in rec["arena"]["method"] and not rec["arena_check"]["mismatch"]
    # body length route: 30 px = 3 cm.
    by_bl = read_trajectories(f, body_length_m=0.03, center=CENTRE, verbose=False)
    assert by_bl.metadata["import"]["scale_m_per_unit"] == pytest.approx(0.001)


def test_idtracker_h5(tmp_path, truth):
    h5py = pytest.importorskip("h5py", reason="h5py is needed for idtracker.ai's .h5 files")
    m, px, prob = truth
    f = tmp_path / "trajectories.h5"
    with h5py.File(f, "w") as h:  # the layout idtracker.ai writes: arrays as datasets, scalars as attributes
        h.create_dataset("trajectories", data=px, compression="gzip")
        h.create_dataset("id_probabilities", data=prob[..., None], compression="gzip")
        h.attrs["frames_per_second"] = FPS
        h.attrs["body_length"] = 30.0
        h.attrs["version"] = "6.0.1"
        h.create_group("setup_points")
    assert detect_format(f) == "idtracker-h5"
    tr = read_trajectories(f)
    rec = check(tr, m)
    assert rec["fps_source"] == "from the file" and rec["tracker_version"] == "6.0.1"
    np.testing.assert_allclose(tr.extra["id_probability"], prob, equal_nan=True)


def test_idtrackerai_csv_folder(tmp_path, truth):
    m, px, prob = truth
    d = tmp_path / "trajectories_csv"
    d.mkdir()
    t = np.arange(len(px)) / FPS
    np.savetxt(d / "trajectories.csv", np.column_stack([t, px.reshape(len(px), -1)]), delimiter=",",
               header="time,x1,y1,x2,y2", comments="", fmt="%.3f")
    np.savetxt(d / "id_probabilities.csv", np.column_stack([t, prob]), delimiter=",",
               header="time,id_probabilities1,id_probabilities2", comments="", fmt="%.3e")
    (d / "attributes.json").write_text(json.dumps({"frames_per_second": FPS, "body_length": 30.0}))
    assert detect_format(d / "trajectories.csv") == "idtrackerai-csv"
    assert detect_format(d / "id_probabilities.csv") == "companion"
    eps = read_folder(d)  # the companion file is not an episode
    assert len(eps) == 1
    rec = check(eps[0], m)
    assert rec["fps_source"] == "from attributes.json"
    np.testing.assert_allclose(eps[0].extra["id_probability"], prob, rtol=1e-3, equal_nan=True)


CM_PER_PX = 0.08  # a TRex calibration (cm_per_pixel); the reader refits the scale to the tank


def trex_columns(px, j, first):
    frame = np.arange(first, len(px))
    x = px[first:, j, 0] * CM_PER_PX
    y = px[first:, j, 1] * CM_PER_PX
    miss = ~np.isfinite(x)
    x = np.where(miss, np.inf, x)
    y = np.where(miss, np.inf, y)
    return {"frame": frame.astype(float), "time": frame / FPS, "X#wcentroid": x, "Y#wcentroid": y,
            "X": x + 0.3, "Y": y, "missing": miss.astype(float), "SPEED": np.zeros_like(x)}


def test_trex_npz_and_csv(tmp_path, truth):
    m, px, prob = truth
    first = {0: 0, 1: 5}  # fish1 first seen at frame 5: its first frames are missing
    expect = m.copy()
    expect[:5, 1] = np.nan
    for ext in ("npz", "csv"):
        d = tmp_path / ext
        d.mkdir()
        for j in (0, 1):
            cols = trex_columns(px, j, first[j])
            if ext == "npz":
                np.savez(d / f"video_id{j}.npz", **cols)
            else:
                keys = list(cols)
                np.savetxt(d / f"video_id{j}.csv", np.column_stack([cols[k] for k in keys]), delimiter=",",
                           header=",".join(keys), comments="", fmt="%.6g")
        f = d / f"video_id0.{ext}"
        assert detect_format(f) == f"trex-{ext}"
        eps = read_folder(d)  # the two per-individual files make one episode
        assert len(eps) == 1
        tr = eps[0]
        assert np.isnan(tr.positions[:5, 1]).all()
        tr.positions[:5, 1] = m[:5, 1]  # the frames before fish1 appeared; the rest as for the other formats
        rec = check(tr, m, scale=M_PER_PX / CM_PER_PX)
        assert rec["unit"] == "cm" and rec["scale_vs_file_cm"] == pytest.approx(M_PER_PX / CM_PER_PX / 0.01, rel=0.01)
        assert rec["fps_source"].startswith("from the time column")
        # the same centre and scale for both (a refit would move the centre with the head offset)
        head = read_trajectories(f, position="head", verbose=False, scale=rec["scale_m_per_unit"],
                                 center=rec["arena"]["center"])
        assert np.nanmean(head.positions[:, 0, 0] - tr.positions[:, 0, 0]) > 0  # X is 0.3 cm right of X#wcentroid


def test_toulouse_layout_with_its_info_file(tmp_path, truth):
    m, px, prob = truth
    f = tmp_path / "exp1_positions.txt"
    np.savetxt(f, px.reshape(len(px), -1), header="x1 y1 x2 y2", comments="", fmt="%.2f")
    roi = [CENTRE[0] - RADIUS_PX, CENTRE[1] - RADIUS_PX, 2 * RADIUS_PX, 2 * RADIUS_PX]
    (tmp_path / "exp1_positions.json").write_text(json.dumps({"fps": FPS, "roi": roi}))
    assert detect_format(f) == "toulouse"
    tr = read_trajectories(f)
    rec = check(tr, m, scale_tol=1e-9, centre_tol=1e-9)
    assert rec["fps_source"] == "from exp1_positions.json" and "ROI" in rec["arena"]["method"]
    assert not rec["arena_check"]["mismatch"] and tr.metadata["counts"]["header_lines_skipped"] == 1
    # A ROI that does not match the data is flagged (counted and printed), not silently used.
    (tmp_path / "exp1_positions.json").write_text(json.dumps({"fps": 25, "roi": [0, 0, 400, 400]}))
    bad = read_trajectories(f, verbose=False)
    assert bad.metadata["counts"]["arena_record_vs_data_mismatch"] == 1 and "WARNING" in bad.metadata["assumptions"]
    assert bad.dt == pytest.approx(1 / 25)


def test_every_format_is_named_and_unknown_options_are_refused(tmp_path, truth):
    assert set(FORMATS) >= {"episode", "find-dat", "bobi-log", "idtracker-txt", "idtrackerai-csv", "idtracker-npy",
                            "idtracker-h5", "trex-npz", "trex-csv", "toulouse"}
    m, px, prob = truth
    f = tmp_path / "t.npy"
    np.save(f, idtrackerai_dict(px, prob), allow_pickle=True)
    with pytest.raises(TypeError, match="takes no option \\['dt'\\]"):
        read_trajectories(f, dt=0.1)
    with pytest.raises(ValueError, match="unknown format"):
        read_trajectories(f, format="nope")


def test_an_arena_the_animals_never_reached_is_refused(tmp_path):
    rng = np.random.default_rng(0)
    px = np.full((3000, 1, 2), 500.0) + rng.normal(0, 3, (3000, 1, 2))
    px[:, 0, 0] += np.linspace(0, 50, 3000)  # a short drift: no wall anywhere
    f = tmp_path / "bare.npy"
    np.save(f, px)
    with pytest.raises(ValueError, match="give one of") as err:
        read_trajectories(f, fps=30, verbose=False)
    msg = str(err.value)
    assert "bare.npy" in msg and "scale=" in msg and "arena=" in msg
    # the options it names work: the scale alone (the centre from the positions' extent, recorded) ...
    tr = read_trajectories(f, fps=30, scale=0.001, verbose=False)
    assert tr.metadata["import"]["center_source"].startswith("the middle of the positions' extent")
    assert np.nanmedian(tr.positions[..., 0]) == pytest.approx(0.0, abs=0.005)
    # ... or the arena
    tr = read_trajectories(f, fps=30, arena=(500.0, 500.0, 250.0), verbose=False)
    assert tr.metadata["import"]["scale_m_per_unit"] == pytest.approx(TANK_RADIUS / 250.0)
