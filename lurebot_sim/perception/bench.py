"""``lurebot-sim bench`` section: rendering, tracking, and both together at 512×512.

Rendering is software OpenGL (EGL + Mesa llvmpipe) on the CPU; the rows show
what each of MuJoCo's costly defaults costs here (4× multisampling, shadows)
and the cost of the first frame, side by side in one process.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from lurebot_sim.timing import Row, median_time

SECTION = "perception (cameras, tracker)"

_LP_SCRIPT = """
import os, time, statistics
import lurebot_sim, mujoco
from lurebot_sim.perception.render import CameraRenderer
from lurebot_sim.perception.scene import load_scene_model
m = load_scene_model(); d = mujoco.MjData(m); mujoco.mj_forward(m, d)
r = CameraRenderer(m, "top"); r.render(d)
ts = []
for _ in range(40):
    t = time.perf_counter(); r.render(d); ts.append(time.perf_counter() - t)
print(statistics.median(ts))
"""


def _lp_threads(n: int) -> float:
    env = dict(os.environ, LP_NUM_THREADS=str(n))
    out = subprocess.run([sys.executable, "-c", _LP_SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        return float("nan")
    return float(out.stdout.strip().splitlines()[-1])


def run(quick: bool = False) -> list[Row]:
    import mujoco

    from lurebot_sim.perception.calibration import calibrate_twin
    from lurebot_sim.perception.pipeline import Perception
    from lurebot_sim.perception.render import BOTTOM_TRACKING, TOP_TRACKING, CameraRenderer, RenderSettings
    from lurebot_sim.perception.scene import TwinScene, load_scene_model
    from lurebot_sim.perception.tracker import Tracker
    from lurebot_sim.perception.validation import ScriptedMotion

    reps = 10 if quick else 60
    rows: list[Row] = []
    model = load_scene_model()
    scene = TwinScene(model)
    data = mujoco.MjData(model)
    motion = ScriptedMotion(seed=0, lure_magnet_offset=scene.lure_magnet_offset)
    n_frames = 60 if quick else 300
    times = np.arange(n_frames) / 30.0

    def pose(k):
        p = motion.poses(times[k % n_frames])
        scene.set(data, fish=p["fish"], lure=p["lure"], robot=p["robot"],
                  fish_bend=motion.fish_bend(times[k % n_frames], scene.fish_chain))  # the bending fish

    t0 = time.perf_counter()
    top = CameraRenderer(model, "top", TOP_TRACKING)
    pose(0)
    top.render(data)
    rows.append(Row("top render: first frame (context + upload)", (time.perf_counter() - t0) * 1e3, "ms"))

    k = [0]

    def render_top():
        k[0] += 1
        pose(k[0])
        return top.render(data)

    t = median_time(render_top, repeats=reps)
    rows.append(Row("top render 512x512 (tracking: no MSAA, culled)", t * 1e3, "ms/frame", f"{1 / t:.0f} frames/s"))
    full = CameraRenderer(model, "top", share=top)
    t_full = median_time(lambda: full.render(data), repeats=reps)
    full.close()
    rows.append(Row("top render, nothing culled (walls, robot drawn)", t_full * 1e3, "ms/frame",
                    f"{t_full / t:.1f}x the tracking setting"))
    t = t_full

    # Each setting is timed on its own: alternating GL contexts would add a context switch to both.
    base = t
    for label, settings, note in (("top render, MuJoCo's default 4x MSAA", RenderSettings(offsamples=4), ""),
                                  ("top render, 4x MSAA + shadows", RenderSettings(offsamples=4, shadows=True),
                                   " (the twin's lights cast no shadow)")):
        r = CameraRenderer(model, "top", settings)
        tr_ = median_time(lambda: r.render(data), repeats=reps // 2)
        r.close()
        rows.append(Row(label, tr_ * 1e3, "ms/frame", f"{tr_ / base:.1f}x the same without MSAA{note}"))
    two = CameraRenderer(model, "bottom", BOTTOM_TRACKING)
    top.render(data)
    two.render(data)
    t_switch = median_time(lambda: (top.render(data), two.render(data)), repeats=reps // 2)
    two.close()
    rows.append(Row("top + bottom in two GL contexts (switching)", t_switch * 1e3, "ms/frame pair",
                    "why the cameras share one context"))

    # What a first try with dm_control's own render path costs (its context, MSAA from the model).
    try:
        from lurebot_sim.task import load

        env = load(seed=0)
        env.reset()
        env.physics.render(512, 512, camera_id="top")
        t = median_time(lambda: env.physics.render(512, 512, camera_id="top"), repeats=reps // 2)
        rows.append(Row("dm_control physics.render(512, 512, 'top')", t * 1e3, "ms/frame", "RGB, model's MSAA"))
    except Exception as exc:  # the twin's loader is another room's; report rather than fail
        rows.append(Row("dm_control physics.render(512, 512, 'top')", float("nan"), "ms/frame", f"failed: {exc}"))

    bottom = CameraRenderer(model, "bottom", BOTTOM_TRACKING, share=top)
    t = median_time(lambda: bottom.render(data), repeats=reps)
    rows.append(Row("bottom render 640x480 colour", t * 1e3, "ms/frame", f"{1 / t:.0f} frames/s"))

    # The tracker alone, on pre-rendered frames of the scripted episode.
    frames = []
    for i in range(n_frames):
        pose(i)
        frames.append(top.render(data))
    tr = Tracker()

    def track_all():
        for f in frames:
            tr.update(f)

    track_all()  # learning phase (MOG2) behind us: what is timed is the frozen tracker
    c0 = time.process_time()
    t = median_time(track_all, repeats=3 if quick else 5) / n_frames
    cpu = (time.process_time() - c0) / ((4 if quick else 6) * n_frames)  # warm-up + repeats
    rows.append(Row("tracker alone 512x512 (frozen background)", t * 1e3, "ms/frame",
                    f"{1 / t:.0f} frames/s (target >= 500)"))
    rows.append(Row("tracker alone 512x512: CPU time of the process (all its threads)", cpu * 1e3,
                    "ms/frame", f"{1 / cpu:.0f} frames/s"))
    tr2 = Tracker()
    t_learn = median_time(lambda: [tr2.update(f) for f in frames[:30]], repeats=1, warmup=0) / 30
    rows.append(Row("tracker while MOG2 learns (first 100 frames)", t_learn * 1e3, "ms/frame"))

    cal = calibrate_twin(model, n_views=10, grid=5)

    def render_and_track(top_renderer) -> tuple[float, float]:
        """Wall and process CPU seconds per frame of render top + bottom + track, after 110 warm-up frames."""
        per = Perception(cal, lure_z=scene.lure_z, fish_z=scene.fish_z, lure_magnet_offset=scene.lure_magnet_offset)
        for i in range(110):
            pose(i)
            per.process(top_renderer.render(data), bottom.render(data), i / 30)

        def full():
            k[0] += 1
            pose(k[0])
            per.process(top_renderer.render(data), bottom.render(data), k[0] / 30)

        c0 = time.process_time()
        wall = median_time(full, repeats=reps)
        return wall, (time.process_time() - c0) / (reps + 1)  # warm-up + repeats, one frame each

    t, cpu = render_and_track(top)
    rows.append(Row("render top+bottom + track (Perception), bending fish", t * 1e3, "ms/frame",
                    f"{1 / t:.0f} frames/s (target >= 60)"))
    rows.append(Row("render top+bottom + track: CPU time of the process (all its threads)", cpu * 1e3,
                    "ms/frame", f"{1 / cpu:.0f} frames/s (the wall figure on a loaded machine is above it)"))
    # The same with the fasttrack_14 realism profile on the top camera (look, blur, correlated
    # noise, shape jitter: lurebot_sim.perception.realism), right after the row above.
    from lurebot_sim.perception.realism import look_settings

    top_real = CameraRenderer(model, "top", look_settings("fasttrack_14"), share=top)
    t_real, cpu_real = render_and_track(top_real)
    top_real.close()
    rows.append(Row("render top+bottom + track, fasttrack_14 realism profile", t_real * 1e3, "ms/frame",
                    f"{1 / t_real:.0f} frames/s (target >= 60); {t_real / t:.2f}x the row above"))
    rows.append(Row("render top+bottom + track, realism profile: CPU time of the process", cpu_real * 1e3,
                    "ms/frame", f"{1 / cpu_real:.0f} frames/s; {cpu_real / cpu:.2f}x the row above"))
    top.close()
    bottom.close()

    from lurebot_sim.perception.camera_model import CameraModel

    cam = CameraModel.realistic()
    subs = [frames[0]] * cam.blur_subframes
    kmat = np.array([[811.3, 0, 255.5], [0, 811.3, 255.5], [0, 0, 1.0]])
    cam.apply(subs, 0.0, kmat)
    t = median_time(lambda: cam.apply(subs, 0.0, kmat), repeats=reps // 2)
    rows.append(Row("camera model, realistic (4 sub-frames, excl. their renders)", t * 1e3, "ms/frame"))

    rows.extend(tracked_step_rows(quick))
    rows.extend(real_footage_rows(quick))

    if not quick:
        cur = os.environ.get("LP_NUM_THREADS", "unset")
        for n in (1, 2):
            rows.append(Row(f"top render, LP_NUM_THREADS={n} (fresh process)", _lp_threads(n) * 1e3, "ms/frame",
                            f"this process: LP_NUM_THREADS={cur}"))
    return rows


def tracked_step_rows(quick: bool = False) -> list[Row]:
    """One tracked control step of the twin (``lurebot_sim.load``, scripted wheel commands), where its time goes
    (CPU time of the process per frame, :func:`time.process_time`: all its threads, robust to the machine's load),
    for the cropped render (``TrackedObserver(render="cropped")``: the moving bodies' boxes rasterised, the top
    tracker on those boxes) and the full one (every pixel of both cameras rasterised and tracked: the path before),
    in blocks of 50 frames alternating in one process (each observer has its own GL context: blocks, so that
    contexts rarely switch). The stage rows are means over all counted frames; the render + track and whole-step
    rows are medians over the blocks of each path's CPU time per frame, their ratio the ratio of those medians
    (the spread: the smallest and largest ratio of a block to the other path's block beside it)."""
    from lurebot_sim.perception.bottom import LedTracker
    from lurebot_sim.perception.pipeline import TrackedObserver
    from lurebot_sim.task import load

    block, n_blocks = 50, (4 if quick else 12)
    paths = ("full", "cropped")
    envs, observers, leds = {}, {}, {}
    for path in paths:
        env = load(seed=3, time_limit=float("inf"))
        env.reset()
        envs[path], observers[path], leds[path] = env, TrackedObserver(env, render=path), LedTracker()
    stages = ("physics step (env.step)", "top render", "bottom render", "Perception.process (top tracker, LED "
              "tracker, pixels to world)", "LED tracker alone (the same frame, a second LedTracker)")
    cpu = {p: dict.fromkeys(stages, 0.0) for p in paths}
    total = dict.fromkeys(paths, 0.0)
    frames = dict.fromkeys(paths, 0)
    # each counted block's CPU seconds per frame: render top + bottom + track, and the whole step (physics too)
    block_render = {p: [] for p in paths}
    block_step = {p: [] for p in paths}

    def timed(path, stage, fn, *args, **kw):
        c0 = time.process_time()
        out = fn(*args, **kw)
        cpu[path][stage] += time.process_time() - c0
        return out

    for b in range(n_blocks + 1):  # block 0 of each: warm-up, not counted
        for path in (paths if b % 2 == 0 else paths[::-1]):
            env, obs = envs[path], observers[path]
            render0 = sum(cpu[path][st] for st in stages[1:4])
            step0 = total[path]
            for k in range(b * block, (b + 1) * block):
                action = np.array([[0.06 + 0.05 * np.sin(k / 17), 0.06 + 0.05 * np.cos(k / 29)]])
                c0 = time.process_time()
                timed(path, stages[0], env.step, action)
                ph = env.physics
                top = timed(path, stages[1], obs.top.render, ph, obs._previous, obs._period, region=obs._region)
                bottom = timed(path, stages[2], obs.bottom.render, ph, region=obs._region)
                obs._previous = obs.top.snapshot(ph)
                timed(path, stages[3], obs.perception.process, top, bottom, float(ph.data.time), obs.top_regions())
                if b:
                    total[path] += time.process_time() - c0
                    frames[path] += 1
                timed(path, stages[4], leds[path].measure, bottom)  # outside the step's total
                if not b:
                    for st in stages:
                        cpu[path][st] = 0.0
            if b:
                block_render[path].append((sum(cpu[path][st] for st in stages[1:4]) - render0) / block)
                block_step[path].append((total[path] - step0) / block)
    regions = observers["cropped"].perception.tracker.region_counts  # warm-up included
    for obs in observers.values():
        obs.close()
    rows = []
    per = {p: {st: 1e3 * v / frames[p] for st, v in cpu[p].items()} for p in paths}
    for st in stages:
        rows.append(Row(f"tracked step profile: {st}, CPU", per["cropped"][st], "ms/frame",
                        f"full render: {per['full'][st]:.2f} ms"))
    med = {p: (1e3 * float(np.median(block_render[p])), 1e3 * float(np.median(block_step[p]))) for p in paths}
    pair = np.array(block_render["full"]) / np.array(block_render["cropped"])
    rows.append(Row("render top+bottom + track, full render (the path before), CPU", med["full"][0], "ms/frame",
                    f"median of {n_blocks} blocks of {block} frames; {1e3 / med['full'][0]:.0f} frames/s"))
    rows.append(Row("render top+bottom + track, cropped render, CPU", med["cropped"][0], "ms/frame",
                    f"{med['full'][0] / med['cropped'][0]:.2f}x faster than the full render (block by block "
                    f"{pair.min():.2f}-{pair.max():.2f}x); {1e3 / med['cropped'][0]:.0f} frames/s; median of "
                    f"{n_blocks} blocks of {block} frames alternating with the full render's; the top tracker on the boxes "
                    f"in {regions['region_frames']} frames, on the whole frame in {regions['region_fallback_frames']}"))
    rows.append(Row("tracked control step (physics + render + track), cropped, CPU", med["cropped"][1], "ms/frame",
                    f"full: {med['full'][1]:.2f} ms; {med['full'][1] / med['cropped'][1]:.2f}x (the physics step, "
                    f"MuJoCo's own work, {per['cropped'][stages[0]]:.2f} ms of it)"))
    return rows


def real_footage_rows(quick: bool = False) -> list[Row]:
    """The tracker on real recordings (``../shared/data``), self-configured from the video:
    the configuration once, then the tracking of frames held in memory (decoding excluded)."""
    from pathlib import Path

    import cv2

    from lurebot_sim.perception.autoconfig import autoconfigure, sample_frames
    from lurebot_sim.perception.tracker import Tracker

    data = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
    rows: list[Row] = []
    for name, video, n, target in (("zebrafish_8", "video.avi", 8, 100), ("fasttrack_14", "frames.mkv", 14, None)):
        path = data / name / video
        label = f"tracker, real footage {name}"
        if not path.exists():
            rows.append(Row(label, float("nan"), "ms/frame", f"skipped: {path} absent"))
            continue
        cap = cv2.VideoCapture(str(path))
        frames = []
        keep = 40 if quick else 150
        while True:
            ok, f = cap.read()
            if not ok:
                break
            if len(frames) < keep:
                frames.append(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
            else:
                break
        cap.release()
        h, w = frames[0].shape
        t0 = time.perf_counter()
        cap = cv2.VideoCapture(str(path))

        def read_all():
            while True:
                ok, f = cap.read()
                if not ok:
                    return
                yield f

        sampled, first = sample_frames(read_all(), int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or None)
        cap.release()
        ac = autoconfigure(sampled, n, first)
        t_cfg = time.perf_counter() - t0
        rows.append(Row(f"self-configuration {name} ({w}x{h}, reading the whole video)", t_cfg, "s", "once"))

        def track_all():
            tr = Tracker(ac.config, (h, w), mask=ac.mask)
            tr.set_background(ac.background)
            for f in frames:
                tr.update(f)

        c0 = time.process_time()
        t = median_time(track_all, repeats=2 if quick else 3) / len(frames)
        cpu = (time.process_time() - c0) / ((3 if quick else 4) * len(frames))  # warm-up + repeats
        note = f"{1 / t:.0f} frames/s" + (f" (target >= {target})" if target else "")
        rows.append(Row(f"{label} {w}x{h}, {n} fish", t * 1e3, "ms/frame", note))
        rows.append(Row(f"{label}: CPU time of the process (all its threads)", cpu * 1e3, "ms/frame",
                        f"{1 / cpu:.0f} frames/s"))
        rows.extend(_identity_rows(path, name, ac, n, target, quick))
    return rows


def _identity_rows(path, name, ac, n, target, quick) -> list[Row]:
    """The tracker with identities by appearance (crops every frame, the animals hidden under another found,
    then the crossings re-decided: what ``lurebot-sim track`` does), against the tracker alone on the same
    frames of the whole video, alternating, in one process."""
    import cv2

    from lurebot_sim.perception.identities import CropCollector, assign, hidden_carriers, place_hidden
    from lurebot_sim.perception.tracker import Tracker

    cap = cv2.VideoCapture(str(path))
    frames = []
    while len(frames) < (150 if quick else 10 ** 6):
        ok, f = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    cap.release()
    h, w = frames[0].shape

    def plain():
        tr = Tracker(ac.config, (h, w), mask=ac.mask)
        tr.set_background(ac.background)
        for f in frames:
            tr.update(f)

    def with_identities():
        tr = Tracker(ac.config, (h, w), mask=ac.mask)
        tr.set_background(ac.background)
        body = ac.config.body_length_px
        col = CropCollector(n, body)
        conf, meas, px = [], [], []
        for k, f in enumerate(frames):
            res = tr.update(f)
            col.add(k, tr.last_gray, tr.background, res)
            conf.append(res.identity_confidence)
            meas.append(res.measured)
            px.append(np.where(np.asarray(res.measured)[:, None], res.positions, np.nan))
        # as `lurebot-sim track` does: the animals hidden under another found and placed, then the identities
        px = np.array(px, float)
        carrier = hidden_carriers(px, body)
        place_hidden(carrier, px)
        assign(col, np.array(conf), np.array(meas) | (carrier >= 0), positions=px, carriers=carrier)

    walls = {"plain": [], "ids": []}
    cpus = {"plain": [], "ids": []}
    for _ in range(1 if quick else 3):
        for key, fn in (("plain", plain), ("ids", with_identities)):
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            walls[key].append((time.perf_counter() - t0) / len(frames))
            cpus[key].append((time.process_time() - c0) / len(frames))
    t_id, t_pl = float(np.median(walls["ids"])), float(np.median(walls["plain"]))
    c_id = float(np.median(cpus["ids"]))
    note = f"{1 / t_id:.0f} frames/s" + (f" (target >= {target})" if target else "") + \
        f"; {t_id / t_pl:.2f}x the tracker alone on the same {len(frames)} frames ({1 / t_pl:.0f} frames/s)"
    return [Row(f"tracker + identities by appearance, {name} {w}x{h}, {n} fish, whole video", t_id * 1e3,
                "ms/frame", note),
            Row(f"tracker + identities by appearance, {name}: CPU time of the process", c_id * 1e3, "ms/frame",
                f"{1 / c_id:.0f} frames/s")]
