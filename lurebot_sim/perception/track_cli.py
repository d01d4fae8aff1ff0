"""``lurebot-sim track VIDEO_OR_EPISODE --out DIR``: track a video file, or render and track an episode.

- A video (anything OpenCV reads): every frame through the top tracker; positions
  in metres through a calibration file (``--calibration``) or, without one, a
  uniform scale (``--m-per-px``, BOBI's 0.001232759 by default) about the image
  centre; written as an episode file (``tracked.parquet``) and an overlay video.
- An episode file with agents ``lure``, ``fish``, ``robot`` and their yaw: rendered
  through the twin's cameras at its samples, tracked, scored against itself
  (``scores.json``), written as ``tracked.parquet`` + ``overlay.mp4`` (with the
  DLI's goal when the episode records one).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from lurebot_sim import cliflags
from lurebot_sim.perception.tracker import Tracker, TrackerConfig
from lurebot_sim.perception.video import VideoOpenError

BOBI_M_PER_PX = 0.001232759


class _SettingsError(ValueError):
    """Tracker settings that do not fit (bad value, unknown key): exit status 2."""
#: Fraction of a video's frames that may be lost before ``track`` exits non-zero (the episode is written anyway).
DEFAULT_MAX_LOST = 0.05
#: Exit status of ``track`` when the loss threshold is passed (2 is bad input).
EXIT_FRAMES_LOST = 3


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="a video file, or an episode file (.parquet) to render and track")
    cliflags.add_out(parser, what="output folder")
    parser.add_argument("--calibration", default=None, help="calibration JSON (videos: pixel → metre mapping)")
    parser.add_argument("--m-per-px", type=float, default=None,
                        help="videos without a calibration: metres per pixel about the arena centre (default: a "
                             "circular arena is the tank, else BOBI's 0.001232759, counted as assumed)")
    parser.add_argument("--n-targets", type=int, default=None, help="individuals to track (videos; default 2)")
    parser.add_argument("--tracker", default=None, metavar="JSON",
                        help="tracker settings: a JSON file (e.g. the tracker.json a run wrote, edited) or an inline "
                             "JSON object; its values override the self-configuration; {\"preset\": \"bobi\"} = BOBI's "
                             "512 px settings")
    parser.add_argument("--camera", default="ideal", help="episodes: camera model, 'ideal', 'realistic' or a JSON object")
    parser.add_argument("--video-seconds", type=cliflags.nonneg_number, default=60.0, help="length of the overlay video (0 = none)")
    parser.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    parser.add_argument("--identities", choices=("appearance", "motion"), default="appearance",
                        help="videos: 'appearance' (default) learns each animal's look from the video and keeps "
                             "identities through crossings; 'motion' keeps the frame-by-frame tracker's")
    parser.add_argument("--max-lost", type=float, default=DEFAULT_MAX_LOST, metavar="FRACTION",
                        help="videos: exit with status 3 when more than this fraction of the frames is lost "
                             f"(undecodable or missing; default {DEFAULT_MAX_LOST})")


def _json_arg(text, what):
    if text is None:
        return {}
    takes = "'ideal', 'realistic' or a JSON object" if what == "camera" else "a JSON object of settings"
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--{what} {text!r}: takes {takes}; this is not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"--{what} {text!r}: takes {takes}")
    return value


def uniform_calibration(image_size, m_per_px: float, tank_radius_m: float | None = None, centre_px=None):
    """A calibration for a video without one: an ideal lens, ``m_per_px`` on the floor, the arena
    centred on ``centre_px`` (default: the image centre)."""
    from lurebot_sim.constants import TANK_RADIUS
    from lurebot_sim.perception.calibration import TopCalibration

    if not m_per_px > 0:
        raise ValueError(f"m_per_px must be > 0; got {m_per_px}")
    radius_m = TANK_RADIUS if tank_radius_m is None else tank_radius_m
    w, h = image_size
    centre = (w / 2 - 0.5, h / 2 - 0.5) if centre_px is None else tuple(float(v) for v in centre_px)
    f = 1000.0
    k = np.array([[f, 0, w / 2 - 0.5], [0, f, h / 2 - 0.5], [0, 0, 1.0]])
    return TopCalibration(k, np.zeros(5), (w, h), centre, radius_m / m_per_px, radius_m)


def _arena_centre(cfg: TrackerConfig, size) -> tuple[float, float] | None:
    if cfg.mask_shape == "circle" and cfg.mask_centre_px is not None:
        return tuple(cfg.mask_centre_px)
    if cfg.mask_shape == "rectangle":
        x0, y0, x1, y1 = cfg.mask_rect_px
        return ((x0 + x1) / 2, (y0 + y1) / 2)
    return None


def configure_tracker(path, tracker: dict | None, max_frames: int | None = None, source: str | None = None,
                      fps: float = 30.0, identities: str = "appearance"):
    """The tracker for a video: self-configured from its frames (``autoconfigure``; tracks hidden under
    another carried only for identities by ``"appearance"``), the values in ``tracker`` overriding;
    ``{"preset": "bobi"}`` keeps BOBI's 512 px settings (the twin's preset).

    Returns ``(Tracker, settings_record)``, the record being what ``tracker.json`` holds.
    """
    from lurebot_sim.perception.autoconfig import autoconfigure, sample_frames, settings_json
    from lurebot_sim.perception.video import VideoFrames

    tracker = dict(tracker or {})
    preset = tracker.pop("preset", None)
    where = f"{source}: " if source else ""
    frames = VideoFrames(path, max_frames)
    w, h = frames.size
    if preset is not None:
        if preset != "bobi":
            raise ValueError(f"{where}key 'preset' must be 'bobi' (BOBI's 512 px settings); got {preset!r}")
        try:
            cfg = TrackerConfig.from_dict(tracker, source=source)
        except ValueError as exc:
            raise _SettingsError(str(exc)) from None
        origin = {k: ("override" if k in tracker else "preset bobi") for k in cfg.to_dict()}
        return Tracker(cfg, (h, w)), settings_json(cfg, {"origin": origin, "measured": {}})
    from lurebot_sim.perception.tracker import _check_type

    try:
        n = _check_type("n_targets", tracker.get("n_targets", 2), "int", where)
        sampled, first = sample_frames((fr.image for fr in frames), frames.counts.declared or None)
        ac = autoconfigure(sampled, n, first, overrides=tracker, fps=fps, source=source, video=str(path),
                           carry_hidden=identities == "appearance")
    except VideoOpenError:
        raise
    except ValueError as exc:
        raise _SettingsError(str(exc)) from None
    tr = Tracker(ac.config, (h, w), mask=ac.mask)
    tr.set_background(ac.background)
    record = ac.settings_json()
    record["counts"] = ac.report["counts"]
    tr.autoconfig = ac
    return tr, record


def track_video(path, out, calibration=None, m_per_px: float | None = None, tracker: dict | None = None,
                video_seconds: float = 60.0, max_frames: int | None = None, tracker_source: str | None = None,
                identities: str = "appearance", identity_settings: dict | None = None, progress=None,
                keep: dict | None = None):
    """Track every decodable frame of a video file; returns the :class:`Trajectories` written to
    ``out/tracked.parquet``: one row per frame index, NaN rows for the frames that could not be read
    (counted in ``metadata['counts']``, see :class:`lurebot_sim.perception.video.VideoFrames`).

    The tracker configures itself from the video (:func:`configure_tracker`); ``tracker``
    holds overrides (``tracker_source`` names their file in errors). Scale: ``m_per_px``,
    else a circular arena taken as the tank (radius ``TANK_RADIUS``), else BOBI's
    0.001232759 m/px (counted as ``scale_assumed``). Also written: ``tracker.json`` (the
    settings, editable, to pass back with ``--tracker``), ``trajectories.npy`` /
    ``trajectories.h5`` (idtracker.ai layout), ``trex/*.csv`` (TRex layout), ``overlay.mp4``.

    ``identities``: ``"appearance"`` (default) learns each animal's look from the video and
    assigns identities to whole fragments between crossings
    (:mod:`lurebot_sim.perception.identities`; ``identity_settings`` = fields of
    :class:`~lurebot_sim.perception.identities.IdentityConfig`), the identity probability
    of each sample written to every export; ``"motion"`` keeps the frame-by-frame
    tracker's identities (the confidence is then the tracker's own). An animal hidden under
    another through a complete overlap (:func:`lurebot_sim.perception.identities.hidden_under`)
    is reported at that animal's position, with half its confidence (counted as
    ``hidden_under_samples``). ``progress``: a
    callable taking a line of text (default: stderr). ``keep``: a dict that receives, with
    identities by appearance, the identity pass's inputs and result (``collector``, ``rows_px``: the
    tracker's rows before the relabelling, ``carriers``: :func:`~lurebot_sim.perception.identities.hidden_under`'s,
    ``identities``), for diagnostics such as
    :func:`~lurebot_sim.perception.identities.fragment_oracle`.
    """
    from lurebot_sim.constants import TANK_RADIUS
    from lurebot_sim.perception.calibration import Calibration
    from lurebot_sim.perception.exports import write_all
    from lurebot_sim.perception.video import VideoFrames
    from lurebot_sim.trajectories import Trajectories, write_trajectories

    path, out = Path(path), Path(out)
    frames = VideoFrames(path, max_frames)
    fps = frames.fps
    counts = {"fps_unknown": int(frames.fps_unknown)}
    w, h = frames.size
    if identities not in ("appearance", "motion"):
        raise _SettingsError(f"--identities must be 'appearance' or 'motion'; got {identities!r}")
    say = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    tr, record = configure_tracker(path, tracker, max_frames, tracker_source, fps, identities)
    cfg = tr.config
    collector = None
    if identities == "appearance" and cfg.n_targets >= 2 and cfg.body_length_px:
        from lurebot_sim.perception.identities import CropCollector, IdentityConfig

        try:
            id_cfg = IdentityConfig.from_dict(identity_settings, source="identity settings")
        except ValueError as exc:
            raise _SettingsError(str(exc)) from None
        collector = CropCollector(cfg.n_targets, cfg.body_length_px, id_cfg)
    scale_source = "calibration"
    if calibration is not None:
        cal = calibration if isinstance(calibration, Calibration) else Calibration.load(calibration)
        top = cal.top
        counts["uncalibrated"] = 0
    else:
        counts["uncalibrated"] = 1
        counts["scale_assumed"] = 0
        if m_per_px is not None:
            scale, scale_source = float(m_per_px), "--m-per-px"
        elif cfg.mask_shape == "circle" and cfg.mask_centre_px is not None:
            scale, scale_source = TANK_RADIUS / cfg.mask_radius_px, "arena circle taken as the tank radius"
        else:
            scale, scale_source = BOBI_M_PER_PX, "assumed: BOBI's m/px (no --m-per-px, no circular arena)"
            counts["scale_assumed"] = 1
            print(f"warning: {path}: no --m-per-px and no circular arena; metres use BOBI's {BOBI_M_PER_PX} m/px",
                  file=sys.stderr)
        top = uniform_calibration((w, h), scale, centre_px=_arena_centre(cfg, (w, h)))
        cal = Calibration(top)
    rows, heads, lat, px_rows, conf_rows, meas_rows = [], [], [], [], [], []
    writer = None
    n_video = int(round(video_seconds * fps))
    if n_video > 0:
        from lurebot_sim.perception.overlay import OverlayWriter
        writer = OverlayWriter(out / "overlay.mp4", cal, fps=fps)
    missing = np.full((cfg.n_targets, 2), np.nan)
    for fr in frames:  # undecodable frames are skipped by the reader and become NaN rows at their index
        k = fr.index
        while len(rows) < k:
            tr.update(None)  # a lost frame: the tracker's clock moves on (counted as dropped)
            rows.append(missing)
            px_rows.append(missing)
            heads.append(missing[:, 0])
            conf_rows.append(missing[:, 0])
            meas_rows.append(np.zeros(cfg.n_targets, bool))
            if collector is not None:
                collector.add(len(rows) - 1, None, None, None)
        res = tr.update(fr.image)
        lat.append(res.latency_s)
        if collector is not None:
            collector.add(k, tr.last_gray, tr.background, res)
        pos = np.where(res.measured[:, None], res.positions, np.nan)
        px_rows.append(pos)
        conf_rows.append(res.identity_confidence)
        meas_rows.append(np.asarray(res.measured, bool))
        rows.append(top.pixel_to_world(pos))
        heads.append(np.where(res.measured, top.heading_to_world(np.nan_to_num(pos), res.headings), np.nan))
        if writer is not None and k < n_video:
            from lurebot_sim.perception.pipeline import TrackedPoses

            tp = TrackedPoses(fr.time_s, np.full(3, np.nan), np.zeros((cfg.n_targets, 3)),
                              np.zeros((cfg.n_targets, 2)), res.measured, res.merged, False, res.latency_s, res)
            writer.add(fr.image, tp, names=[f"id{i}" for i in range(cfg.n_targets)])
    if writer is not None:
        writer.close()
    if not rows:
        raise ValueError(f"{path}: no frame could be read ({frames.counts.summary()})")
    merge_events = tr.finish()
    # identity-ambiguous crossings: merges after which some identity's confidence is under 0.5
    ambiguous = [e for e in merge_events if not all(v >= 0.5 for v in e["exit_confidence"].values())]
    crossings = {"merge_events": len(merge_events), "ambiguous": len(ambiguous),
                 "ambiguous_first_frames": [e["first_frame"] for e in ambiguous]}
    counts.update(tr.counts)
    counts.update(frames.counts.to_dict())
    counts.update({f"autoconfig_{k}": v for k, v in record.get("counts", {}).items()})
    agents = tuple(f"id{i}" for i in range(cfg.n_targets))
    caldict = cal.top.to_dict()
    caldict["derived"]["centre_px"] = cal.top.tank_centre_px.tolist()
    caldict["derived"]["scale_source"] = scale_source
    px, metres, conf, yaw = np.array(px_rows), np.array(rows), np.array(conf_rows, float), np.array(heads)
    measured = np.array(meas_rows)
    carrier = None
    if cfg.body_length_px:  # an animal hidden under another (a complete overlap) is reported where it lies
        from lurebot_sim.perception.identities import hidden_carriers, place_hidden

        # the followed stretches only where appearance decides the identities after (as carried tracks)
        carrier = hidden_carriers(px, cfg.body_length_px, follow=collector is not None)
        t_h, r_h, c_h = place_hidden(carrier, px, metres, yaw)
        conf[t_h, r_h] = 0.5 * np.nan_to_num(conf[t_h, c_h], nan=0.0)  # one blob, two animals: either may be which
        measured = measured | (carrier >= 0)
        counts["hidden_under_samples"] = int(len(t_h))
    id_report = {"method": "motion (the frame-by-frame tracker's identities)"}
    if collector is not None:
        from lurebot_sim.perception.identities import assign

        ids = assign(collector, conf, measured, progress=say, positions=px, carriers=carrier)
        if keep is not None:
            keep.update(collector=collector, rows_px=px.copy(), carriers=carrier, identities=ids)
        px, metres, yaw = ids.apply(px), ids.apply(metres), ids.apply(yaw)
        conf = ids.probability
        id_report = {"method": "appearance", "settings": collector.config.to_dict(), **ids.report,
                     "note": "merge_events and crossings name the tracker's rows, before this relabelling"}
        say(f"identities by appearance: {ids.report.get('fragments', 0)} fragments, "
            f"{ids.report.get('global_fragments', 0)} global fragments, "
            f"{ids.report.get('fragments_identified', 0)} identified, "
            f"{ids.report.get('frames_relabelled', 0)} frames relabelled ({ids.report['seconds']:.1f} s)"
            + (f"; {ids.report['skipped']}" if "skipped" in ids.report else ""))
    out.mkdir(parents=True, exist_ok=True)
    (out / "tracker.json").write_text(json.dumps(record, indent=2, default=float))
    exports = write_all(out, path.stem, px, metres, yaw, conf, fps, cfg.body_length_px or float("nan"),
                        cal.top.m_per_px(), cal.top.tank_centre_px)
    traj = Trajectories(positions=metres, dt=1.0 / fps, agents=agents, yaw=yaw,
                        roles={a: "fish" for a in agents}, extra={"identity_confidence": conf},
                        metadata={"source": str(path), "tracker_config": cfg.to_dict(),
                                  "tracker_settings": {"origin": record["origin"], "measured": record["measured"]},
                                  "counts": counts, "calibration": caldict, "merge_events": merge_events,
                                  "crossings": crossings, "identities": id_report,
                                  "exports": exports,
                                  "latency_median_ms": float(np.median(lat) * 1000),
                                  "frames": frames.counts.summary(),
                                  "frame_index_source": frames.counts.index_source})
    write_trajectories(out / "tracked.parquet", traj)
    return traj


def track_episode(path, out, camera: dict | None = None, tracker: dict | None = None, video_seconds: float = 60.0,
                  max_frames: int | None = None) -> dict:
    """Render an episode file through the twin's cameras, track it and score it against its own poses."""
    from lurebot_sim.perception.overlay import OverlayWriter
    from lurebot_sim.perception.scene import TwinScene, load_scene_model
    from lurebot_sim.perception.validation import (EpisodePoses, ValidationConfig, calibrate_for, render_and_track,
                                                   score, summary_text, to_trajectories)
    from lurebot_sim.trajectories import read_trajectories, write_trajectories

    path, out = Path(path), Path(out)
    traj = read_trajectories(path)
    if max_frames is not None:
        from lurebot_sim.trajectories import Trajectories

        traj = Trajectories(traj.positions[:max_frames], traj.dt, traj.agents,
                            None if traj.yaw is None else traj.yaw[:max_frames], traj.roles, traj.t0,
                            {k: v[:max_frames] for k, v in traj.extra.items()}, traj.metadata)
    source = EpisodePoses(traj)
    cfg = ValidationConfig(duration_s=traj.duration, camera=camera or {}, tracker=tracker or {})
    model = load_scene_model()
    scene = TwinScene(model)
    cal = calibrate_for(cfg, model)
    goal = traj.extra.get("goal")
    n_video = int(round(video_seconds / traj.dt))
    writer = OverlayWriter(out / "overlay.mp4", cal, fps=1.0 / traj.dt) if n_video > 0 else None

    def sink(k, frame, tracked):
        if writer is not None and k < n_video:
            writer.add(frame, tracked, truth=source.positions[k, :2], truth_z=(scene.lure_z, scene.fish_z),
                       goal=None if goal is None else goal[k], goal_z=scene.lure_z)

    t0 = time.perf_counter()
    res = render_and_track(cfg, model, cal, frame_sink=sink, source=source)
    if writer is not None:
        writer.close()
    scores = score(res)
    scores["wall_seconds"] = time.perf_counter() - t0
    scores["source"] = str(path)
    scores["frame_interval_s"] = traj.dt
    out.mkdir(parents=True, exist_ok=True)
    write_trajectories(out / "tracked.parquet", to_trajectories(res, "tracked", {"rendered_from": str(path)}))
    cal.save(out / "calibration.json")
    (out / "scores.json").write_text(json.dumps(scores, indent=2, default=float))
    print(summary_text(scores))
    return scores


def _starts_with(path: Path, magic: bytes) -> bool:
    with open(path, "rb") as fh:
        return fh.read(len(magic)) == magic


def run(args: argparse.Namespace) -> int:
    from lurebot_sim.trajectories.episode_file import episode_problem, read_episode

    src = Path(args.input)
    if not src.exists():
        print(f"error: {src}: no such file", file=sys.stderr)
        return 2
    tracker_source = None
    if args.tracker is not None and not args.tracker.lstrip().startswith("{"):
        from lurebot_sim.perception.autoconfig import load_settings

        tracker_source = args.tracker
        try:
            tracker = load_settings(args.tracker)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    else:
        tracker = _json_arg(args.tracker, "tracker")
        tracker_source = "--tracker" if args.tracker is not None else None
    if args.n_targets is not None:
        tracker["n_targets"] = args.n_targets
    camera = {"ideal": {}, "realistic": {"preset": "realistic"}}.get(args.camera)
    if camera is None:
        camera = _json_arg(args.camera, "camera")
    cliflags.writable_dir(args.out)
    problem = episode_problem(src)
    if problem is None:
        try:
            read_episode(src)  # the data pages too: a file damaged inside is refused here, not mid-render
        except ValueError as exc:
            problem = str(exc)
    if problem is not None and (src.suffix.lower() == ".parquet" or _starts_with(src, b"PAR1")):
        print(f"error: not a readable episode file: {problem}", file=sys.stderr)
        return 2
    if problem is None:
        # an episode is rendered by the twin: its tracker is BOBI's preset, overridden field by field
        if tracker.pop("preset", "bobi") != "bobi":
            print(f"error: {tracker_source}: key 'preset' must be 'bobi'", file=sys.stderr)
            return 2
        track_episode(src, args.out, camera, tracker, args.video_seconds, args.max_frames)
        return 0
    if not 0.0 <= args.max_lost <= 1.0:
        print(f"error: --max-lost must be a fraction in [0, 1]; got {args.max_lost}", file=sys.stderr)
        return 2
    try:
        traj = track_video(src, args.out, args.calibration, args.m_per_px, tracker, args.video_seconds,
                           args.max_frames, tracker_source=tracker_source,
                           identities=getattr(args, "identities", "appearance"))
    except (VideoOpenError, _SettingsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    found = np.isfinite(traj.positions[..., 0]).mean(axis=0)
    print(f"{traj.n_samples} frames tracked; identities measured in {np.round(found * 100, 1).tolist()} % of frames; "
          f"written to {Path(args.out) / 'tracked.parquet'}; settings in {Path(args.out) / 'tracker.json'}")
    cr = traj.metadata["crossings"]
    c = traj.metadata["counts"]
    print(f"{cr['merge_events']} merged-blob episodes ({cr['ambiguous']} left an identity under 0.5 confidence); "
          f"{c['merged_blob_splits']} splits, {c['coasted_track_frames']} coasted track-frames, "
          f"{c['relinked_tracks']} re-links"
          + (f" ({c['relinked_beyond_gate']} more beyond the gate)" if c.get("relinked_beyond_gate") else "")
          + (f"; {c['hidden_under_samples']} samples of animals hidden under another reported at its position"
             if c.get("hidden_under_samples") else ""))
    c = traj.metadata["counts"]
    lost, span = c["frames_lost"], max(c["frames_declared"], traj.n_samples)
    if lost or c["frame_index_uncertain"]:
        print(f"{src}: {traj.metadata['frames']}", file=sys.stderr)
    if span and lost / span > args.max_lost:
        print(f"error: {src}: {lost} of {span} frames lost ({100 * lost / span:.1f} %), more than --max-lost "
              f"{args.max_lost:g}; the frames read are in {Path(args.out) / 'tracked.parquet'}", file=sys.stderr)
        return EXIT_FRAMES_LOST
    return 0
