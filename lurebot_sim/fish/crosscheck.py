"""The pair cross-check of the fish model: a few summary statistics against docs/facts.md's "Virtual fish" figures.

``lurebot-sim check-fish`` prints them for a long simulated pair. The statistics
follow docs/facts.md, "Analysis" (sampled at the episode's dt, heading from the velocity);
the full observables and distances live in the analysis room.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from lurebot_sim import cliflags, constants
from lurebot_sim.angles import wrap_angle
from lurebot_sim.trajectories.core import Trajectories

#: Our own long re-simulation of the published configuration (docs/facts.md, "Virtual fish"; preset calovi2018), not published data.
REFERENCE = {
    "mean speed (cm/s)": 11.4,
    "mean wall distance (cm)": 5.5,
    "median wall distance (cm)": 3.8,
    "mean pair distance (cm)": 5.9,
    "median pair distance (cm)": 4.7,
    "mean |dphi| (deg)": 29.0,
}


def pair_statistics(ep: Trajectories, radius: float = constants.TANK_RADIUS) -> dict[str, float]:
    """The statistics of :data:`REFERENCE` for a two-agent episode (positions in metres)."""
    if ep.n_agents != 2:
        raise ValueError(f"pair statistics need 2 agents; the episode has {ep.n_agents}")
    p = ep.positions * 100.0
    v = np.diff(p, axis=0) / ep.dt
    h = np.arctan2(v[..., 1], v[..., 0])
    r_w = radius * 100.0 - np.hypot(p[..., 0], p[..., 1])
    d = np.hypot(p[:, 0, 0] - p[:, 1, 0], p[:, 0, 1] - p[:, 1, 1])
    dphi = np.abs(wrap_angle(h[:, 0] - h[:, 1]))
    return {
        "mean speed (cm/s)": float(np.nanmean(np.hypot(v[..., 0], v[..., 1]))),
        "mean wall distance (cm)": float(np.nanmean(r_w)),
        "median wall distance (cm)": float(np.nanmedian(r_w)),
        "mean pair distance (cm)": float(np.nanmean(d)),
        "median pair distance (cm)": float(np.nanmedian(d)),
        "mean |dphi| (deg)": float(np.degrees(np.nanmean(dphi))),
    }


# --------------------------------------------------------------------------- the verb


def configure(ap) -> None:
    from lurebot_sim.fish.params import PRESETS

    ap.add_argument("--hours", type=cliflags.simulated("h"), default=11.0, help="simulated duration (default 11 h)")
    cliflags.add_seed(ap, 0)
    ap.add_argument("--preset", default="calovi2018", choices=PRESETS,
                    help="parameters to simulate (default: the published ones, which the references describe)")
    ap.add_argument("--stepped", type=cliflags.positive, default=None, metavar="DT",
                    help="step two VirtualFish every DT s instead of the batch simulator (each sees the other as it "
                         "was one step before)")
    ap.add_argument("--hide-peak-speed", action="store_true",
                    help="with --stepped: the fish do not see each other's peak speeds (as for a neighbour without bursts)")
    ap.add_argument("--peak-window", type=float, default=None, metavar="S",
                    help="with --stepped: VirtualFish.peak_window in seconds (default 1; 0 = current speed)")


def run(args) -> int:
    from lurebot_sim.fish.agent import simulate_stepped_pair
    from lurebot_sim.fish.params import BurstCoastParams
    from lurebot_sim.fish.simulate import simulate_fish

    if args.stepped is None and (args.hide_peak_speed or args.peak_window is not None):
        print("error: --hide-peak-speed and --peak-window need --stepped", file=sys.stderr)
        return 2
    params = BurstCoastParams.preset(args.preset)
    t = time.perf_counter()
    if args.stepped is None:
        ep = simulate_fish(duration=args.hours * 3600, dt=0.12, seed=args.seed, params=params)
        how = "simulate_fish"
    else:
        ep = simulate_stepped_pair(args.hours, args.stepped, args.seed, show_peak_speed=not args.hide_peak_speed,
                                   peak_window=args.peak_window, params=params)
        how = f"two VirtualFish stepped every {args.stepped:g} s"
        if args.hide_peak_speed:
            how += f", peak speeds hidden, peak_window {ep.metadata['peak_window']:g} s"
    elapsed = time.perf_counter() - t
    print(f"{how}: {args.hours:g} h, seed {args.seed}, preset {args.preset}, {elapsed:.2f} s wall")
    print(f"counts: {ep.metadata['counts']}")
    stats = pair_statistics(ep)
    for name, ref in REFERENCE.items():
        got = stats[name]
        print(f"  {name:<28} {got:7.2f}   reference {ref:5.1f}   {100 * (got / ref - 1):+5.1f} %")
    return 0
