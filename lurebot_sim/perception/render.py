"""Offscreen renders of the twin's cameras (``top``, ``bottom``), headless on CPU.

A :class:`CameraRenderer` renders from its own scratch ``MjData`` (a copy of
the simulation's positions), so rendering never touches the simulation's
state, and sub-frames for motion blur can be rendered at poses interpolated
between two physics states. It renders from a copy of the model whose
visual quality is set for tracking speed: no multisampling, no shadows, no
reflections, no skybox (each of those multiplies the cost of a software
render; see docs/perception.md for the measured figures).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from lurebot_sim.angles import wrap_angle
from lurebot_sim.perception.camera_model import CameraModel


#: The bodies under the tank's opaque floor: invisible from the top camera (each agent's, by base name:
#: ``lurebot`` stands for ``lurebot0``, ``lurebot1``...; :func:`agent_bodies`).
UNDER_FLOOR = ("lurebot", "left_wheel", "right_wheel", "robot_plate")
#: The bodies above the floor: invisible from the bottom camera (the fish's tail segments are bodies of
#: their own; the floor hides them: a full bottom render is the same without them, tests/perception/test_cropped.py).
ABOVE_FLOOR = ("lure", "fish", "fish_tail_a", "fish_tail_b", "fish_fin")
#: The fish's last two tail segments (``Look.tail_rgb_scale``).
TAIL_END = ("fish_tail_b", "fish_fin")


def agent_bodies(model: mujoco.MjModel, names) -> set[int]:
    """The ids of the bodies called ``name`` or ``name`` followed by an agent's index, for each of ``names``;
    a name that matches no body raises ValueError naming it."""
    out = set()
    for name in names:
        found = {b for b in range(model.nbody)
                 if (n := mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "") == name
                 or (n.startswith(name) and n[len(name):].isdigit())}
        if not found:
            raise ValueError(f"hidden_bodies: no body {name!r} in the model")
        out |= found
    return out


@dataclass(frozen=True)
class Look:
    """How real footage looks beyond MuJoCo's shading: a floor texture, vignetting, flicker and noise.

    The floor texture is a fixed procedural pattern (white Gaussian noise smoothed to the
    correlation length ``texture_length_px``: the lag where its autocorrelation falls to 1/e,
    then scaled to the relative SD ``texture_rel_sd``) that multiplies the pinhole image, as a
    floor's albedo would. Vignetting ``g (1 − v ρ²)`` (ρ: distance to the image centre over the
    half-diagonal; v < 0 brightens the corners), the frame's global level (relative SD
    ``flicker_rel_sd``, drawn per frame; a share ``flicker_line_fraction`` of its variance a sine of
    ``flicker_cycles_per_frame``, the lights' flicker as the frame rate aliases it) and per-pixel noise (SD
    ``noise_sd`` DN, drawn per frame) are the camera's: :meth:`CameraRenderer.finish` applies them to the final frame.
    ``source`` says where the numbers were measured (:mod:`lurebot_sim.perception.realism`).

    What makes a tracker's errors look like those on real footage (all off by default; measured
    on the recordings by :func:`lurebot_sim.perception.realism.shape_statistics`):

    - ``blur_px``: the optics' point-spread function, a Gaussian of this SD (px) applied to the
      pinhole image — a soft fish edge, whose boundary pixels the sensor noise flips frame to frame;
    - ``noise_corr_fraction`` of the noise variance is spatially correlated (white noise smoothed
      by a Gaussian of SD ``noise_corr_px``, rescaled: lossy compression and demosaicing make
      real noise blotchy); the rest is white. The autocorrelation at lag ℓ px is then
      ``noise_corr_fraction · exp(−ℓ² / (4 noise_corr_px²))``;
    - ``bend_jitter_rad``: every fish's tail (``fish_tail_a``, ``fish_tail_b``, ``fish_fin``) bends,
      on top of the pose the physics gave, by a random angle: one AR(1) process with
      stationary SD ``bend_jitter_rad + bend_jitter_per_speed × speed`` (speed of the head in
      body lengths per second at ``frame_rate_hz``) and frame-to-frame correlation
      ``bend_jitter_corr``, the yaw of the last segment relative to the head, the others in
      proportion to their mid-points' distance behind the first joint (a C-shaped flexion):
      fins and body flexion of a real fish, resting or swimming. It is
      drawn by :meth:`CameraRenderer.finish` (once per frame) in the renderer's private copy
      of the state: the simulation never sees it.
    """

    texture_rel_sd: float = 0.0
    texture_length_px: float = 0.0
    vignetting: float = 0.0
    flicker_rel_sd: float = 0.0
    noise_sd: float = 0.0
    #: the fish's colour scaled by this (its contrast to the floor; the lure keeps its own)
    fish_rgb_scale: float = 1.0
    #: optical point-spread function: Gaussian SD (px) applied to the pinhole image
    blur_px: float = 0.0
    #: fraction of the noise variance that is spatially correlated, and its Gaussian SD (px)
    noise_corr_fraction: float = 0.0
    noise_corr_px: float = 0.0
    #: per-frame random yaw of each tail segment (rad): SD at rest, added SD per body length per
    #: second of the head's speed, frame-to-frame correlation
    bend_jitter_rad: float = 0.0
    bend_jitter_per_speed: float = 0.0
    bend_jitter_corr: float = 0.0
    #: the colour of the tail's last two segments (``fish_tail2``, ``fish_fin``) scaled by this on top
    #: of ``fish_rgb_scale``: a paler, translucent tail whose contrast lies near the tracker's
    #: threshold, so that noise and flicker move its outline (and the centroid along the body)
    tail_rgb_scale: float = 1.0
    #: per-frame random relative change (SD, white, clipped to [0.2, 2]) of the tail fin's length
    #: and width, its front edge kept at the joint: a caudal fin spreading, folding and flicking
    fin_scale_jitter: float = 0.0
    #: the lights' flicker as the camera samples it: a line at this frequency (cycles per frame, after
    #: aliasing by the frame rate) that holds ``flicker_line_fraction`` of the flicker's variance, the
    #: rest white (mains lighting filmed at a frame rate that does not divide its 100 or 120 Hz)
    flicker_cycles_per_frame: float = 0.0
    flicker_line_fraction: float = 0.0
    #: the camera's frame rate (Hz): turns the head's displacement per frame into a speed
    frame_rate_hz: float = 30.0
    seed: int = 0
    source: str = ""

    def __post_init__(self):
        for name in ("fish_rgb_scale", "tail_rgb_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"Look.{name} must be > 0; got {v!r}")
        if not (np.isfinite(self.frame_rate_hz) and self.frame_rate_hz > 0):
            raise ValueError(f"Look.frame_rate_hz must be > 0; got {self.frame_rate_hz!r}")
        for name in ("noise_corr_fraction", "bend_jitter_corr"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 <= v < 1):
                raise ValueError(f"Look.{name} must be in [0, 1); got {v!r}")
        if not (np.isfinite(self.flicker_line_fraction) and 0 <= self.flicker_line_fraction <= 1):
            raise ValueError(f"Look.flicker_line_fraction must be in [0, 1]; got {self.flicker_line_fraction!r}")
        if self.flicker_line_fraction > 0 and not (np.isfinite(self.flicker_cycles_per_frame)
                                                   and 0 < self.flicker_cycles_per_frame <= 0.5):
            raise ValueError("Look.flicker_cycles_per_frame must be in (0, 0.5] when flicker_line_fraction > 0; "
                             f"got {self.flicker_cycles_per_frame!r}")
        if self.noise_corr_fraction > 0 and not self.noise_corr_px > 0:
            raise ValueError(f"Look.noise_corr_px must be > 0 when noise_corr_fraction > 0; got {self.noise_corr_px!r}")
        for name in ("texture_rel_sd", "texture_length_px", "flicker_rel_sd", "noise_sd", "blur_px",
                     "noise_corr_px", "bend_jitter_rad", "bend_jitter_per_speed", "fin_scale_jitter"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"Look.{name} must be a finite number >= 0; got {v!r}")
        if not (np.isfinite(self.vignetting) and -1 < self.vignetting < 1):
            raise ValueError(f"Look.vignetting must be in (-1, 1); got {self.vignetting!r}")

    def texture(self, height: int, width: int) -> np.ndarray:
        """The floor's relative albedo, 1 + pattern, as float32 (H, W); the same for the same seed."""
        rng = np.random.default_rng(self.seed)
        pad = int(np.ceil(3 * self.texture_length_px)) + 1
        noise = rng.standard_normal((height + 2 * pad, width + 2 * pad)).astype(np.float32)
        # Gaussian smoothing with σ gives an autocorrelation exp(−ℓ²/4σ²): 1/e at ℓ = 2σ.
        # Below ~1.3 px the pixel grid itself sets the length: the pattern stays white.
        sigma = self.texture_length_px / 2.0
        if sigma > 0.65:
            noise = cv2.GaussianBlur(noise, (0, 0), sigma)
        noise = noise[pad:pad + height, pad:pad + width]
        noise *= self.texture_rel_sd / max(float(noise.std()), 1e-12)
        return 1.0 + noise

    @property
    def moves_fish(self) -> bool:
        """Whether the fish's drawn shape changes from frame to frame (bend or fin jitter)."""
        return bool(self.bend_jitter_rad or self.bend_jitter_per_speed or self.fin_scale_jitter)

    def noise(self, rng: np.random.Generator, shape) -> np.ndarray:
        """One frame of sensor noise (float32, DN): SD ``noise_sd``, a ``noise_corr_fraction`` of its
        variance smoothed by a Gaussian of SD ``noise_corr_px`` (rescaled to keep its variance)."""
        white = rng.standard_normal(shape, dtype=np.float32)
        w = self.noise_corr_fraction
        if not w:
            return np.float32(self.noise_sd) * white
        kernel, gain = _gaussian_kernel(self.noise_corr_px)
        smooth = cv2.sepFilter2D(rng.standard_normal(shape, dtype=np.float32), -1, kernel, kernel,
                                 borderType=cv2.BORDER_REFLECT) / np.float32(gain)
        return np.float32(self.noise_sd) * (np.float32(np.sqrt(1 - w)) * white + np.float32(np.sqrt(w)) * smooth)

    def vignette(self, height: int, width: int) -> np.ndarray:
        v, u = np.mgrid[0:height, 0:width].astype(np.float32)
        r2 = ((u - (width - 1) / 2) ** 2 + (v - (height - 1) / 2) ** 2) / (((width - 1) / 2) ** 2
                                                                            + ((height - 1) / 2) ** 2)
        return 1.0 - np.float32(self.vignetting) * r2


def _gaussian_kernel(sigma: float) -> tuple[np.ndarray, float]:
    """A normalised 1-D Gaussian kernel (±4σ) and the SD of white unit noise filtered by it in 2-D
    (the kernel's squared L2 norm: separable, so Σk² per axis multiplies)."""
    half = max(1, int(np.ceil(4 * sigma)))
    x = np.arange(-half, half + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    k /= k.sum()
    return k.astype(np.float32).reshape(-1, 1), float(np.sum(k ** 2))


@dataclass(frozen=True)
class RenderSettings:
    height: int = 512
    width: int = 512
    #: multisample anti-aliasing samples of the offscreen buffer (MuJoCo's default is 4)
    offsamples: int = 0
    shadows: bool = False
    reflections: bool = False
    skybox: bool = False
    grayscale: bool = True
    #: scales every light of the scene (and the headlight) before rendering: the camera's exposure.
    #: The twin's lights saturate its light floor at 1.0; 0.6 puts the floor near 200/255, leaving
    #: headroom for brighter frames (MuJoCo's shading is linear in the light intensities until it clips).
    light_scale: float = 0.6
    #: geoms not drawn, by body name (with the body's sites) or by geom-name prefix: culling what the camera cannot see
    #: (the robot under the opaque floor, for the top camera) or does not need (the wall panels
    #: lie outside the tracker's 200 px mask). Costs measured in docs/perception.md.
    hidden_bodies: tuple[str, ...] = ()
    hidden_geom_prefixes: tuple[str, ...] = ()
    #: floor texture, vignetting, flicker and noise measured on real footage (None: MuJoCo's image)
    look: Look | None = None


class _SharedGL:
    """One offscreen GL context and MuJoCo render context, shared by several cameras.

    Switching between two EGL contexts costs more than a render under Mesa
    (measured: top + bottom alternating in two contexts 36 ms, each alone 9.5 +
    4.6 ms), so the cameras of one model render in one context.
    """

    current = None  # the context made current last, process-wide

    def __init__(self, model: mujoco.MjModel):
        self.width = int(model.vis.global_.offwidth)
        self.height = int(model.vis.global_.offheight)
        self.offsamples = int(model.vis.quality.offsamples)
        self.gl = mujoco.GLContext(self.width, self.height)
        self.make_current()
        self.mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self.mjr)
        self.users = 0

    def make_current(self):
        if _SharedGL.current is not self:
            self.gl.make_current()
            _SharedGL.current = self

    def release(self):
        self.users -= 1
        if self.users <= 0 and self.mjr is not None:
            self.make_current()
            self.mjr.free()
            self.gl.free()
            self.mjr = None
            if _SharedGL.current is self:
                _SharedGL.current = None


#: The top camera as the tracker uses it: what it cannot see (the robot under the floor) or does
#: not look at (the wall, outside the 200 px mask) is not drawn; pixels inside the mask are
#: identical to a full render (checked in tests/perception/test_perception.py).
TOP_TRACKING = RenderSettings(hidden_bodies=UNDER_FLOOR, hidden_geom_prefixes=("wall_",))
#: The bottom camera (640×480, colour, unscaled lights) without what is above the opaque floor.
BOTTOM_TRACKING = RenderSettings(height=480, width=640, grayscale=False, light_scale=1.0, hidden_bodies=ABOVE_FLOOR)


def _merge_boxes(boxes: list[tuple[int, int, int, int]], slack_px: int = 32) -> list[tuple[int, int, int, int]]:
    """Boxes merged while two of them, grown by ``slack_px``, overlap (one render instead of two: each
    render has a fixed cost of about a 32-px square's pixels)."""
    boxes = list(boxes)
    # Any order of merges ends in the same boxes (a box only grows, and a grown box overlaps whatever it
    # overlapped before): each pass grows every box in turn by the later ones it overlaps, until a pass merges
    # none. A merged box keeps the earlier one's place.
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        i = 0
        while i < len(boxes):
            a = boxes[i]
            j = i + 1
            while j < len(boxes):
                b = boxes[j]
                if (a[0] - slack_px < b[2] and b[0] - slack_px < a[2]
                        and a[1] - slack_px < b[3] and b[1] - slack_px < a[3]):
                    a = boxes[i] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                    del boxes[j]
                    merged = True
                else:
                    j += 1
            i += 1
    return boxes


#: the share of an enclosing geom's size that a site's bounding cube must stay within (:func:`_enclosed_sites`):
#: MuJoCo draws curved shapes as polygons inside them (28 slices and 16 stacks a sphere: within 2 % of its
#: radius), and the depth buffer must still tell the two surfaces apart (0.25 mm at the least here)
ENCLOSURE_SCALE = 0.9


def _enclosed_sites(model: mujoco.MjModel, sites, geoms, scale: float = ENCLOSURE_SCALE) -> np.ndarray:
    """The spherical sites among ``sites`` that a geom among ``geoms`` of their own body encloses: the geom (a
    sphere, an ellipsoid, a cylinder or a box), shrunk about its centre to ``scale`` of its size, holds the
    site's bounding cube. The geoms must be opaque and of a fixed size: then no viewpoint outside the geom
    sees the site, whatever the body's pose, and drawing it only costs its vertices."""
    corners = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
    rot = np.empty(9)
    out = []
    for i in sites:
        if model.site_type[i] != mujoco.mjtGeom.mjGEOM_SPHERE:
            continue
        for g in geoms:
            if model.geom_bodyid[g] != model.site_bodyid[i]:
                continue
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            # the cube's corners in the geom's frame (the body frame's offset turned by the geom's rotation)
            p = np.abs((model.site_pos[i] - model.geom_pos[g]) @ rot.reshape(3, 3) + model.site_size[i, 0] * corners)
            size, kind = scale * model.geom_size[g], model.geom_type[g]
            if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
                inside = np.all(np.sum(p * p, axis=1) <= size[0] ** 2)
            elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
                inside = np.all(np.sum((p / size) ** 2, axis=1) <= 1.0)
            elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
                inside = np.all((p[:, 0] ** 2 + p[:, 1] ** 2 <= size[0] ** 2) & (p[:, 2] <= size[1]))
            elif kind == mujoco.mjtGeom.mjGEOM_BOX:
                inside = np.all(p <= size)
            else:
                continue
            if inside:
                out.append(int(i))
                break
    return np.array(out, int)


def _model_of(physics_or_model):
    m = getattr(physics_or_model, "model", physics_or_model)
    return getattr(m, "ptr", m)


def _data_of(physics_or_data):
    d = getattr(physics_or_data, "data", physics_or_data)
    return getattr(d, "ptr", d)


class _FishJitter:
    """One fish's shape-jitter state (:class:`Look`): its chain, the current bend, its fin's geoms."""

    def __init__(self, model: mujoco.MjModel, index: int, hidden_group: int):
        from lurebot_sim.physics.fish_body import FishBody

        self.fish = fish = FishBody(model, index)
        self.bend = 0.0
        self.head = self.head_before = None
        if not fish.n_tail:
            return
        # one bend mode: each segment turns in proportion to its mid-point's distance behind the first
        # joint (a C-shaped flexion), the last one by the jitter itself
        mid = 0.5 * (fish.xi[1:] + fish.xi[:-1])
        self.bend_shape = mid / mid[-1]
        fin_body = fish.mocap_bodies[-1]
        self.fin_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == fin_body
                          and model.geom_group[g] != hidden_group]
        self.fin_size = model.geom_size[self.fin_geoms].copy()
        self.fin_front = model.geom_pos[self.fin_geoms, 0] + self.fin_size[:, 0]


class CameraRenderer:
    """Renders one named camera of a MuJoCo model to uint8 images (grayscale by default).

    ``source`` is a dm_control ``Physics`` or a ``mujoco.MjModel``. ``share``: another
    renderer of the same model whose GL context this one uses (much cheaper than two).
    """

    def __init__(self, source, camera: str, settings: RenderSettings | None = None,
                 camera_model: CameraModel | None = None, share: "CameraRenderer | None" = None):
        self.settings = s = settings or RenderSettings()
        model = _model_of(source)
        self.camera = camera
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.camera_id < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise ValueError(f"no camera {camera!r} in the model; cameras are {names}")
        # A private model copy: its visual settings are ours to change, the physics model stays untouched.
        self.model = copy.deepcopy(model)
        self.model.vis.quality.offsamples = s.offsamples
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, s.width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, s.height)
        if s.light_scale <= 0:
            raise ValueError(f"light_scale must be > 0; got {s.light_scale}")
        for arr in (self.model.light_ambient, self.model.light_diffuse, self.model.light_specular):
            arr *= s.light_scale
        hl = self.model.vis.headlight
        hl.ambient, hl.diffuse, hl.specular = (np.asarray(hl.ambient) * s.light_scale,
                                               np.asarray(hl.diffuse) * s.light_scale,
                                               np.asarray(hl.specular) * s.light_scale)
        self._hide(s)
        if s.look is not None and s.look.fish_rgb_scale != 1.0:
            self._recolour_fish(s.look.fish_rgb_scale)
        if s.look is not None and s.look.tail_rgb_scale != 1.0:
            self._recolour_fish(s.look.tail_rgb_scale, bodies=TAIL_END)
        self.data = mujoco.MjData(self.model)
        if share is not None:
            gl = share._gl
            if gl.mjr is None:
                raise ValueError("cannot share the GL context of a closed renderer")
            if s.width > gl.width or s.height > gl.height or s.offsamples != gl.offsamples:
                raise ValueError(f"a shared context has a {gl.width}x{gl.height} buffer with {gl.offsamples} samples; "
                                 f"this camera needs {s.width}x{s.height} with {s.offsamples}")
            if share.model.nmesh != self.model.nmesh or share.model.ntex != self.model.ntex:
                raise ValueError("only renderers of the same model can share a GL context")
        else:
            # room for the other camera of the twin (640×480) when it shares this context
            self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, 640)
            self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, 512)
            gl = _SharedGL(self.model)
        gl.users += 1
        self._gl = gl
        self._scene = mujoco.MjvScene(self.model, maxgeom=2000)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[self._HIDDEN_GROUP] = 0
        self._option.sitegroup[self._HIDDEN_GROUP] = 0
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self.camera_id
        self._rect = mujoco.MjrRect(0, 0, s.width, s.height)
        self._rgb = np.empty((s.height, s.width, 3), np.uint8)
        self._static = None  # the scene without its moving bodies (region renders paste onto it)
        self._boxes: list[tuple[int, int, int, int]] = []  # the boxes the last region render rasterised
        #: the boxes outside which the last :meth:`render` equals :meth:`still_frame` (None: no such promise)
        self.last_regions: list[tuple[int, int, int, int]] | None = None
        self._crop_rgb: dict[tuple[int, int], np.ndarray] = {}
        self._moving = None  # the drawn geoms of bodies that move, found on the first region render
        self._moving_sites = np.zeros(0, int)
        self._drawn = np.zeros(0, int)  # every geom the camera draws
        self._drawn_sites = np.zeros(0, int)  # every site the camera draws
        self._static_boxes = None  # the drawn geoms' and sites' boxes (the moving ones' are recomputed every frame)
        self._moving_rows = None  # where the moving geoms and sites sit among the drawn ones
        self._moving_elem_boxes = []  # the moving geoms' boxes, then the moving sites'
        self._moving_radius = None  # their bounding radii
        self._closed = False
        self.camera_model = camera_model or CameraModel()
        look = s.look
        self._texture = look.texture(s.height, s.width) if look and look.texture_rel_sd else None
        self._vignette = look.vignette(s.height, s.width) if look and look.vignetting else None
        self._look_rng = np.random.default_rng(0 if look is None else look.seed + 1)
        # the flicker's line: its own stream, so that the white flicker and the noise stay as they were
        self._flicker_phase = float(np.random.default_rng(0 if look is None else look.seed + 3).uniform(0, 2 * np.pi))
        self._flicker_frame = 0
        # The fish's shape jitter: its own stream, so that switching it on leaves the noise as it was.
        self._bend_rng = np.random.default_rng(0 if look is None else look.seed + 2)
        self._fish = None
        if look is not None and look.moves_fish:
            from lurebot_sim.physics.scene import model_counts

            shapes = [_FishJitter(self.model, j, self._HIDDEN_GROUP) for j in range(model_counts(self.model)[1])]
            self._fish = [f for f in shapes if f.fish.n_tail] or None
        self._hide_enclosed()
        self._q0 = None
        self._dq = np.zeros(self.model.nv)

    _HIDDEN_GROUP = 5  # a geom group the scene option does not draw

    def _hide(self, s: RenderSettings) -> None:
        m = self.model
        bodies = agent_bodies(m, s.hidden_bodies)
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if m.geom_bodyid[g] in bodies or any(name.startswith(p) for p in s.hidden_geom_prefixes):
                m.geom_group[g] = self._HIDDEN_GROUP
        # the sites of a hidden body too: the floor that hides the body hides them (a site costs its vertices
        # in every render, and a moving one a box of its own in region renders)
        for i in range(m.nsite):
            if m.site_bodyid[i] in bodies:
                m.site_group[i] = self._HIDDEN_GROUP

    def _hide_enclosed(self) -> None:
        """Hide the drawn sites that an opaque drawn geom of their own body encloses (:func:`_enclosed_sites`;
        the geoms that the look's fin jitter resizes excepted): the images stay the same (test_cropped.py), and
        each such site saved its vertices in every render (:attr:`enclosed_sites`)."""
        m, opt = self.model, self._option
        resized = {g for f in (self._fish or ()) for g in f.fin_geoms}
        drawn_sites = self._drawn_site_ids()
        opaque = [g for g in range(m.ngeom) if opt.geomgroup[min(int(m.geom_group[g]), 5)] and m.geom_rgba[g, 3] >= 1
                  and (m.geom_matid[g] < 0 or m.mat_rgba[m.geom_matid[g], 3] >= 1) and g not in resized]
        #: the sites hidden because a geom of their body encloses them
        self.enclosed_sites = _enclosed_sites(m, drawn_sites, opaque)
        m.site_group[self.enclosed_sites] = self._HIDDEN_GROUP

    def _recolour_fish(self, scale: float, bodies: tuple[str, ...] | None = None) -> None:
        """Scale the colour of every visual geom of the fish's bodies (named ``fish*``, or ``bodies``)."""
        m = self.model
        chosen = agent_bodies(m, bodies) if bodies is not None else None
        for g in range(m.ngeom):
            body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) or ""
            if (int(m.geom_bodyid[g]) in chosen) if chosen is not None else body.startswith("fish"):
                m.geom_rgba[g, :3] = np.clip(m.geom_rgba[g, :3] * scale, 0.0, 1.0)
        # a geom's material colour would override its rgba: the fish has none
        assert all(m.geom_matid[g] < 0 for g in range(m.ngeom)
                   if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) or "").startswith("fish"))

    # ------------------------------------------------------------- geometry
    def intrinsics(self) -> np.ndarray:
        """The pinhole camera matrix MuJoCo renders with (square pixels, principal point at the centre)."""
        s = self.settings
        fovy = np.radians(self.model.cam_fovy[self.camera_id])
        f = (s.height / 2) / np.tan(fovy / 2)
        return np.array([[f, 0, s.width / 2 - 0.5], [0, f, s.height / 2 - 0.5], [0, 0, 1.0]])

    def camera_pose(self, source=None) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of the camera (MuJoCo convention: looks along −z)."""
        if source is not None:
            self.sync(source)
        return self.data.cam_xpos[self.camera_id].copy(), self.data.cam_xmat[self.camera_id].reshape(3, 3).copy()

    # ------------------------------------------------------------ rendering
    def sync(self, source, previous=None, alpha: float = 1.0) -> None:
        """Copy the simulation's positions into the scratch data (optionally interpolated).

        ``previous`` = (qpos, mocap_pos, mocap_quat) of an earlier state: the pose is then
        ``alpha`` of the way from it to the current one (joint quaternions on the manifold
        by mj_integratePos, mocap quaternions normalised-linearly).
        """
        d = _data_of(source)
        if previous is not None and alpha != 1.0:
            q0, mp0, mq0 = previous
            mujoco.mj_differentiatePos(self.model, self._dq, 1.0, q0, d.qpos)
            self.data.qpos[:] = q0
            mujoco.mj_integratePos(self.model, self.data.qpos, self._dq, alpha)
            self.data.mocap_pos[:] = mp0 + alpha * (d.mocap_pos - mp0)
            mq1 = np.where((np.sum(mq0 * d.mocap_quat, axis=1) < 0)[:, None], -d.mocap_quat, d.mocap_quat)
            mq = mq0 + alpha * (mq1 - mq0)
            self.data.mocap_quat[:] = mq / np.linalg.norm(mq, axis=1, keepdims=True)
        else:
            self.data.qpos[:] = d.qpos
            self.data.mocap_pos[:] = d.mocap_pos
            self.data.mocap_quat[:] = d.mocap_quat
        if self._fish is not None:
            self._jitter_fish()
        self.data.time = d.time
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def _jitter_fish(self) -> None:
        """Add the current shape jitter to every fish's tail segment yaws (the scratch data only)."""
        mp, mq = self.data.mocap_pos, self.data.mocap_quat
        for f in self._fish:
            fish = f.fish
            yaws = [2.0 * np.arctan2(mq[m][3], mq[m][0]) for m in fish.mocap]
            head = fish.mocap[0]
            if abs(mp[head][2] - fish.z) > 1.0:  # a fish moved out of view (TwinScene.hide_fish) stays there
                f.head = None
                continue
            f.head = (float(mp[head][0]), float(mp[head][1]))
            rel = np.array([wrap_angle(y - yaws[0]) for y in yaws[1:]]) + f.bend * f.bend_shape
            fish.pose(mp, mq, mp[head][0], mp[head][1], yaws[0], rel)

    def _step_jitter(self) -> None:
        """Draw the next frame's shape jitter of every fish, in turn (AR(1); its SD grows with the head's speed)."""
        look = self.settings.look
        for f in self._fish:
            speed = 0.0
            if f.head is not None and f.head_before is not None:
                step = np.hypot(f.head[0] - f.head_before[0], f.head[1] - f.head_before[1])
                speed = float(step) * look.frame_rate_hz / f.fish.length
                speed = speed if np.isfinite(speed) and speed < 100 else 0.0  # a fish moved out of view
            f.head_before = f.head
            sd = look.bend_jitter_rad + look.bend_jitter_per_speed * speed
            rho = look.bend_jitter_corr
            f.bend = rho * f.bend + np.sqrt(1 - rho * rho) * sd * float(self._bend_rng.standard_normal())
            if look.fin_scale_jitter and f.fin_geoms:
                k = float(np.clip(1.0 + look.fin_scale_jitter * self._bend_rng.standard_normal(), 0.2, 2.0))
                g = f.fin_geoms
                self.model.geom_size[g, :2] = f.fin_size[:, :2] * k
                self.model.geom_pos[g, 0] = f.fin_front - f.fin_size[:, 0] * k

    @staticmethod
    def snapshot(source):
        """The (qpos, mocap_pos, mocap_quat) of a state, for :meth:`sync`'s interpolation."""
        d = _data_of(source)
        return d.qpos.copy(), d.mocap_pos.copy(), d.mocap_quat.copy()

    #: what :meth:`render_pinhole` renders: ``"full"`` the whole frame, ``"moving"`` only the boxes about
    #: the bodies that move, pasted onto a render of the scene without them (the same image)
    REGIONS = ("full", "moving")
    #: pixels added around each moving geom's projected bounding sphere (rasterisation, rounding)
    BOX_MARGIN_PX = 3

    def render_pinhole(self, region: str = "full") -> np.ndarray:
        """The ideal pinhole image of the scratch data's current pose.

        ``region = "moving"`` rasterises only the boxes that hold the projected bounding spheres of the
        geoms of moving bodies (joints or mocap; :meth:`moving_boxes`), each through a frustum cut to the
        box so that its pixels are those a full render gives (tests/perception/test_cropped.py), and pastes
        them onto the scene without its moving bodies, rendered once. Where nothing but those bodies moves
        (a fixed camera and fixed lights, no shadows or reflections: checked) the image is the full
        render's, at a cost that falls with the boxes' area (docs/perception.md, "Benchmarks").
        """
        s = self.settings
        if self._closed:
            raise RuntimeError("render_pinhole() after close()")
        if region not in self.REGIONS:
            raise ValueError(f"region must be one of {self.REGIONS}; got {region!r}")
        if region == "moving":
            img = self._render_moving()
        else:
            img = self._render_box(None)
        if s.look is not None and s.look.blur_px:
            img = cv2.GaussianBlur(img, (0, 0), s.look.blur_px)
        if self._texture is not None:
            tex = self._texture if img.ndim == 2 else self._texture[..., None]
            img = np.clip(np.rint(img * tex), 0, 255).astype(np.uint8)
        return img

    def _render_box(self, box) -> np.ndarray:
        """MuJoCo's image (grayscale or BGR, no look) of the whole frame (``box`` None) or of the pixels
        [x0, x1) × [y0, y1) of ``box`` = (x0, y0, x1, y1)."""
        s = self.settings
        mujoco.mjv_updateScene(self.model, self.data, self._option, None, self._cam,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = s.shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = s.reflections
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = s.skybox
        self._gl.make_current()
        if box is None:
            rect, buf = self._rect, self._rgb
        else:
            x0, y0, x1, y1 = box
            w, h = x1 - x0, y1 - y0
            self._cut_frustum(x0, y0, w, h)
            buf = self._crop_rgb.get((h, w))
            if buf is None:
                buf = self._crop_rgb[(h, w)] = np.empty((h, w, 3), np.uint8)
            rect = mujoco.MjrRect(0, 0, w, h)
        mujoco.mjr_render(rect, self._scene, self._gl.mjr)
        mujoco.mjr_readPixels(buf, None, rect, self._gl.mjr)
        # OpenGL reads rows bottom-up
        return cv2.cvtColor(buf[::-1], cv2.COLOR_RGB2GRAY if s.grayscale else cv2.COLOR_RGB2BGR)

    def _cut_frustum(self, x0: int, y0: int, w: int, h: int) -> None:
        """Narrow the scene's frustum (its near-plane window) to the pixels [x0, x0 + w) × [y0, y0 + h) of
        the full image: an off-centre window of the same projection, drawn into a w × h viewport.

        MuJoCo's renderer spans the frustum's bottom-top over the viewport's height, and a half-width of
        (viewport width / height) × half that span about ``frustum_center`` (square pixels); the cut window
        keeps the near-plane size of a pixel, so the same holds for it."""
        s = self.settings
        for cam in (self._scene.camera[0], self._scene.camera[1]):
            bottom, top, centre = cam.frustum_bottom, cam.frustum_top, cam.frustum_center
            per_px = (top - bottom) / s.height  # near-plane units per pixel, both axes
            left = centre - 0.5 * s.width * per_px
            cam.frustum_center = left + (x0 + 0.5 * w) * per_px
            cam.frustum_top = top - y0 * per_px
            cam.frustum_bottom = top - (y0 + h) * per_px
            cam.frustum_width = 0.5 * w * per_px

    def _find_moving(self) -> np.ndarray:
        """The drawn geoms of bodies that move (a joint or a mocap body on their chain to the world); refuses
        a scene where anything else the camera sees could change: the camera or a light on a moving body,
        shadows or reflections drawn."""
        m, s = self.model, self.settings
        if s.shadows or s.reflections:
            raise ValueError(f"region 'moving' needs shadows and reflections off (they show moving bodies "
                             f"outside their boxes); the {self.camera} camera has shadows={s.shadows}, "
                             f"reflections={s.reflections}")

        def moves(body: int) -> bool:
            while body > 0:
                if m.body_jntnum[body] > 0 or m.body_mocapid[body] >= 0:
                    return True
                body = m.body_parentid[body]
            return False

        if moves(int(m.cam_bodyid[self.camera_id])):
            raise ValueError(f"region 'moving': the {self.camera} camera sits on a moving body")
        for i in range(m.nlight):
            if m.light_active[i] and moves(int(m.light_bodyid[i])):
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_LIGHT, i) or f"light {i}"
                raise ValueError(f"region 'moving': light {name!r} sits on a moving body")
        opt = self._option
        self._drawn_sites = self._drawn_site_ids()
        self._moving_sites = np.array([i for i in self._drawn_sites if moves(int(m.site_bodyid[i]))], int)
        self._drawn = np.array([g for g in range(m.ngeom) if opt.geomgroup[min(int(m.geom_group[g]), 5)]
                                and m.geom_rgba[g, 3] > 0], int)
        return np.array([g for g in self._drawn if moves(int(m.geom_bodyid[g]))], int)

    def _sphere_boxes(self, centres: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """(n, 4) int boxes (x0, y0, x1, y1; x1, y1 exclusive, clipped to the image; x1 <= x0 when outside
        it) of spheres seen by this camera, widened by :attr:`BOX_MARGIN_PX`; the whole image for a sphere
        that reaches the camera's side (or of radius 0: a plane, unbounded)."""
        return np.array(self._sphere_box_list(centres, radius), int).reshape(-1, 4)

    def _sphere_box_list(self, centres: np.ndarray, radius: np.ndarray) -> list[tuple[int, int, int, int]]:
        """:meth:`_sphere_boxes` as a list of tuples. The few spheres of a frame are projected in Python
        floats (the same IEEE operations as NumPy's, without its fixed cost per call on small arrays)."""
        s, m = self.settings, self.model
        width, height = s.width, s.height
        pos, rot = self.data.cam_xpos[self.camera_id], self.data.cam_xmat[self.camera_id].reshape(3, 3)
        local = ((np.asarray(centres, float) - pos) @ rot).tolist()  # camera frame: x right, y up, along −z
        f = (height / 2) / np.tan(np.radians(m.cam_fovy[self.camera_id]) / 2)
        f = float(f)
        cu, cv = width / 2 - 0.5, height / 2 - 0.5
        margin = self.BOX_MARGIN_PX
        whole = (0, 0, width, height)
        out = []
        isfinite, floor, ceil = math.isfinite, math.floor, math.ceil
        for (x, y, z), rad in zip(local, np.asarray(radius, float).tolist()):
            depth = -z
            near = depth - rad
            if not (near > 0 and rad > 0):
                out.append(whole)
                continue
            u = cu + f * x / depth
            v = cv - f * y / depth
            r = f * rad / near + margin
            a, b, c, d = u - r, v - r, u + r, v + r
            if not (isfinite(a) and isfinite(b) and isfinite(c) and isfinite(d)):
                out.append(whole)
                continue
            x0, y0, x1, y1 = floor(a), floor(b), ceil(c) + 1, ceil(d) + 1
            out.append((0 if x0 < 0 else width if x0 > width else x0, 0 if y0 < 0 else height if y0 > height else y0,
                        0 if x1 < 0 else width if x1 > width else x1, 0 if y1 < 0 else height if y1 > height else y1))
        return out

    def _drawn_site_ids(self) -> np.ndarray:
        """The sites this camera draws: their group shown and not transparent."""
        m, opt = self.model, self._option
        return np.array([i for i in range(m.nsite) if opt.sitegroup[min(int(m.site_group[i]), 5)]
                         and m.site_rgba[i, 3] > 0], int)

    def _site_radius(self, sites: np.ndarray) -> np.ndarray:
        """Bounding radii of sites (twice their largest size, as for changing geoms)."""
        return 2.0 * self.model.site_size[sites].max(axis=1, initial=0.0)

    def _geom_radius(self, g: np.ndarray, changing: bool = True) -> np.ndarray:
        """Bounding radii of geoms ``g`` (0: a plane); ``changing``: at least twice the largest size, for
        moving geoms whose size may change (the look's fin jitter) after MuJoCo computed ``geom_rbound``."""
        m = self.model
        if not changing:
            return m.geom_rbound[g].copy()
        return np.where(m.geom_rbound[g] > 0, np.maximum(m.geom_rbound[g], 2.0 * m.geom_size[g].max(axis=1)), 0.0)

    def moving_boxes(self) -> list[tuple[int, int, int, int]]:
        """Boxes (x0, y0, x1, y1; x1, y1 exclusive) that hold every drawn geom and site of a moving body in
        the scratch data's pose as this camera sees it: each one's bounding sphere (at least twice its
        largest size, for shapes that change) projected, widened by :attr:`BOX_MARGIN_PX`, clipped to the
        image, boxes that overlap or nearly touch merged."""
        if self._moving is None:
            self._moving = self._find_moving()
        g, st = self._moving, self._moving_sites
        if g.size + st.size == 0:
            return []
        if self._moving_radius is None or (self.settings.look is not None and self.settings.look.fin_scale_jitter):
            # the sizes change only with the look's fin jitter
            self._moving_radius = np.concatenate([self._geom_radius(g), self._site_radius(st)])
        boxes = self._sphere_box_list(np.concatenate([self.data.geom_xpos[g], self.data.site_xpos[st]]),
                                      self._moving_radius)
        self._moving_elem_boxes = boxes  # the moving geoms' and sites' own boxes, for the culling of each render
        return _merge_boxes([b for b in boxes if b[2] > b[0] and b[3] > b[1]])

    def _render_static(self) -> None:
        """The scene without its moving bodies, rendered once (:meth:`still_frame`)."""
        if self._static is not None:
            return
        if self._moving is None:
            self._moving = self._find_moving()
        m, st = self.model, self._moving_sites
        groups, site_groups = m.geom_group[self._moving].copy(), m.site_group[st].copy()
        m.geom_group[self._moving] = self._HIDDEN_GROUP
        m.site_group[st] = self._HIDDEN_GROUP
        self._option.sitegroup[self._HIDDEN_GROUP] = 0
        try:
            self._static = self._render_box(None)
        finally:
            m.geom_group[self._moving] = groups
            m.site_group[st] = site_groups

    def still_frame(self) -> np.ndarray | None:
        """The frame that every :meth:`render` with ``region="moving"`` equals outside its boxes
        (:attr:`last_regions`): the scene without its moving bodies, where the image is MuJoCo's own (no
        :class:`Look`, an ideal camera model); None otherwise (a look's noise, flicker and blur, a camera's
        noise, distortion and blur change pixels beyond the boxes)."""
        if not self._promises_regions():
            return None
        self._render_static()
        return self._static

    def _promises_regions(self) -> bool:
        return self.settings.look is None and self.camera_model.is_ideal

    def _render_moving(self) -> np.ndarray:
        self._render_static()
        img = self._static.copy()
        self._boxes = boxes = self.moving_boxes()
        if not boxes:
            return img
        # Each box is rasterised with only the geoms and sites whose bounding spheres reach into it: every geom
        # or site costs its vertices in every render, wherever it lands (the 48 wall panels cost about 1.3 ms a
        # render, the twin's 9 sites 0.6 ms).
        m = self.model
        drawn, sites = self._drawn, self._drawn_sites
        if self._static_boxes is None:
            self._static_boxes = self._sphere_boxes(
                np.concatenate([self.data.geom_xpos[drawn], self.data.site_xpos[sites]]),
                np.concatenate([self._geom_radius(drawn, False), self._site_radius(sites)]))
            # both sorted; the moving ones are drawn
            self._moving_rows = np.concatenate([np.searchsorted(drawn, self._moving),
                                                drawn.size + np.searchsorted(sites, self._moving_sites)])
        elem_boxes = self._static_boxes.copy()
        elem_boxes[self._moving_rows] = self._moving_elem_boxes
        groups, site_groups = m.geom_group[drawn].copy(), m.site_group[sites].copy()
        try:
            for x0, y0, x1, y1 in boxes:
                outside = ((elem_boxes[:, 2] <= x0) | (elem_boxes[:, 0] >= x1)
                           | (elem_boxes[:, 3] <= y0) | (elem_boxes[:, 1] >= y1))
                m.geom_group[drawn] = np.where(outside[:drawn.size], self._HIDDEN_GROUP, groups)
                m.site_group[sites] = np.where(outside[drawn.size:], self._HIDDEN_GROUP, site_groups)
                img[y0:y1, x0:x1] = self._render_box((x0, y0, x1, y1))
        finally:
            m.geom_group[drawn] = groups
            m.site_group[sites] = site_groups
        return img

    def finish(self, image: np.ndarray) -> np.ndarray:
        """The camera's part of the :class:`Look` on a finished frame: vignetting, the frame's
        global level (flicker) and per-pixel noise, drawn afresh for every call (every frame); and the
        next frame's fish shape jitter (:class:`Look`)."""
        look = self.settings.look
        if self._fish is not None:
            self._step_jitter()
        if look is None or not (look.vignetting or look.flicker_rel_sd or look.noise_sd):
            return image
        img = image.astype(np.float32)
        if self._vignette is not None:
            img *= self._vignette if img.ndim == 2 else self._vignette[..., None]
        if look.flicker_rel_sd:
            eps = self._look_rng.standard_normal()
            if look.flicker_line_fraction:
                # the line: a sine of the frames finished so far, its phase drawn once
                f, k = look.flicker_line_fraction, self._flicker_frame
                self._flicker_frame += 1
                eps = np.sqrt(1.0 - f) * eps + np.sqrt(2.0 * f) * np.sin(
                    2 * np.pi * look.flicker_cycles_per_frame * k + self._flicker_phase)
            img *= np.float32(1.0 + look.flicker_rel_sd * eps)
        if look.noise_sd:
            img += self._noise_frame(img.shape)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    #: the noise bank holds this many frames' worth of noise (as a field twice the frame's height and width)
    NOISE_BANK_SCALE = 2

    def _noise_frame(self, shape) -> np.ndarray:
        """One frame of the look's sensor noise: a window at a random offset of a noise field drawn
        once, twice the frame's height and width (:meth:`Look.noise`), wrapped around at its edges.
        Drawing a field per frame cost 3 ms (white) to 6.5 ms (correlated) of CPU at 512 × 512;
        a window costs a copy. A pixel's values in two frames are the field's at two random offsets:
        independent (white part) or correlated only when the offsets lie within the correlation
        length (a chance of 10⁻⁴ per pair of frames at 512 px)."""
        look = self.settings.look
        h, w = shape[:2]
        bank = getattr(self, "_noise_bank", None)
        if bank is None or self._noise_bank_for != (h, w):
            self._noise_bank_for = (h, w)
            bank = look.noise(self._look_rng, (self.NOISE_BANK_SCALE * h, self.NOISE_BANK_SCALE * w))
            # tiled once more, so that every window at an offset in [0, 2h) × [0, 2w) is a plain slice
            self._noise_bank = bank = np.concatenate([np.concatenate([bank, bank[:, :w]], axis=1),
                                                      np.concatenate([bank, bank[:, :w]], axis=1)[:h]], axis=0)
        oy = int(self._look_rng.integers(0, self.NOISE_BANK_SCALE * h))
        ox = int(self._look_rng.integers(0, self.NOISE_BANK_SCALE * w))
        win = bank[oy:oy + h, ox:ox + w]
        return win if len(shape) == 2 else win[..., None]

    def render(self, source, previous=None, frame_period: float | None = None, region: str = "full") -> np.ndarray:
        """One camera image of the simulation's current state, through the camera model.

        Motion blur (``camera_model.exposure_s > 0``) needs ``previous`` (the
        :meth:`snapshot` of the state one ``frame_period`` earlier): the sub-frames are
        rendered at poses interpolated between the two. ``region``: what is rasterised
        (:meth:`render_pinhole`; the image is the same).
        """
        cm = self.camera_model
        t = float(_data_of(source).time)
        times = cm.subframe_times(t)
        self.last_regions = None
        if len(times) > 1 and previous is not None and frame_period:
            subs = []
            for ts in times:
                self.sync(source, previous, alpha=1.0 - (t - ts) / frame_period)
                subs.append(self.render_pinhole(region))
        else:
            self.sync(source)
            subs = [self.render_pinhole(region)]
        if cm.is_ideal and len(subs) == 1:
            if region == "moving" and self._promises_regions():
                self.last_regions = list(self._boxes)
            return self.finish(subs[0])
        return self.finish(cm.apply(subs, t, self.intrinsics()))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._gl.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
