"""Benchmarks of the virtual fish: simulated hours of a pair per wall-clock second."""

from __future__ import annotations

from lurebot_sim.timing import Row, median_time
from lurebot_sim.fish.agent import simulate_stepped_pair
from lurebot_sim.fish.simulate import simulate_fish

SECTION = "virtual fish (burst-and-coast)"


def run(quick: bool) -> list[Row]:
    hours = 1.0 if quick else 11.0
    repeats = 1 if quick else 3
    last = {}

    def batch():
        last["ep"] = simulate_fish(duration=hours * 3600, seed=1)

    t = median_time(batch, repeats=repeats, warmup=0 if quick else 1)
    kicks = last["ep"].metadata["n_kicks"]
    rows = [
        Row("simulate_fish pair", hours / t, "h/s", f"{hours:g} h sampled at 0.12 s in {t:.2f} s (median of {repeats})"),
        Row("simulate_fish kicks", kicks / t, "kicks/s", f"{kicks} kicks, resampling included"),
    ]
    step_hours = 0.1 if quick else 1.0
    for label, dt in (("0.12 s", 0.12), ("1/30 s", 1 / 30)):
        ts = median_time(lambda: simulate_stepped_pair(step_hours, dt, seed=1), repeats=repeats, warmup=0)
        rows.append(Row(f"VirtualFish pair stepped every {label}", step_hours / ts, "h/s",
                        f"{step_hours:g} h in {ts:.2f} s (median of {repeats})"))
    return rows
