"""The coefficients of the burst-and-coast fish model (Calovi et al. 2018), one named field each.

The model is written in the units of the paper: **lengths in cm, times in s,
angles in radians**. Only this room sees those units; every position, velocity
and time that leaves :mod:`lurebot_sim.fish` is in SI (metres, m/s, s).
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, replace
from typing import Any

from lurebot_sim.tables import Bound, Table, TableError, bounds, check_keys, value

#: Where the published values come from.
CALOVI2018_SOURCE = (
    "Calovi et al. 2018, PLoS Comput Biol 14(1):e1005933, burst-and-coast model of "
    "Hemigrammus rhodostomus pairs, as configured in the public epfl-mobots/burst-and-coast "
    "simulator (radius 25 cm)."
)
#: Backward-compatible name of the published source.
SOURCE = CALOVI2018_SOURCE

#: The published values of every field (Calovi et al. 2018 and the public simulator's configuration).
CALOVI2018: dict[str, float | int] = {
    "radius": 25.0, "tau0": 0.8, "tau_min": 0.2, "tau_mean": 0.525, "tau_shape": 2.0,
    "v_min": 1.0, "v_scale": 40.0, "v_shape": 3.0, "v_max": 35.0,
    "p_neighbour_speed": 0.5, "p_own_speed": 0.4, "kick_margin": 0.7,
    "gamma_wall": 0.23, "wall_range": 6.0, "wall_cos2": 0.7,
    "wall_uturn": 0.0, "wall_uturn_follow": 0.0, "wall_uturn_front": 0.0,
    "gamma_att": 0.3, "att_d0": 3.0, "att_scale": 3.0, "att_range": 20.0, "att_cos": 0.33,
    "gamma_ali": 0.3, "ali_range": 20.0, "ali_cos2": 0.3, "ali_psi_cos": 0.6, "ali_psi_cos2": 0.32,
    "gamma_noise": 0.3, "noise_wall_reduction": 0.0, "n_perceived": 1, "neighbour_selection": "nearest",
    "inner_radius": 0.0, "body_margin": 0.0, "p_rest": 0.0, "v_rest": 0.5, "lure_weight": 1.0,
    "max_retries": 1000, "reset_jitter": 0.1, "max_resets": 10,
}

#: Shipped calibrations: preset name -> TOML file beside this module (written by ``lurebot-sim calibrate-fish``).
PRESET_FILES: dict[str, str] = {"rummy_pairs": "rummy_pairs.toml", "zebrafish_groups": "zebrafish_groups.toml"}
#: The preset that the field defaults of :class:`BurstCoastParams` hold.
DEFAULT_PRESET = "rummy_pairs"
#: Every preset name usable as ``BurstCoastParams.preset(name)`` or ``[fish] preset = "..."``.
PRESETS = ("calovi2018", *PRESET_FILES)
#: How a fish picks the ``n_perceived`` neighbours it reacts to (``neighbour_selection``).
SELECTIONS = ("nearest", "influential")
#: ``[fish] preset``: the named set the table's other keys override (absent: the default preset).
PRESET = Bound(str, choices=PRESETS, doc="a named parameter set")


_PROBABILITY = "a probability"


@dataclass(frozen=True)
class BurstCoastParams(Table):
    """Every coefficient of the burst-and-coast model. Units: cm, s, rad.

    The defaults are the preset :data:`DEFAULT_PRESET` (``rummy_pairs``: fitted by
    ``lurebot-sim calibrate-fish`` to recorded rummy-nose tetra pairs; data, command and
    scores in ``presets/rummy_pairs.toml``, whose ``[fish]`` table these values must equal).
    The published values are :meth:`calovi2018`.

    Kicks and glides
    ----------------
    radius : tank radius R, cm (the outer wall).
    inner_radius : radius of the inner wall, cm: 0 for a disc, else a ring corridor between the two
        walls (the 2019 zebrafish corridor: 19 and 29 cm, :data:`lurebot_sim.walls.RING_2019`). Every
        wall term takes the nearest wall (:class:`lurebot_sim.walls.Walls`).
    tau0 : glide decay time, s; during a glide the speed is v e^(-t/tau0).
    tau_min, tau_mean, tau_shape : kick duration tau = tau_min + Gamma(tau_shape,
        (tau_mean - tau_min)/tau_shape), s; so E[tau] = tau_mean.
    v_min, v_scale, v_shape : a fresh peak speed is v_min + v_scale * Gamma(v_shape,
        1/v_shape), cm/s (the gamma factor has mean 1).
    v_max : peak speeds above v_max (cm/s) are redrawn.
    p_neighbour_speed : probability that a kick copies the neighbour's last peak speed.
    p_own_speed : probability that it reuses the fish's own previous peak speed; with
        the remaining probability 1 - p_neighbour_speed - p_own_speed it draws a fresh one.
    kick_margin : a kick is accepted only if its end point plus kick_margin (cm) along
        the new heading stays inside the tank (in a ring: off both walls, and the glide does not
        cut through the inner wall).
    body_margin : how near a wall the fish's centre comes, cm (about half its body's width): the
        fish swims in the walls moved inwards by it (:attr:`swim_walls`, every wall term and test
        of the kick rule), while its episodes keep the tank's walls (:attr:`walls_m`), against
        which its observables are measured, as a tracked fish's centroid is. 0 (the published
        model): the centre reaches the wall.

    Heading change at a kick, delta_phi = wall + attraction + alignment + noise
    ------------------------------------------------------------------------
    gamma_wall, wall_range, wall_cos2 : wall repulsion
        gamma_wall exp(-(r_w/wall_range)^2) sin(theta_w) (1 + wall_cos2 cos 2theta_w);
        wall_range in cm.
    wall_uturn, wall_uturn_follow, wall_uturn_front : U-turns along the wall (not in the published
        model, which has 0, 0, 0). At a kick, with probability
        f_w min(1, wall_uturn w_front + wall_uturn_follow (1 - cos dphi)/2), f_w = exp(-(r_w/wall_range)^2),
        w_front = 1 - wall_uturn_front + wall_uturn_front (1 - cos psi)/2, the heading the kick starts
        from is mirrored in the radius through the fish (theta_w -> -theta_w): a fish swimming along
        the wall turns back along it (spontaneously, wall_uturn; with wall_uturn_front > 0 more
        often when it leads, its neighbour behind it), more readily when its neighbour swims the
        other way (wall_uturn_follow: the follower of a U-turn). Rummy-nose tetras swimming along a
        wall make such U-turns, mostly started by the fish in front and followed by the others
        (Lecheval et al. 2018, Proc R Soc B 285:20180251); in the recorded pairs a fish reverses its
        heading about once per 8 s (docs/fish.md).
    gamma_att, att_d0, att_scale, att_range, att_cos : attraction
        gamma_att ((d - att_d0)/att_scale) / (1 + (d/att_range)^2) sin(psi) (1 - att_cos cos psi);
        att_d0 (the distance where attraction turns into repulsion), att_scale, att_range in cm.
    gamma_ali, ali_range, ali_cos2, ali_psi_cos, ali_psi_cos2 : alignment
        gamma_ali exp(-(d/ali_range)^2) sin(dphi) (1 + ali_cos2 cos 2dphi)
        (1 + ali_psi_cos cos psi - ali_psi_cos2 cos 2psi); ali_range in cm.
    gamma_noise, noise_wall_reduction : noise gamma_noise (1 - noise_wall_reduction f_w) g,
        g ~ N(0, 1), f_w = exp(-(r_w/wall_range)^2). The configuration of docs/facts.md ("Virtual fish") has
        no reduction near the wall (0); the paper's fit of the noise near walls can be set here.
    n_perceived : how many neighbours a fish reacts to (1 in the model for pairs).
    neighbour_selection : which ``n_perceived`` neighbours: ``"nearest"`` (the closest, the pair model's
        rule) or ``"influential"`` (the k = n_perceived neighbours whose attraction + alignment
        contribution to the focal fish's heading change is largest in absolute value, summed; Lei et al.
        2020, PLoS Comput Biol 16:e1007194). The neighbour whose last peak speed the speed memory copies,
        and the one a U-turn at the wall follows, is the first of them: the nearest, or the most
        influential (at the fish's heading at the kick).
    lure_weight : the lure's attraction and alignment as a share of a conspecific's (1, the pair model's: the
        lure is one more fish); a neighbour without bursts of its own is a lure.

    Resampling (bounded, every fallback counted)
    ---------------------------------------------
    max_retries : draws of (v, tau, g) before the heading is reset to the wall tangent.
    reset_jitter : mean of the exponential jitter (rad) added, away from the wall, to the
        wall-tangent heading.
    max_resets : wall-tangent resets before the last resort: a kick straight towards the
        tank centre, shortened if needed so that it ends inside.

    Symbols: r_w the distance to the nearest wall (R - r in a disc), theta_w = phi - (polar angle of
    the direction from the fish towards that wall; the fish's polar angle in a disc), psi = (bearing of the neighbour) - phi, dphi = phi_neighbour - phi, d the
    distance between the two fish; all angles wrapped to (-pi, pi].
    """

    radius: float = value(25.0, 0.0, unit="cm", lo_open=True)
    inner_radius: float = value(0.0, 0.0, unit="cm", reason="0 is a disc; else the inner wall of a ring")
    tau0: float = value(0.8052084503834175, 0.0, unit="s", lo_open=True)
    tau_min: float = value(0.2, 0.0, unit="s")
    tau_mean: float = value(0.4092369637152645, 0.0, unit="s", lo_open=True)
    tau_shape: float = value(1.0576338222006643, 0.0, lo_open=True)
    v_min: float = value(1.0, 0.0, unit="cm/s")
    v_scale: float = value(36.443899339546235, 0.0, unit="cm/s", lo_open=True)
    v_shape: float = value(4.8106478111563264, 0.0, lo_open=True)
    v_max: float = value(41.627782373935986, 0.0, unit="cm/s", lo_open=True)
    p_neighbour_speed: float = value(0.41286581976492415, 0.0, 1.0, "", _PROBABILITY)
    p_own_speed: float = value(0.12332051695621984, 0.0, 1.0, "", _PROBABILITY)
    kick_margin: float = value(0.17480133159128675, 0.0, unit="cm")
    body_margin: float = value(0.0, 0.0, unit="cm", reason="the fish's centre keeps this far from every wall")
    p_rest: float = value(0.0, 0.0, 1.0, "", "a probability per kick: the kick is a rest")
    v_rest: float = value(0.5, 0.0, unit="cm/s", lo_open=True, reason="a resting fish's peak speed")

    gamma_wall: float = value(0.053293914545032066)
    wall_range: float = value(5.212318054001578, 0.0, unit="cm", lo_open=True)
    wall_cos2: float = value(0.7)
    wall_uturn: float = value(0.16951142202225603, 0.0, 1.0, "", _PROBABILITY)
    wall_uturn_follow: float = value(0.8784856266652128, 0.0, 1.0, "", _PROBABILITY)
    wall_uturn_front: float = value(0.2173494128045872, 0.0, 1.0, "", "a weight between the U-turn's two terms")
    gamma_att: float = value(0.21662318316400112)
    att_d0: float = value(6.657165605197717, 0.0, unit="cm")
    att_scale: float = value(3.0, 0.0, unit="cm", lo_open=True)
    att_range: float = value(20.0, 0.0, unit="cm", lo_open=True)
    att_cos: float = value(0.33)
    gamma_ali: float = value(0.39368253973618206)
    ali_range: float = value(20.0, 0.0, unit="cm", lo_open=True)
    ali_cos2: float = value(0.3)
    ali_psi_cos: float = value(0.6)
    ali_psi_cos2: float = value(0.32)
    gamma_noise: float = value(0.14290392378385744, 0.0)
    noise_wall_reduction: float = value(0.0, 0.0, 1.0, "", "a fraction of the noise")
    n_perceived: int = value(1, 1)
    neighbour_selection: str = value("nearest", choices=SELECTIONS, doc="which neighbours a fish reacts to")
    lure_weight: float = value(1.0, 0.0, 2.0, "", "twice a conspecific's pull is more than any fit has asked",
                               doc="the lure's attraction and alignment as a share of a conspecific's (1: the lure "
                                   "is one more fish to the fish; a neighbour without bursts is a lure)")

    max_retries: int = value(1000, 1)
    reset_jitter: float = value(0.1, 0.0, unit="rad", lo_open=True)
    max_resets: int = value(10, 1)

    def __post_init__(self):
        super().__post_init__()
        for name, other, above in (("tau_mean", "tau_min", True), ("v_max", "v_min", True),
                                   ("kick_margin", "radius", False)):
            v, w = getattr(self, name), getattr(self, other)
            if (v <= w) if above else (v >= w):
                raise TableError(name, f"must be {'above' if above else 'below'} {other} = {w!r}; got {v!r}")
        if not self.body_margin + self.kick_margin < self.radius:
            raise TableError("body_margin", f"must leave a tank inside radius = {self.radius!r} with kick_margin = "
                             f"{self.kick_margin!r}; got {self.body_margin!r}")
        if self.inner_radius > 0.0 and not self.inner_radius + 2.0 * (self.kick_margin + self.body_margin) < self.radius:
            raise TableError("inner_radius", f"must leave a corridor wider than twice kick_margin + body_margin = "
                             f"{self.kick_margin + self.body_margin!r} inside radius = {self.radius!r}; "
                             f"got {self.inner_radius!r}")
        if self.p_neighbour_speed + self.p_own_speed > 1.0 + 1e-12:
            raise TableError("p_own_speed", f"p_neighbour_speed + p_own_speed must be <= 1 (probabilities of one "
                             f"kick); got {self.p_neighbour_speed!r} + {self.p_own_speed!r}")

    @property
    def p_fresh_speed(self) -> float:
        """Probability that a kick draws a fresh peak speed."""
        return max(0.0, 1.0 - self.p_neighbour_speed - self.p_own_speed)

    @property
    def radius_m(self) -> float:
        """Tank radius in metres."""
        return self.radius / 100.0

    @property
    def walls(self):
        """The arena's walls in the model's units (cm): :class:`lurebot_sim.walls.Walls` ``(radius, inner_radius)``."""
        from lurebot_sim.walls import Walls

        return Walls(self.radius, self.inner_radius)

    def swimming(self) -> "BurstCoastParams":
        """The model the fish's centre follows: these parameters in :attr:`swim_walls` with no body margin
        (``self`` itself when ``body_margin`` is 0, so that the published model's arithmetic is untouched)."""
        if self.body_margin == 0.0:
            return self
        m = self.body_margin
        return replace(self, radius=self.radius - m,
                       inner_radius=self.inner_radius + m if self.inner_radius > 0.0 else 0.0, body_margin=0.0)

    @property
    def swim_walls(self):
        """The walls the fish's centre swims in (cm): the tank's moved inwards by ``body_margin``."""
        return self.swimming().walls

    @property
    def walls_m(self):
        """The arena's walls in metres."""
        from lurebot_sim.walls import Walls

        return Walls(self.radius / 100.0, self.inner_radius / 100.0)

    @property
    def makes_uturns(self) -> bool:
        """Whether the fish makes U-turns along the wall (``wall_uturn_front`` alone scales nothing)."""
        return self.wall_uturn > 0.0 or self.wall_uturn_follow > 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable record of every coefficient, with its units, the preset it matches and its source."""
        name = self.matching_preset()
        if name is None:
            source = (f"custom values; fields differing from the default preset {DEFAULT_PRESET!r}: "
                      f"{sorted(k for k, v in asdict(self).items() if v != asdict(type(self)())[k])}")
        else:
            source = preset_source(name)
        return {"values": asdict(self), "units": "cm, s, rad", "preset": name, "source": source}

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> "BurstCoastParams":
        """Inverse of :meth:`to_dict` (also accepts the bare ``values`` mapping); unknown keys are errors.

        A :meth:`to_dict` record held every field that existed when it was written: a field
        added to the model since takes its published value (the model the record describes,
        e.g. no U-turns), not the default preset's. A bare mapping overrides the default preset.
        """
        values = check_keys(record.get("values", record), bounds(cls))
        if "values" in record:
            values = _published_where_missing(values)
        return cls(**values)

    # -- presets -----------------------------------------------------------------------

    @classmethod
    def calovi2018(cls, **overrides) -> "BurstCoastParams":
        """The published parameters (Calovi et al. 2018, the public simulator's configuration), with overrides."""
        return cls.preset("calovi2018", **overrides)

    @classmethod
    def preset(cls, name: str, **overrides) -> "BurstCoastParams":
        """A named parameter set (:data:`PRESETS`) with field overrides; unknown names and fields are errors."""
        return cls(**{**preset_values(name), **check_keys(overrides, bounds(cls))})

    @classmethod
    def from_table(cls, table: dict[str, Any]) -> "BurstCoastParams":
        """Parameters from a TOML-style table: an optional ``preset`` name (:data:`PRESET`) plus field overrides.

        Raises :class:`~lurebot_sim.tables.TableError` naming a bad key or value.

        >>> BurstCoastParams.from_table({"preset": "calovi2018", "gamma_ali": 0.2}).gamma_ali
        0.2
        """
        check_keys(table, {**bounds(cls), "preset": PRESET})
        rest = {k: v for k, v in table.items() if k != "preset"}
        return cls.preset(PRESET.check("preset", table["preset"]), **rest) if "preset" in table else cls(**rest)

    @classmethod
    def from_toml(cls, path) -> "BurstCoastParams":
        """The ``[fish]`` table of a TOML file, e.g. one written by ``lurebot-sim calibrate-fish``.

        A file written by ``calibrate-fish`` (it has a ``[calibration]`` table) holds every field
        that existed when it was written; a field added to the model since takes its published
        value (the model that file was fitted with: e.g. no U-turns), not the default preset's.
        Other files are overrides of the default preset, as in an experiment's ``[fish]`` table.
        """
        from pathlib import Path

        from lurebot_sim.tables import read_toml

        path = Path(path)
        doc = read_toml(path)
        if "fish" not in doc or not isinstance(doc["fish"], dict):
            raise ValueError(f"{path}: no [fish] table")
        table = doc["fish"]
        if isinstance(doc.get("calibration"), dict) and "preset" not in table:
            table = _published_where_missing(table)
        try:
            return cls.from_table(table)
        except TableError as exc:
            raise ValueError(f"{path} [fish] {exc}") from None

    def matching_preset(self) -> str | None:
        """The name of the preset these values equal, or None."""
        values = asdict(self)
        return next((name for name in PRESETS if values == preset_values(name)), None)


@functools.lru_cache(maxsize=None)
def _preset_document(name: str) -> dict[str, Any]:
    from pathlib import Path

    from lurebot_sim.tables import read_toml

    return read_toml(Path(__file__).with_name("presets") / PRESET_FILES[name])


def preset_values(name: str) -> dict[str, Any]:
    """Every field's value in preset ``name``."""
    if name == "calovi2018":
        return dict(CALOVI2018)
    if name not in PRESET_FILES:
        raise ValueError(f"unknown fish preset {name!r}; known presets are {list(PRESETS)}")
    return {**CALOVI2018, **_preset_document(name)["fish"]}


def preset_source(name: str) -> str:
    """One line saying where preset ``name`` comes from."""
    if name == "calovi2018":
        return CALOVI2018_SOURCE
    if name not in PRESET_FILES:
        raise ValueError(f"unknown fish preset {name!r}; known presets are {list(PRESETS)}")
    doc = _preset_document(name)
    return str(doc.get("calibration", {}).get("summary", f"calibrated preset {name!r} ({PRESET_FILES[name]})"))


def _published_where_missing(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with every field they lack at its published (Calovi et al. 2018) value: a record or
    calibration file written before a field existed describes the model without it."""
    return {**{k: v for k, v in CALOVI2018.items() if k not in values}, **values}
