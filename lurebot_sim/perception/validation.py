"""Tracking validation: render a scripted episode with exact ground truth, track it, score it.

The episode is kinematic (no dynamics): the lure follows a smooth path with the
robot under it (magnet over magnet), the fish alternates between following the
lure at a varying offset (close passes, touching, overlapping: merged blobs)
and swimming freely along the wall, with burst-like speed changes. Frames can
be dropped and the light changed on schedule. Scored with py-motmetrics, the
position and heading errors, the per-frame latency, and the perception gap
(Hellinger distance of every observable between true and tracked trajectories).

Entry point for ``lurebot-sim run experiments/tracking_validation.toml``:
:func:`run_validation`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path

import mujoco
import numpy as np

from lurebot_sim.perception.calibration import Calibration, calibrate_twin
from lurebot_sim.perception.camera_model import CameraModel
from lurebot_sim.perception.motion import ScriptedMotion
from lurebot_sim.perception.pipeline import CAMERA_RATE_HZ, Perception
from lurebot_sim.perception.render import BOTTOM_TRACKING, TOP_TRACKING, CameraRenderer
from lurebot_sim.perception.scene import Pose2D, TwinScene, load_scene_model
from lurebot_sim.perception.scoring import error_scores, latency_scores, mot_scores
from lurebot_sim.perception.tracker import TrackerConfig
from lurebot_sim.tables import Table, TableError, bounds, check_keys, problem, value

AGENTS = ("lure", "fish", "robot")
ROLES = {"lure": "lure", "fish": "fish", "robot": "robot"}


# ------------------------------------------------------------------------ the run
def _look(v):
    if not v:
        return None
    from lurebot_sim.perception.realism import look_names

    return None if v in look_names(512) else (f"must be one of {look_names(512)} (looks measured at the twin's "
                                              "512 px scale) or ''")


@dataclass
class ValidationConfig(Table):
    """One validation run: the TOML's ``[episode]`` table, and its ``[camera]``, ``[tracker]`` and ``[motion]``."""

    duration_s: float = value(300.0, 0.0, unit="s", lo_open=True)
    seed: int = value(0)
    #: frame indices the top camera fails to deliver (the tracker gets ``None``)
    dropped_frames: tuple[int, ...] = value((), kind=tuple, item=int)
    #: "learn": MOG2 learns the background over the first frames (BOBI); "empty_tank": a render without animals
    background: str = value("learn", choices=("learn", "empty_tank"))
    #: the match gate for the MOT scores (m)
    match_threshold_m: float = value(0.01, 0.0, unit="m", lo_open=True)
    #: a look measured on real footage (floor texture, vignetting, flicker, noise, fish contrast; and,
    #: unless the name ends in "_static", blur, correlated noise and the fish's shape jitter): a name
    #: of :func:`lurebot_sim.perception.realism.look_names` rendered at the twin's 512 px, or "" (none)
    look: str = value("", test=_look)
    camera: dict = value({}, table=False, test=lambda d: problem(_camera_table, d))
    tracker: dict = value({}, table=False, test=lambda d: problem(_tracker_table, d))
    motion: dict = value({}, table=False, test=lambda d: problem(_motion_table, d))


@dataclass
class EpisodeResult:
    times: np.ndarray
    truth_positions: np.ndarray  # (T, 3, 2) lure, fish, robot
    truth_yaw: np.ndarray  # (T, 3)
    tracked_positions: np.ndarray  # (T, 3, 2), measured only (NaN otherwise); robot from the bottom camera
    tracked_estimates: np.ndarray  # (T, 3, 2), measured or predicted (what a controller would use)
    tracked_yaw: np.ndarray  # (T, 3)
    merged: np.ndarray  # (T, 2)
    latencies_s: np.ndarray
    render_s: np.ndarray
    counts: dict
    calibration: Calibration


class EpisodePoses:
    """Poses of a recorded episode (agents ``lure``, ``fish``, ``robot`` with yaw), linearly
    interpolated between samples, so any episode file can be rendered and tracked."""

    def __init__(self, traj):
        missing = [a for a in AGENTS if a not in traj.agents]
        if missing:
            raise ValueError(f"an episode to render needs agents {AGENTS}; {missing} missing from {traj.agents}")
        if traj.yaw is None:
            raise ValueError("an episode to render needs the agents' yaw")
        idx = [traj.agent_index(a) for a in AGENTS]
        self.times = traj.times
        self.positions = traj.positions[:, idx]
        self.yaw = traj.yaw[:, idx]
        self._unwrapped = np.unwrap(np.nan_to_num(self.yaw), axis=0)

    def arrays(self, times):
        return self.positions, self.yaw

    def poses(self, t: float) -> dict[str, Pose2D]:
        out = {}
        for i, name in enumerate(AGENTS):
            x = np.interp(t, self.times, self.positions[:, i, 0])
            y = np.interp(t, self.times, self.positions[:, i, 1])
            h = np.interp(t, self.times, self._unwrapped[:, i])
            out[name] = Pose2D(float(x), float(y), float(h))
        return out


def render_and_track(cfg: ValidationConfig, model: mujoco.MjModel | None = None,
                     calibration: Calibration | None = None, frame_sink=None, progress: bool = False,
                     source=None) -> EpisodeResult:
    """Render an episode through the camera model, track it, and keep truth and tracks side by side.

    ``source``: the poses to render (default: the :class:`ScriptedMotion` of ``cfg``;
    :class:`EpisodePoses` renders a recorded episode at its own samples).
    ``frame_sink(k, top_frame, tracked_poses)``, if given, sees every frame (for the overlay video).
    """
    model = model or load_scene_model()
    scene = TwinScene(model)
    motion = source or ScriptedMotion(seed=cfg.seed, lure_magnet_offset=scene.lure_magnet_offset, **cfg.motion)
    cam = CameraModel.from_dict(cfg.camera) if cfg.camera else CameraModel()
    bottom_cam = CameraModel(electrons_per_dn=cam.electrons_per_dn, read_noise_dn=cam.read_noise_dn,
                             seed=cam.seed + 1)
    if calibration is None:
        calibration = calibrate_for(cfg, model)
    perception = Perception(calibration, TrackerConfig.from_dict(cfg.tracker), lure_z=scene.lure_z,
                            fish_z=scene.fish_z, lure_magnet_offset=scene.lure_magnet_offset)
    data = mujoco.MjData(model)
    if cfg.look:
        from lurebot_sim.perception.realism import look_settings

        top_settings = look_settings(cfg.look, seed=cfg.seed)
    else:
        top_settings = TOP_TRACKING
    top = CameraRenderer(model, "top", top_settings, camera_model=cam)
    bottom = CameraRenderer(model, "bottom", BOTTOM_TRACKING, camera_model=bottom_cam, share=top)
    if cfg.background == "empty_tank":
        scene.hide_fish(data)
        scene.set(data, lure=Pose2D(50.0, 0.0, 0.0))
        top.sync(data)
        perception.tracker.set_background(top.finish(top.render_pinhole()))
    k_top = top.intrinsics()
    if isinstance(motion, EpisodePoses):
        times = motion.times
    else:
        times = np.arange(int(round(cfg.duration_s * CAMERA_RATE_HZ))) / CAMERA_RATE_HZ
    n = len(times)
    truth_p, truth_y = motion.arrays(times)
    tracked = np.full((n, 3, 2), np.nan)
    est = np.full((n, 3, 2), np.nan)
    tyaw = np.full((n, 3), np.nan)
    merged = np.zeros((n, 2), bool)
    lat = np.zeros(n)
    rend = np.zeros(n)
    dropped = set(cfg.dropped_frames)
    t_start = time.perf_counter()
    for k in range(n):
        t = times[k]
        r0 = time.perf_counter()
        subs = []
        for ts in cam.subframe_times(t):
            p = motion.poses(ts)
            bend = motion.fish_bend(ts, scene.fish_chain) if hasattr(motion, "fish_bend") else None
            scene.set(data, fish=p["fish"], lure=p["lure"], robot=p["robot"], fish_bend=bend)
            top.sync(data)
            subs.append(top.render_pinhole())
        top_frame = top.finish(subs[0] if cam.is_ideal and len(subs) == 1 else cam.apply(subs, t, k_top))
        bottom_frame = bottom.render(data)
        rend[k] = time.perf_counter() - r0
        res = perception.process(None if k in dropped else top_frame, bottom_frame, t)
        lat[k] = res.latency_s
        for i in range(2):
            est[k, i] = res.poses[i, :2]
            if res.measured[i]:
                tracked[k, i] = res.poses[i, :2]
            tyaw[k, i] = res.poses[i, 2]
        merged[k] = res.merged[:2]
        if res.robot_measured:
            tracked[k, 2] = res.robot_pose[:2]
        est[k, 2] = res.robot_pose[:2]
        tyaw[k, 2] = res.robot_pose[2]
        if frame_sink is not None:
            frame_sink(k, top_frame, res)
        if progress and k and k % 1800 == 0:
            el = time.perf_counter() - t_start
            print(f"  {k}/{n} frames, {el:.0f} s ({k / el:.0f} frames/s)", flush=True)
    top.close()
    bottom.close()
    counts = perception.all_counts()
    counts.update({f"camera_{k}": v for k, v in cam.counts.items()})
    return EpisodeResult(times, truth_p, truth_y, tracked, est, tyaw, merged, lat, rend, counts, calibration)


def calibrate_for(cfg: ValidationConfig, model: mujoco.MjModel) -> Calibration:
    """Calibrate with the episode's lens and sensor, in a still scene (no blur) under steady light."""
    cam = CameraModel.from_dict(cfg.camera) if cfg.camera else CameraModel()
    bottom_cam = CameraModel(electrons_per_dn=cam.electrons_per_dn, read_noise_dn=cam.read_noise_dn,
                             seed=cam.seed + 1)
    return calibrate_twin(model, top_camera=cam.with_(exposure_s=0.0, light_steps=(), flicker_amplitude=0.0),
                          bottom_camera=bottom_cam, seed=cfg.seed)


def to_trajectories(res: EpisodeResult, which: str, metadata: dict | None = None):
    """The truth (``which='truth'``) or the tracked estimates (``'tracked'``) as :class:`Trajectories`."""
    from lurebot_sim.trajectories import Trajectories

    if which == "truth":
        pos, yaw = res.truth_positions, res.truth_yaw
    elif which == "tracked":
        pos, yaw = res.tracked_estimates, res.tracked_yaw
    else:
        raise ValueError(f"which must be 'truth' or 'tracked'; got {which!r}")
    meta = {"source": f"tracking validation ({which})", "frame_rate_hz": CAMERA_RATE_HZ,
            "counts": res.counts if which == "tracked" else {}}
    meta.update(metadata or {})
    extra = {"merged": res.merged.astype(float)} if which == "tracked" else {}
    return Trajectories(positions=pos, dt=1.0 / CAMERA_RATE_HZ, agents=AGENTS, yaw=yaw, roles=dict(ROLES),
                        extra=extra, metadata=meta)


def score(res: EpisodeResult, match_threshold_m: float = 0.01) -> dict:
    """Every figure of the validation for one tracked episode."""
    out = {"mot": mot_scores(res.truth_positions[:, :2], res.tracked_positions[:, :2], match_threshold_m)}
    out["errors"] = {}
    for i, name in enumerate(AGENTS):
        out["errors"][name] = error_scores(res.truth_positions[:, i:i + 1], res.tracked_positions[:, i:i + 1],
                                           res.truth_yaw[:, i:i + 1], res.tracked_yaw[:, i:i + 1])
    both = error_scores(res.truth_positions[:, :2], res.tracked_positions[:, :2], res.truth_yaw[:, :2],
                        res.tracked_yaw[:, :2])
    out["errors"]["lure+fish"] = both
    d = np.linalg.norm(res.truth_positions[:, 0] - res.truth_positions[:, 1], axis=1)
    out["close_passes"] = {"frames_within_35mm": int(np.sum(d < 0.035)), "frames_within_20mm": int(np.sum(d < 0.02)),
                           "frames_merged": int(np.sum(np.any(res.merged, axis=1))), "min_distance_mm": float(d.min() * 1000)}
    out["latency"] = latency_scores(res.latencies_s)
    out["render_median_ms"] = float(np.median(res.render_s) * 1000)
    out["counts"] = {k: int(v) for k, v in res.counts.items()}
    return out


def perception_gap(res: EpisodeResult, n_boot: int = 200, block_duration: float = 60.0) -> dict:
    """Hellinger distance of each observable, true vs tracked (blocks of ``block_duration`` s for the bootstrap)."""
    from lurebot_sim.analysis import compare

    cmp = compare([to_trajectories(res, "truth")], [to_trajectories(res, "tracked")], n_boot=n_boot,
                  label_a="truth", label_b="tracked", block_duration=block_duration)
    return {"H": {k: float(v) for k, v in cmp.h.items()}, "H_se": {k: float(v) for k, v in cmp.se.items()},
            "mean": float(cmp.mean), "mean_se": float(cmp.mean_se)}


# --------------------------------------------------------------------------- TOML entry
#: The degradation table's rows: camera-model settings layered on the ideal camera.
DEGRADATIONS = {
    "ideal": {},
    "noise": {"electrons_per_dn": 20.0, "read_noise_dn": 2.0},
    "blur": {"exposure_s": 1 / 60},
    "distortion": {"distortion": [-0.12, 0.03, 0.0, 0.0, 0.0]},
    "light (flicker, vignetting)": {"flicker_amplitude": 0.02, "vignetting": 0.15},
    "all (realistic)": {"preset": "realistic"},
}


def _camera_table(d: dict) -> dict:
    try:
        CameraModel.from_dict(d)  # the camera model's own checks
    except (TypeError, ValueError) as exc:
        raise TableError("", str(exc)) from None
    return dict(d)


def _tracker_table(d: dict) -> dict:
    TrackerConfig.from_table(d)
    return dict(d)


def _motion_table(d: dict) -> dict:
    return dict(check_keys(d, {f.name for f in fields(ScriptedMotion)}))


@dataclass(frozen=True)
class Video(Table):
    """``[video]``: the overlay video of the first ``seconds`` (0: none)."""

    seconds: float = value(30.0, 0.0, unit="s")
    path: str = value("overlay.mp4")


def _conditions(rows) -> str | None:
    for name, row in rows.items():
        row = dict(row) if isinstance(row, dict) else row
        tracker = row.pop("tracker", {}) if isinstance(row, dict) else {}
        bad = problem(_camera_table, row) or problem(_tracker_table, tracker)
        if bad:
            return f"row {name!r}: {bad}"
    return None


@dataclass(frozen=True)
class Degradation(Table):
    """``[degradation]``: the table's rows (camera-model settings, each with an optional ``tracker`` table) and the
    seconds each row runs."""

    duration_s: float = value(60.0, 0.0, unit="s", lo_open=True)
    conditions: dict = value(DEGRADATIONS, test=_conditions)


def read_validation(raw: dict) -> tuple[ValidationConfig, Video, Degradation]:
    """The tables of a tracking_validation file checked into their dataclasses: ``[episode]`` (its ``seed`` by
    default ``[experiment] seed``), ``[camera]`` (:class:`CameraModel`'s fields), ``[tracker]``
    (:class:`TrackerConfig`'s), ``[motion]`` (:class:`ScriptedMotion`'s), ``[video]``, ``[degradation]``
    (its rows by default :data:`DEGRADATIONS`). A :class:`~lurebot_sim.tables.TableError` names the table,
    the key and the value."""
    def read(table, parse):
        try:
            return parse(raw.get(table, {}))
        except TableError as exc:
            raise TableError(exc.key, exc.message, table) from None

    check_keys(raw, {"experiment", "episode", "camera", "tracker", "motion", "video", "degradation"}, noun="table")
    tables = {t: read(t, f) for t, f in (("camera", _camera_table), ("tracker", _tracker_table),
                                         ("motion", _motion_table))}
    seed = raw.get("experiment", {}).get("seed", 0)
    cfg = read("episode", lambda t: ValidationConfig.from_table(
        {"seed": seed, **check_keys(t, bounds(ValidationConfig))}, **tables))
    return cfg, read("video", Video.from_table), read("degradation", Degradation.from_table)


def run_validation(path_or_dict, out, quick: bool = False) -> int:
    """``lurebot-sim run experiments/tracking_validation.toml``: validate, write results under ``out``.

    Writes ``scores.json`` (MOT, errors, latency, counts, perception gap),
    ``degradation.md``/``.json`` (the table with noise/blur/distortion on),
    ``calibration.json``, ``truth.parquet`` and ``tracked.parquet`` (episode files),
    and ``overlay.mp4``. Returns 0 when every target is met, 1 otherwise.
    """
    from lurebot_sim.perception.overlay import OverlayWriter
    from lurebot_sim.trajectories import write_trajectories

    if isinstance(path_or_dict, dict):
        raw = path_or_dict
    else:
        from lurebot_sim.tables import read_toml

        raw = read_toml(path_or_dict)
    try:
        cfg, video, deg = read_validation(raw)
    except TableError as exc:
        raise ValueError(f"{path_or_dict if not isinstance(path_or_dict, dict) else '<dict>'}: {exc}") from None
    if quick:
        cfg = replace(cfg, duration_s=min(cfg.duration_s, 20.0))
        deg, video = replace(deg, duration_s=min(deg.duration_s, 10.0)), replace(video, seconds=min(video.seconds, 5.0))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = load_scene_model()
    t0 = time.perf_counter()
    calibration = calibrate_for(cfg, model)
    n_video = int(round(video.seconds * CAMERA_RATE_HZ))
    writer = (OverlayWriter(out / video.path, calibration, fps=CAMERA_RATE_HZ)
              if n_video > 0 else None)
    scene = TwinScene(model)
    motion = ScriptedMotion(seed=cfg.seed, lure_magnet_offset=scene.lure_magnet_offset, **cfg.motion)
    planes = (scene.lure_z, scene.fish_z, scene.lure_z)

    def sink(k, frame, tracked):
        if writer is not None and k < n_video:
            truth = motion.arrays(np.array([k / CAMERA_RATE_HZ]))[0][0]
            writer.add(frame, tracked, truth=truth[:2], truth_z=planes[:2])

    print(f"tracking validation: {cfg.duration_s:.0f} s episode, camera {cfg.camera or 'ideal'}", flush=True)
    res = render_and_track(cfg, model, calibration, frame_sink=sink, progress=True)
    wall = time.perf_counter() - t0
    if writer is not None:
        writer.close()
    scores = score(res, cfg.match_threshold_m)
    scores["wall_seconds"] = wall
    scores["duration_s"] = cfg.duration_s
    try:
        scores["perception_gap"] = perception_gap(res)
    except Exception as exc:  # the analysis room may reject too short an episode; say so in the results
        scores["perception_gap"] = {"error": f"{type(exc).__name__}: {exc}"}
    top = res.calibration.top
    k_true = np.array(res.calibration.metadata["true_top_camera_matrix"])
    scores["calibration"] = {
        "focal_px": top.focal_px, "focal_true_px": float(k_true[0, 0]),
        "focal_rel_error": top.focal_px / k_true[0, 0] - 1.0,
        "m_per_px_floor": top.m_per_px(), "m_per_px_floor_true": _true_floor_scale(model),
        "scale_rel_error": top.m_per_px() / _true_floor_scale(model) - 1.0,
        "tank_centre_px": top.tank_centre_px.tolist(), "reprojection_rms_px": top.reprojection_rms_px,
        "bottom_residual_rms_mm": res.calibration.bottom.residual_rms_m * 1000.0}
    targets = targets_met(scores)
    scores["targets"] = targets
    res.calibration.save(out / "calibration.json")
    meta = {"validation_config": {k: getattr(cfg, k) for k in ("duration_s", "seed", "background",
                                                              "match_threshold_m", "look")},
            "camera_model": CameraModel.from_dict(cfg.camera).to_dict() if cfg.camera else CameraModel().to_dict(),
            "tracker_config": TrackerConfig.from_dict(cfg.tracker).to_dict()}
    if cfg.look:  # every setting of the look and realism profile the top camera rendered with
        from dataclasses import asdict

        from lurebot_sim.perception.realism import look_of

        meta["look_settings"] = asdict(look_of(cfg.look, cfg.seed))
    write_trajectories(out / "truth.parquet", to_trajectories(res, "truth", meta))
    write_trajectories(out / "tracked.parquet", to_trajectories(res, "tracked", meta))
    (out / "scores.json").write_text(json.dumps(scores, indent=2, default=float))
    print(summary_text(scores), flush=True)

    if deg.conditions:
        rows = degradation_table(cfg, model, deg.conditions, deg.duration_s)
        (out / "degradation.json").write_text(json.dumps(rows, indent=2, default=float))
        md = degradation_markdown(rows)
        (out / "degradation.md").write_text(md)
        print(md, flush=True)
    return 0 if all(targets.values()) else 1


def _true_floor_scale(model) -> float:
    """Metres per pixel on the floor (z = 0) of the ideal pinhole ``top`` camera, from the model."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    f = 256 / np.tan(np.radians(model.cam_fovy[cid]) / 2)
    return float(d.cam_xpos[cid][2] / f)


TARGETS = {"mota": (">=", 0.98), "idf1": (">=", 0.99), "position_rmse_mm": ("<=", 1.5),
           "heading_median_deg": ("<=", 10.0)}


def targets_met(scores: dict) -> dict[str, bool]:
    e = scores["errors"]["lure+fish"]
    vals = {"mota": scores["mot"]["mota"], "idf1": scores["mot"]["idf1"],
            "position_rmse_mm": e.get("position_rmse_mm", np.inf), "heading_median_deg": e.get("heading_median_deg", np.inf)}
    return {k: bool(vals[k] >= v if op == ">=" else vals[k] <= v) for k, (op, v) in TARGETS.items()}


def summary_text(s: dict) -> str:
    m, e = s["mot"], s["errors"]["lure+fish"]
    lines = [f"MOTA {m['mota']:.4f}  IDF1 {m['idf1']:.4f}  ID switches {m['id_switches']}  misses {m['misses']}  "
             f"FP {m['false_positives']}  MOTP {m['motp_mm']:.2f} mm",
             f"position RMSE {e.get('position_rmse_mm', np.nan):.2f} mm (median {e.get('position_median_mm', np.nan):.2f}, "
             f"p95 {e.get('position_p95_mm', np.nan):.2f}, max {e.get('position_max_mm', np.nan):.1f})  "
             f"heading median {e.get('heading_median_deg', np.nan):.2f} deg (p90 {e.get('heading_p90_deg', np.nan):.1f})",
             f"close passes: {s['close_passes']}",
             f"latency {s['latency']}  render {s['render_median_ms']:.2f} ms/frame"]
    if "targets" in s:
        lines.append(f"targets: {s['targets']}")
    return "\n".join(lines)


def degradation_table(cfg: ValidationConfig, model, conditions: dict, duration_s: float) -> list[dict]:
    rows = []
    for name, cam in conditions.items():
        cam = dict(cam)
        tracker = dict(cfg.tracker)
        tracker.update(cam.pop("tracker", {}))
        c = ValidationConfig(duration_s=duration_s, seed=cfg.seed, dropped_frames=(), background=cfg.background,
                             match_threshold_m=cfg.match_threshold_m, camera=cam, tracker=tracker,
                             motion=cfg.motion, look=cfg.look)
        t0 = time.perf_counter()
        try:
            res = render_and_track(c, model)
        except Exception as exc:  # a camera too poor to calibrate or track is a result, not a crash
            rows.append({"condition": name, "camera": cam, "tracker": tracker, "error": f"{type(exc).__name__}: {exc}",
                         "wall_s": time.perf_counter() - t0})
            print(f"  degradation {name!r}: failed: {rows[-1]['error']}", flush=True)
            continue
        s = score(res, c.match_threshold_m)
        e = s["errors"]["lure+fish"]
        rows.append({"condition": name, "camera": cam, "tracker": tracker, "mota": s["mot"]["mota"], "idf1": s["mot"]["idf1"],
                     "id_switches": s["mot"]["id_switches"], "misses": s["mot"]["misses"],
                     "false_positives": s["mot"]["false_positives"], "motp_mm": s["mot"]["motp_mm"],
                     "position_rmse_mm": e.get("position_rmse_mm"), "heading_median_deg": e.get("heading_median_deg"),
                     "heading_p90_deg": e.get("heading_p90_deg"),
                     "robot_rmse_mm": s["errors"]["robot"].get("position_rmse_mm"),
                     "focal_rel_error": res.calibration.top.focal_px / np.array(
                         res.calibration.metadata["true_top_camera_matrix"])[0, 0] - 1,
                     "wall_s": time.perf_counter() - t0})
        print(f"  degradation {name!r}: MOTA {rows[-1]['mota']:.4f}, RMSE {rows[-1]['position_rmse_mm']:.2f} mm",
              flush=True)
    return rows


def _f(v, digits: int = 2) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def degradation_markdown(rows: list[dict]) -> str:
    head = ("| camera | MOTA | IDF1 | ID sw. | misses | FP | MOTP (mm) | pos. RMSE (mm) | heading median (°) | "
            "heading p90 (°) | robot RMSE (mm) |\n|---|---|---|---|---|---|---|---|---|---|---|\n")
    body = "".join(
        (f"| {r['condition']} | failed: {r['error']} |" + " |" * 9 + "\n") if "error" in r else
        (f"| {r['condition']} | {r['mota']:.4f} | {r['idf1']:.4f} | {r['id_switches']} | {r['misses']} | "
         f"{r['false_positives']} | {r['motp_mm']:.2f} | {_f(r['position_rmse_mm'])} | "
         f"{_f(r['heading_median_deg'])} | {_f(r['heading_p90_deg'], 1)} | {_f(r['robot_rmse_mm'])} |\n")
        for r in rows)
    return head + body
