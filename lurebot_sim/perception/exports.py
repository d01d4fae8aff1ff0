"""Tracks written in the formats other tracking tools' users already read.

- ``trajectories.npy``: idtracker.ai's layout — a dict saved with ``np.save`` holding
  ``trajectories`` (frames, animals, 2) in pixels (NaN = not identified),
  ``id_probabilities`` (frames, animals, 1), ``frames_per_second``, ``body_length``
  (px), plus ``trajectories_m`` (metres, world frame: x right, y up, about the arena
  centre), ``m_per_px`` and ``centre_px`` (the arena centre taken as the origin). It is a pickle of plain numpy arrays and numbers; this
  project's own reader refuses anything else in it.
- ``trajectories.h5``: the same arrays as HDF5 datasets (``trajectories``,
  ``trajectories_m``, ``id_probabilities``), the numbers as attributes.
- ``trex/<stem>_fish<i>.csv``: one CSV per individual, TRex's export layout — one row
  per frame: ``frame``, ``time`` (s), ``missing`` (1 = not measured), ``X#wcentroid``,
  ``Y#wcentroid`` (the body centroid in cm, image frame as TRex writes it: origin top
  left, y down, cm = px × ``m_per_px`` × 100), ``X#px``, ``Y#px`` (pixels), ``ANGLE``
  (heading, rad, world frame: x right, y up), ``id_confidence``. The project's TRex reader
  reads it back with ``scale=0.01`` (TRex's cm kept).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_idtracker_npy(path, px: np.ndarray, metres: np.ndarray, confidence: np.ndarray, fps: float,
                        body_length_px: float, m_per_px: float, centre_px=None) -> Path:
    path = Path(path)
    obj = {"trajectories": np.asarray(px, float), "trajectories_m": np.asarray(metres, float),
           "id_probabilities": np.asarray(confidence, float)[..., None], "frames_per_second": float(fps),
           "body_length": float(body_length_px), "m_per_px": float(m_per_px)}
    if centre_px is not None:
        obj["centre_px"] = np.asarray(centre_px, float)
    np.save(path, obj, allow_pickle=True)
    return path


def write_h5(path, px: np.ndarray, metres: np.ndarray, confidence: np.ndarray, fps: float, body_length_px: float,
             m_per_px: float, centre_px=None) -> Path:
    import h5py

    path = Path(path)
    with h5py.File(path, "w") as f:
        f.create_dataset("trajectories", data=np.asarray(px, float), compression="gzip")
        f.create_dataset("trajectories_m", data=np.asarray(metres, float), compression="gzip")
        f.create_dataset("id_probabilities", data=np.asarray(confidence, float)[..., None], compression="gzip")
        f.attrs["frames_per_second"] = float(fps)
        f.attrs["body_length"] = float(body_length_px)
        f.attrs["m_per_px"] = float(m_per_px)
        if centre_px is not None:
            f.attrs["centre_px"] = np.asarray(centre_px, float)
        f.attrs["units"] = "trajectories: px (image frame); trajectories_m: m (world frame, y up)"
    return path


def write_trex_csv(folder, stem: str, px: np.ndarray, metres: np.ndarray, heading: np.ndarray,
                   confidence: np.ndarray, fps: float, m_per_px: float) -> list[Path]:
    folder = Path(folder)
    cm = np.asarray(px, float) * (100.0 * m_per_px)
    folder.mkdir(parents=True, exist_ok=True)
    t_n = px.shape[0]
    frame = np.arange(t_n)
    paths = []
    for i in range(px.shape[1]):
        missing = ~np.all(np.isfinite(px[:, i]), axis=1)
        cols = np.column_stack([frame, frame / fps, missing.astype(int), cm[:, i, 0], cm[:, i, 1],
                                px[:, i, 0], px[:, i, 1], heading[:, i], confidence[:, i]])
        p = folder / f"{stem}_fish{i}.csv"
        np.savetxt(p, cols, delimiter=",", fmt=["%d", "%.6f", "%d"] + ["%.6g"] * 6, comments="",
                   header="frame,time,missing,X#wcentroid,Y#wcentroid,X#px,Y#px,ANGLE,id_confidence")
        paths.append(p)
    return paths


def write_all(out, stem: str, px, metres, heading, confidence, fps, body_length_px, m_per_px,
              centre_px=None) -> dict[str, str]:
    """Every export above into ``out``; returns name → path."""
    out = Path(out)
    res = {"idtracker_npy": str(write_idtracker_npy(out / "trajectories.npy", px, metres, confidence, fps,
                                                    body_length_px, m_per_px, centre_px)),
           "h5": str(write_h5(out / "trajectories.h5", px, metres, confidence, fps, body_length_px, m_per_px,
                              centre_px))}
    res["trex_csv"] = str(out / "trex")
    write_trex_csv(out / "trex", stem, px, metres, heading, confidence, fps, m_per_px)
    return res
