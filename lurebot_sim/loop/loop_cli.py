"""``lurebot-sim loop``: the linearised PID + robot loop beside the twin, for any gain set.

Prints the linear figures of both channels (step response, margins, linear
range, ramp lag, circle steady state), then the twin's step responses for a
range of step sizes beside python-control's, with the nonlinearity each step
met; writes ``loop.json`` (every number) and ``loop.png`` (the responses).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict
from pathlib import Path

from lurebot_sim import cliflags
from lurebot_sim.controllers.pid import PIDConfig

DISTANCE_SIZES = (0.01, 0.02, 0.05, 0.1, 0.2, 0.4)
ANGULAR_SIZES = (0.3, 0.6, 1.0, 1.5, 2.5)
BEARINGS = (0.5, 1.0, 1.5, 2.5)
QUICK = {"distance": (0.02, 0.05, 0.4), "angular": (0.6, 2.5), "bearing": (2.5,)}


GAINS = ("kp_v", "ki_v", "kd_v", "kp_w", "ki_w", "kd_w")


def configure(parser: argparse.ArgumentParser) -> None:
    cliflags.add_set(parser, "the PID ([pid]: variant, the gains kp_v ki_v kd_v kp_w ki_w kd_w in SI unless "
                     "--bobi-units, derivative_kick, ...) and the twin ([physics]: physical and firmware parameters)")
    parser.add_argument("--bobi-units", action="store_true",
                        help="the [pid] gains given are BOBI's numbers at 30 Hz (converted x30 to SI)")
    parser.add_argument("--duration", type=cliflags.simulated("s"), default=8.0, help="seconds per step run (default 8)")
    parser.add_argument("--quick", action="store_true", help="a few step sizes only")
    parser.add_argument("--no-twin", action="store_true", help="linear figures only")
    cliflags.add_out(parser, what="folder for loop.json and loop.png")


def _tables(args) -> tuple[PIDConfig, dict]:
    """The PID of ``--set pid.*`` (the variant's ramp and circle figures only: the steps use no desired speed)
    and the twin's ``--set physics.*`` overrides, checked by their rooms (a FlagError names the bad one)."""
    from lurebot_sim.physics.scene import read_physics_table

    sets = cliflags.settings(args.settings, ("pid", "physics"))
    pid = {k[4:]: v for k, v in sets.items() if k.startswith("pid.")}
    if args.bobi_units:
        pid = {k: v * 30.0 if k in GAINS and isinstance(v, (int, float)) else v for k, v in pid.items()}
    with cliflags.naming("--set [pid]"):
        pid = PIDConfig.from_table(pid)
    with cliflags.naming("--set [physics]"):
        return pid, read_physics_table({k[8:]: v for k, v in sets.items() if k.startswith("physics.")})


def _fmt(v, digits=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}"


def _linear_section(model, pid) -> dict:
    from lurebot_sim.loop.linear import analyse, circle_steady_state, ramp_lag

    out = {}
    print("\nLinearised loop (python-control, discrete at the control period)")
    print(f"  gains SI: {asdict(pid.gains)}")
    print(f"  gains as BOBI's numbers at 30 Hz: { {k: round(v, 5) for k, v in pid.gains.to_bobi().items()} }")
    print(f"  actuation: delay {model.delay * 1e3:.2f} ms, gain {model.plant_gain:.4f} (straight); "
          f"delay {(model.turn_delay if model.turn_delay is not None else model.delay) * 1e3:.2f} ms, "
          f"gain {model.turn_gain:.4f} (turning); magnet lag tau "
          f"{'-' if model.magnet_tau is None else f'{model.magnet_tau * 1e3:.1f} ms'}")
    hdr = f"  {'channel':<9} {'stable':<6} {'rise s':>7} {'settle s':>8} {'overshoot %':>11} {'GM':>7} {'GM dB':>6} " \
          f"{'PM deg':>7} {'wc rad/s':>8} {'linear up to':>13}  limited by"
    print(hdr)
    for ch in ("distance", "angular"):
        r = analyse(model, ch)
        unit = "m" if ch == "distance" else "rad"
        print(f"  {ch:<9} {str(r.stable):<6} {_fmt(r.rise_time):>7} {_fmt(r.settling_time):>8} "
              f"{_fmt(r.overshoot, 1):>11} {_fmt(r.margins.gain_margin, 2):>7} {_fmt(r.margins.gain_margin_db, 1):>6} "
              f"{_fmt(r.margins.phase_margin, 1):>7} {_fmt(r.margins.gain_crossover, 2):>8} "
              f"{_fmt(r.linear_step_limit, 3) + ' ' + unit:>13}  {r.limited_by}")
        out[ch] = r.to_dict()
    if model.magnet_tau is not None:
        r = analyse(model, "distance")
        print(f"  lure (through the magnet lag): rise {_fmt(r.lure_rise_time)} s, settling {_fmt(r.lure_settling_time)} s")
    lag = ramp_lag(model, pid.feedforward)
    print(f"  goal moving at 10 cm/s, feed-forward {pid.feedforward}: steady lag {lag * 0.1 * 1e3:.1f} mm "
          f"((1 - k_ff) / Kp_v = {lag:.4f} s)")
    out["ramp_lag_s"] = lag
    try:
        c = circle_steady_state(model, 0.2, 0.1, pid.feedforward)
        print(f"  circle r = 0.2 m at 10 cm/s (goal every period): lag {c.lag * 1e3:.1f} mm, robot "
              f"{c.radial_offset * 1e3:+.2f} mm off the circle, heading {math.degrees(c.angular_error):.1f} deg behind")
        out["circle"] = asdict(c)
    except ValueError as exc:
        print(f"  circle r = 0.2 m at 10 cm/s: {exc}")
    return out


def _twin_section(args, pid, model, physics) -> tuple[dict, dict]:
    from dataclasses import replace

    from lurebot_sim.loop.twin import compare, twin_step

    sizes = QUICK if args.quick else {"distance": DISTANCE_SIZES, "angular": ANGULAR_SIZES, "bearing": BEARINGS}
    # The linear probe: no wheel deadband, a 0.1 mm goal deadband; then the same step with the firmware as built.
    probe_pid = replace(pid, deadband=1e-4)
    probe_phys = {**physics, "wheel_deadband": 0.0}
    rows, runs = [], {"distance": [], "angular": [], "bearing": [], "full": []}
    print("\nStep responses: twin (wheel deadband off, goal deadband 0.1 mm) vs linear; last column: the same step "
          "with the firmware and goal deadband as configured")
    print(f"  {'channel':<9} {'step':>7} {'bearing':>7} {'rise twin/lin s':>16} {'settle twin/lin s':>18} "
          f"{'overshoot %':>11} {'max dev %':>9} {'rms %':>6} {'lure dev %':>10} {'final full %':>12}  regime")
    jobs = [("distance", s, 0.0) for s in sizes["distance"]] + [("angular", s, 0.0) for s in sizes["angular"]] \
        + [("distance", 0.05, b) for b in sizes["bearing"]]
    for ch, size, bearing in jobs:
        run = twin_step(probe_pid, ch, size, duration=args.duration, bearing=bearing, **probe_phys)
        c = compare(run, model)
        full = twin_step(pid, ch, size, duration=args.duration, bearing=bearing, **physics)
        cf = compare(full, model)
        unit = "m" if ch == "distance" else "rad"
        print(f"  {ch:<9} {size:>5.2f} {unit:<1} {bearing:>7.1f} {_fmt(c.twin_rise, 2) + '/' + _fmt(c.linear_rise, 2):>16} "
              f"{_fmt(c.twin_settling, 2) + '/' + _fmt(c.linear_settling, 2):>18} {_fmt(c.twin_overshoot, 1):>11} "
              f"{100 * c.max_deviation:>9.2f} {100 * c.rms_deviation:>6.2f} {_fmt(100 * c.lure_max_deviation, 2):>10} "
              f"{100 * cf.twin_final:>12.1f}  {c.regime}; full: {cf.regime}")
        rows.append({"probe": asdict(c), "full": asdict(cf)})
        key = "bearing" if bearing else ch
        runs[key].append(run)
        runs["full"].append(full)
    return {"steps": rows}, runs


def _circle_section(pid, model, physics) -> list[dict]:
    from dataclasses import replace

    from lurebot_sim.loop.linear import circle_steady_state
    from lurebot_sim.loop.twin import twin_circle

    print("\nCircle r = 0.2 m at 10 cm/s in the twin (after 5 s), feed-forward "
          f"{pid.feedforward}; linear steady state for a goal moved every period")
    try:
        ss = circle_steady_state(model, 0.2, 0.1, pid.feedforward)
        print(f"  linear: lag {ss.lag * 1e3:.1f} mm, robot {ss.radial_offset * 1e3:+.2f} mm off the circle")
    except ValueError as exc:
        print(f"  linear: {exc}")
    print(f"  {'goal update':<22} {'lag mm':>7} {'(sd)':>6} {'robot off mm':>12} {'lure-goal mm':>12} {'lure off mm':>11}"
          f" {'slips':>5}")
    out = []
    for label, period, kick in (("every period", None, pid.derivative_kick), ("every 0.12 s", 0.12, False),
                                ("every 0.12 s, D kick", 0.12, True)):
        c = twin_circle(replace(pid, derivative_kick=kick), goal_period=period, **physics)
        print(f"  {label:<22} {c.lag_mean * 1e3:>7.1f} {c.lag_std * 1e3:>6.1f} {c.radial_offset * 1e3:>+12.2f} "
              f"{c.lure_goal_mean * 1e3:>12.1f} {c.lure_radial_offset * 1e3:>+11.2f} {c.counts.get('slips', 0):>5}")
        out.append({"goal_update": label, "derivative_kick": kick, **asdict(c)})
    return out


def _plot(path: Path, model, runs) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lurebot_sim.loop.linear import step_response

    fig, axes = plt.subplots(2, 2, figsize=(11, 8), constrained_layout=True)
    panels = [("distance", "distance steps (facing the goal)", axes[0, 0], lambda r: f"{r.size * 100:g} cm"),
              ("angular", "turns in place", axes[0, 1], lambda r: f"{r.size:g} rad"),
              ("bearing", "5 cm steps starting turned away", axes[1, 0], lambda r: f"{r.bearing:g} rad off"),
              ("full", "as built (firmware wheel deadband, 5 mm goal deadband)", axes[1, 1],
               lambda r: f"{r.channel} {r.size:g}" + (f", {r.bearing:g} rad off" if r.bearing else ""))]
    for key, title, ax, label in panels:
        rs = runs.get(key) or []
        for r in rs:
            ax.plot(r.t, r.normalised(), lw=1.2, label=label(r))
        channels = ("distance", "angular") if key == "full" else (("angular",) if key == "angular" else ("distance",))
        for ch, style in zip(channels, ("k--", "k:")):
            if rs:
                t, y = step_response(model, ch, duration=float(rs[0].t[-1]))
                ax.plot(t, y, style, lw=1.5, label=f"linear model ({ch})")
        ax.set_title(title)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("response / step")
        ax.axhline(1.0, color="0.7", lw=0.8)
        ax.legend(fontsize=7)
    fig.suptitle("PID + robot loop: twin vs python-control")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from lurebot_sim.loop.linear import LoopModel

    pid, physics = _tables(args)
    out_dir = cliflags.writable_dir(args.out)
    t0 = time.perf_counter()
    record = {"pid": asdict(pid), "physics_overrides": physics}
    if args.no_twin:
        model = LoopModel.from_pid(pid)
        record["model"] = {**asdict(model), "gains": asdict(model.gains), "source": "defaults (not identified)"}
        record["linear"] = _linear_section(model, pid)
    else:
        from lurebot_sim.loop.twin import identified_model

        model = identified_model(pid, **{**physics, "wheel_deadband": 0.0})
        record["model"] = {**asdict(model), "gains": asdict(model.gains), "source": "identified in the twin"}
        record["linear"] = _linear_section(model, pid)
        twin, runs = _twin_section(args, pid, model, physics)
        twin["circle"] = _circle_section(pid, model, physics)
        record["twin"] = twin
        _plot(out_dir / "loop.png", model, runs)
        print(f"\nwrote {out_dir / 'loop.png'}")
    (out_dir / "loop.json").write_text(json.dumps(record, indent=2, default=float))
    print(f"wrote {out_dir / 'loop.json'} ({time.perf_counter() - t0:.1f} s)")
    return 0
