"""Footage of many twin fish with exact truth: each fish its own look, long complete overlaps.

``lurebot-sim crowd [--out DIR] [--fish 8] [--seconds 60] [--look zebrafish_8]``
renders the twin's top camera with ``--fish`` bending fish (the lure out of view) through a
measured look and its realism profile (:mod:`lurebot_sim.perception.realism`), scripted so
that fish swim onto one another and stay hidden under one another for many frames
(:class:`CrowdMotion`), writes the frames as a lossless video, tracks it as ``lurebot-sim
track`` does, with identities by motion and by appearance, and scores both against the
truth (``scores.json``).

Twin fish are one shape and one colour; real zebrafish are not, and identities by
appearance need what tells them apart. :func:`individuals` draws each fish's own look
(:class:`Individual`: its size, the width of its body, its shade, its fins' contrast, the
shade of each body segment) and :func:`dress` writes it into a compiled model's geoms and
sites: decoration only (the fish's bodies are mocap bodies with visual geoms, no mass, no
contact), on the perception room's own model, before it is rendered. The spreads and why
they are plausible are in :data:`SPREAD` and docs/perception.md.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco
import numpy as np

from lurebot_sim import cliflags
from lurebot_sim.angles import wrap_angle
from lurebot_sim.physics.fish_body import SEGMENTS
from lurebot_sim.physics.scene import agent_name


# ------------------------------------------------------------------------------ individual looks
@dataclass(frozen=True)
class Individual:
    """How one rendered fish differs from the twin's fish (factors; 1 = the MJCF's fish).

    ``length``: every dimension of the fish (a bigger fish); ``width``: its body's width on top
    (seen from above: a broader or slimmer fish); ``shade``: the colour of every segment (darker
    < 1 < paler); ``fin``: the last tail segment and the fin's colour on top of ``shade`` (their
    contrast); ``pattern``: per segment, head first, the colour on top of both (where along the
    body the fish is darker)."""

    length: float = 1.0
    width: float = 1.0
    shade: float = 1.0
    fin: float = 1.0
    pattern: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)


#: The relative SD of each factor of :class:`Individual` across fish (each drawn normal, clipped at
#: 2 SD). Adult zebrafish of one tank differ in length by a few per cent, females are broader than
#: males seen from above, and the pigment of the stripes and of the fins differs between individuals
#: (docs/perception.md, "Twin footage of many fish").
SPREAD = {"length": 0.03, "width": 0.06, "shade": 0.08, "fin": 0.15, "pattern": 0.06}


def individuals(n: int, seed: int = 0, spread: dict | None = None) -> list[Individual]:
    """``n`` fish looks drawn with :data:`SPREAD` (or ``spread``: the same keys), the same for the same seed."""
    sp = dict(SPREAD, **(spread or {}))
    bad = sorted(set(sp) - set(SPREAD))
    if bad:
        raise ValueError(f"unknown spread(s) {bad}; known: {sorted(SPREAD)}")
    rng = np.random.default_rng(seed)

    def draw(key, size=None):
        return 1.0 + sp[key] * np.clip(rng.standard_normal(size), -2.0, 2.0)

    return [Individual(float(draw("length")), float(draw("width")), float(draw("shade")), float(draw("fin")),
                       tuple(float(v) for v in draw("pattern", len(SEGMENTS)))) for _ in range(n)]


def dress(model: mujoco.MjModel, looks: list[Individual]) -> None:
    """Give fish ``j`` of a compiled model the look ``looks[j]``: its segments' geoms and sites scaled
    about each segment's frame (the chain's joints move with them, so it stays connected; the head's
    frame, the fish's pose, stays its silhouette's centroid), its geoms' colours scaled. Only the
    model's visual geoms and sites change: nothing the dynamics reads."""
    for j, ind in enumerate(looks):
        for k, seg in enumerate(SEGMENTS):
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, agent_name(seg, j))
            if b < 0:
                if k == 0:
                    raise ValueError(f"the model has no fish {agent_name('fish', j)!r} to dress")
                break
            geoms = np.flatnonzero(model.geom_bodyid == b)
            if np.any(model.geom_contype[geoms] | model.geom_conaffinity[geoms]) or model.body_mass[b] > 0:
                raise ValueError(f"{agent_name(seg, j)!r} is not decoration (it has contact or mass): not dressed")
            model.geom_size[geoms] *= ind.length
            model.geom_size[geoms, 1] *= ind.width
            model.geom_pos[geoms] *= ind.length
            sites = np.flatnonzero(model.site_bodyid == b)
            model.site_pos[sites] *= ind.length
            colour = ind.shade * ind.pattern[k] * (ind.fin if k >= len(SEGMENTS) - 2 else 1.0)
            model.geom_rgba[geoms, :3] = np.clip(model.geom_rgba[geoms, :3] * colour, 0.0, 1.0)


# ------------------------------------------------------------------------------ the motion
@dataclass
class CrowdMotion:
    """Closed-form-free scripted swimming of ``n_fish`` fish at ``fps``, with scripted complete overlaps.

    Each fish swims at its own cruising speed (``speed`` m/s, drawn per fish) modulated in bursts
    (``burst_depth``, period drawn in ``burst_period`` s; it kicks at every speed peak), turning
    by a random turning rate (SD ``turn_sd`` rad/s, correlation time ``turn_tau`` s) and away from
    the wall beyond ``wall_soft`` of ``arena_radius``. Every ``overlap_every_s`` s a free fish
    swims onto a free neighbour (catching up at up to ``chase_speed``), and lies on it (centre
    within ``overlap_offset`` m along its heading) for a time drawn in ``overlap_s``: one fish
    hides the other; then it leaves, turning back (``u_turn_fraction`` of the overlaps) or off to a
    side by 30–70°. Other crossings happen as they come.
    """

    n_fish: int = 8
    seconds: float = 60.0
    fps: float = 30.0
    seed: int = 0
    arena_radius: float = 0.2
    wall_soft: float = 0.75
    speed: tuple[float, float] = (0.05, 0.1)
    burst_depth: float = 0.6
    burst_period: tuple[float, float] = (0.45, 0.7)
    turn_sd: float = 2.0
    turn_tau: float = 0.5
    overlap_every_s: float = 1.5
    overlap_s: tuple[float, float] = (0.7, 1.5)
    overlap_offset: float = 0.002
    u_turn_fraction: float = 0.5
    chase_speed: float = 0.25

    def arrays(self) -> dict:
        """``positions`` (T, N, 2) m, ``heading`` (T, N) rad, ``kick_age`` / ``kick_speed`` / ``kick_turn``
        (T, N) (:meth:`lurebot_sim.physics.fish_body.FishBody.shape`'s arguments), ``overlaps`` (list of
        dicts: ``fish`` = (the fish that swam onto the other, the other), ``first_frame``, ``last_frame``,
        ``u_turn``), ``times`` (T,)."""
        rng = np.random.default_rng(self.seed)
        n, dt = self.n_fish, 1.0 / self.fps
        t_n = int(round(self.seconds * self.fps))
        r0 = self.arena_radius * np.sqrt(rng.uniform(0.0, 0.8, n))
        a0 = rng.uniform(-np.pi, np.pi, n)
        xy = np.stack([r0 * np.cos(a0), r0 * np.sin(a0)], axis=1)
        th = rng.uniform(-np.pi, np.pi, n)
        om = np.zeros(n)
        v0 = rng.uniform(*self.speed, n)
        period = rng.uniform(*self.burst_period, n)
        phase = rng.uniform(0.0, 1.0, n) * period
        pos = np.zeros((t_n, n, 2))
        head = np.zeros((t_n, n))
        mode = np.zeros(n, int)  # 0 free, 1 chasing, 2 lying on another, 3 hidden under
        partner = np.full(n, -1)
        until = np.zeros(n)
        offset = np.zeros(n)
        event = np.full(n, -1)  # the overlap a fish lying on another is in
        overlaps, next_event = [], 1.0
        for k in range(t_n):
            t = k * dt
            v = v0 * (1.0 + self.burst_depth * np.cos(2 * np.pi * (t - phase) / period))
            if t >= next_event:
                next_event += self.overlap_every_s
                free = np.flatnonzero(mode == 0)
                if len(free) >= 2:
                    j = int(rng.choice(free))  # the one that swims onto another
                    others = free[free != j]
                    d = np.linalg.norm(xy[others] - xy[j], axis=1)
                    i = int(others[np.argmin(d)])
                    if d.min() < 0.15:
                        mode[j], partner[j], until[j] = 1, i, t + 4.0
                        mode[i], partner[i] = 3, j  # reserved: swims on as it was
            # free swimming (the chased and the hiding fish swim on as free fish)
            om += -om * dt / self.turn_tau + self.turn_sd * math.sqrt(2 * dt / self.turn_tau) * rng.standard_normal(n)
            r = np.linalg.norm(xy, axis=1)
            inward = np.arctan2(-xy[:, 1], -xy[:, 0])
            push = np.clip((r / self.arena_radius - self.wall_soft) / (1 - self.wall_soft), 0.0, None)
            steer = om + 6.0 * push * np.array([wrap_angle(a - b) for a, b in zip(inward, th)])
            for f in range(n):
                if mode[f] == 1:  # chasing: head for where the other will be in 0.2 s
                    i = partner[f]
                    aim = xy[i] + 0.2 * v[i] * np.array([math.cos(th[i]), math.sin(th[i])])
                    want = math.atan2(aim[1] - xy[f, 1], aim[0] - xy[f, 0])
                    steer[f] = float(np.clip(wrap_angle(want - th[f]) / dt, -10.0, 10.0))
                    gap = float(np.linalg.norm(xy[i] - xy[f]))
                    v[f] = min(self.chase_speed, max(1.5 * v[i], v[f]), gap / dt)
                    if gap < 0.004:
                        mode[f], until[f] = 2, t + rng.uniform(*self.overlap_s)
                        offset[f] = rng.uniform(-1.0, 1.0) * self.overlap_offset
                        event[f] = len(overlaps)
                        overlaps.append({"fish": (int(f), int(i)), "first_frame": k})
                    elif t > until[f]:  # never caught up
                        mode[f], mode[i], partner[i], partner[f] = 0, 0, -1, -1
            th = th + steer * dt
            xy = xy + (v * dt)[:, None] * np.stack([np.cos(th), np.sin(th)], axis=1)
            r = np.linalg.norm(xy, axis=1)
            out = r > self.arena_radius
            xy[out] *= (self.arena_radius / r[out])[:, None]
            for f in np.flatnonzero(mode == 2):
                i = partner[f]
                xy[f] = xy[i] + offset[f] * np.array([math.cos(th[i]), math.sin(th[i])])
                th[f] = th[i]
                if t >= until[f]:  # leave: back the way it came, or off to a side
                    u = rng.uniform() < self.u_turn_fraction
                    th[f] = th[i] + (np.pi if u else rng.choice([-1, 1]) * rng.uniform(0.5, 1.2))
                    om[f] = 0.0
                    overlaps[event[f]].update(last_frame=k, u_turn=bool(u))
                    mode[f], mode[i], partner[f], partner[i] = 0, 0, -1, -1
            pos[k], head[k] = xy, th
        for e in overlaps:
            e.setdefault("last_frame", t_n - 1)
            e.setdefault("u_turn", False)
        times = np.arange(t_n) * dt
        # kicks at every speed peak: t = phase + m period
        last_kick = phase + np.floor((times[:, None] - phase) / period) * period
        age = times[:, None] - last_kick
        kick_k = np.clip(np.rint(last_kick * self.fps).astype(int), 0, t_n - 1)
        prev_k = np.clip(np.rint((last_kick - period) * self.fps).astype(int), 0, t_n - 1)
        cols = np.arange(n)[None, :]
        turn = np.array(wrap_angle(head[kick_k, cols] - head[prev_k, cols]))
        return {"positions": pos, "heading": head, "kick_age": age, "kick_speed": np.broadcast_to(
            v0 * (1 + self.burst_depth), age.shape).copy(), "kick_turn": turn, "overlaps": overlaps,
            "times": times}


# ------------------------------------------------------------------------------ rendering
def render_crowd(look: str, motion: CrowdMotion, appearance_seed: int | None = 0, sink=None):
    """Render ``motion`` through the top camera with the measured ``look`` (a name of
    :func:`lurebot_sim.perception.realism.look_names`), each fish dressed by :func:`individuals`
    (``appearance_seed=None``: all alike, the twin's fish). ``sink(k, frame)`` takes each frame
    (default: kept in memory and returned).

    Returns ``(frames (T, H, W) uint8 or None, truth_px (T, N, 2), body_length_px, script)``.
    """
    from lurebot_sim.perception.realism import look_settings
    from lurebot_sim.perception.render import CameraRenderer
    from lurebot_sim.perception.scene import Pose2D, TwinScene, load_scene_model

    n = motion.n_fish
    model = load_scene_model(fish=n)
    if appearance_seed is not None:
        dress(model, individuals(n, appearance_seed))
    scenes = [TwinScene(model, fish=j) for j in range(n)]
    data = mujoco.MjData(model)
    settings = look_settings(look, seed=motion.seed)
    from dataclasses import replace

    settings = replace(settings, look=replace(settings.look, frame_rate_hz=motion.fps))
    script = motion.arrays()
    pos, head = script["positions"], script["heading"]
    t_n = len(script["times"])
    frames = None if sink is not None else np.empty((t_n, settings.height, settings.width), np.uint8)
    scenes[0].set(data, lure=Pose2D(50.0, 0.0, 0.0))  # the lure out of view
    with CameraRenderer(model, "top", settings) as r:
        for k in range(t_n):
            for j, sc in enumerate(scenes):
                bend = sc.fish_chain.shape(script["kick_age"][k, j], script["kick_speed"][k, j],
                                           script["kick_turn"][k, j])
                sc.set(data, fish=Pose2D(float(pos[k, j, 0]), float(pos[k, j, 1]), float(head[k, j])),
                       fish_bend=bend)
            r.sync(data)
            img = r.finish(r.render_pinhole())
            if sink is None:
                frames[k] = img
            else:
                sink(k, img)
        k_mat = r.intrinsics()
        cam_z = float(r.camera_pose(data)[0][2])
    m_per_px = (cam_z - scenes[0].fish_z) / k_mat[0, 0]
    truth = np.stack([k_mat[0, 2] + pos[..., 0] / m_per_px, k_mat[1, 2] - pos[..., 1] / m_per_px], axis=-1)
    body_px = float(np.median([sc.fish_chain.length for sc in scenes])) / m_per_px
    return frames, truth, body_px, script


def write_video(path, frames_or_none=None, fps: float = 30.0):
    """A lossless grey video writer (FFV1 in Matroska): returns ``(sink(k, frame), close())``."""
    import cv2

    state = {}

    def sink(k, frame):
        if "w" not in state:
            h, w = frame.shape[:2]
            state["w"] = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (w, h), False)
            if not state["w"].isOpened():
                raise RuntimeError(f"OpenCV cannot write an FFV1 video at {path}")
        state["w"].write(frame)

    def close():
        if "w" in state:
            state["w"].release()

    return sink, close


def score_tracks(truth_px: np.ndarray, tracked_px: np.ndarray, body_length_px: float) -> dict:
    """MOT scores of tracked pixels against the truth, a match within half a body length."""
    from lurebot_sim.perception.scoring import mot_scores_px

    return mot_scores_px(truth_px, tracked_px, body_length_px / 2)


def render_and_score(out, n_fish: int = 8, seconds: float = 60.0, look: str = "zebrafish_8", seed: int = 0,
        appearance_seed: int | None = 0, identity_settings: dict | None = None, modes=("motion", "appearance"),
        progress=None, bar: bool = False) -> dict:
    """Render, track (``modes``: identities of ``lurebot-sim track``) and score; writes ``out/crowd.mkv``,
    one ``track`` folder per mode and ``out/scores.json``; returns the scores. ``progress(line)`` takes
    the summary lines (default: stderr); ``bar``: a progress bar over the rendered frames."""
    import h5py

    from lurebot_sim.perception.track_cli import track_video

    say = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    motion = CrowdMotion(n_fish=n_fish, seconds=seconds, seed=seed)
    video = out / "crowd.mkv"
    write, close = write_video(video, fps=motion.fps)
    frames_bar = cliflags.bar(int(round(seconds * motion.fps)), "crowd: rendering", bar, unit="frames")

    def sink(k, frame):
        write(k, frame)
        frames_bar.update(1)

    try:
        _, truth, body_px, script = render_crowd(look, motion, appearance_seed, sink=sink)
    finally:
        close()
        frames_bar.close()
    ov = script["overlaps"]
    say(f"crowd: {n_fish} fish, {len(script['times'])} frames, {len(ov)} scripted complete overlaps "
        f"({sum(e['u_turn'] for e in ov)} ending in a U-turn), median {np.median([e['last_frame'] - e['first_frame'] + 1 for e in ov]) if ov else 0:.0f} frames")
    res = {"look": look, "fish": n_fish, "seconds": seconds, "seed": seed, "appearance_seed": appearance_seed,
           "body_length_px": body_px, "overlaps": ov, "individuals": [asdict(i) for i in individuals(n_fish, appearance_seed)]
           if appearance_seed is not None else None, "scores": {}}
    for mode in modes:
        kept = {}
        traj = track_video(video, out / mode, tracker={"n_targets": n_fish}, video_seconds=0, identities=mode,
                           identity_settings=identity_settings if mode == "appearance" else None,
                           progress=lambda s: None, keep=kept)
        with h5py.File(out / mode / "trajectories.h5", "r") as f:
            px = f["trajectories"][()]
        res["scores"][mode] = s = score_tracks(truth, px, body_px)
        s["identities"] = {k: v for k, v in traj.metadata["identities"].items() if k != "settings"}
        say(f"crowd: identities by {mode}: MOTA {s['mota']:.4f}, IDF1 {s['idf1']:.4f}, {s['id_switches']} switches, "
            f"{s['misses']} misses, {s['false_positives']} false positives")
        if kept:  # the ceiling of the identity pass: every fragment given its true animal
            from lurebot_sim.perception.identities import fragment_oracle

            oracle = fragment_oracle(kept["collector"], kept["rows_px"], truth, body_px / 2, kept.get("carriers"))
            o = score_tracks(truth, oracle.apply(kept["rows_px"]), body_px)
            s["fragment_oracle"] = {k: o[k] for k in ("mota", "idf1", "id_switches", "misses", "false_positives")}
            say(f"crowd: with every fragment given its true animal: IDF1 {o['idf1']:.4f}, {o['id_switches']} "
                f"switches (the rest is lost outside fragments: merges and crossings)")
    (out / "scores.json").write_text(json.dumps(res, indent=1, default=float))
    return res


# ------------------------------------------------------------------------------ the verb
def configure(p) -> None:
    from lurebot_sim.perception.realism import look_names

    p.add_argument("--fish", type=cliflags.at_least(2), default=8, help="number of fish")
    p.add_argument("--seconds", type=cliflags.rendered("s"), default=60.0, help="length of the footage")
    p.add_argument("--look", default="zebrafish_8", choices=look_names(), help="the measured look and realism profile")
    cliflags.add_seed(p, 0, "the motion's seed (and the look's noise)")
    p.add_argument("--appearance-seed", type=cliflags.at_least(-1), default=0, metavar="N",
                   help="the seed of the fish's individual looks; -1: all alike (the twin's fish)")
    p.add_argument("--identities", default=None, metavar="JSON", help="identity settings (IdentityConfig fields)")
    cliflags.add_progress(p)
    cliflags.add_out(p, what="folder for crowd.mkv, one track folder per identity mode and scores.json")


def run(a) -> int:
    with cliflags.naming("--identities"):
        settings = json.loads(a.identities) if a.identities else None
        if settings is not None:  # refused before the render, not after it
            from lurebot_sim.perception.identities import IdentityConfig

            IdentityConfig.from_dict(settings)
    res = render_and_score(a.out, a.fish, a.seconds, a.look, a.seed,
                           None if a.appearance_seed < 0 else a.appearance_seed, settings,
                           bar=cliflags.progress(a))
    print(json.dumps({m: {k: s[k] for k in ("mota", "idf1", "id_switches", "misses", "false_positives")}
                      for m, s in res["scores"].items()}, indent=1))
    return 0
