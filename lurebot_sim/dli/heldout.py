"""``lurebot-sim dli-heldout``: DLI simulated pairs and virtual fish against held-out recorded experiments.

Scores every named weights file (DLI-SP started from the test experiments'
own stretches) and every named fish preset against the same test experiments,
beside the real floor of the split: the other experiments against the test
ones. Each distance is the mean Hellinger over the six observables with its
bootstrap SE over episodes. The simulated pairs are observed as the recordings
were (:func:`lurebot_sim.trajectories.observe.observe_like`: still fish and the segment
rules of their preprocessing); ``--raw-sim`` compares them unobserved.

    lurebot-sim dli-heldout ../shared/data/rummy_pairs --fps 30 --test three ten \\
        --weights dli_default dli_virtual --fish rummy_pairs calovi2018

Groups (test experiments of more than two agents) are simulated as groups of their size, a pair network once
per ``--selection`` rule, and scored over the pair and the group observables (both means printed too);
``--arena ring_2019`` reads and scores them in the ring corridor
(:func:`lurebot_sim.dli.train_cli.read_experiments`), and the split-half floor of all the real experiments
(whole experiments split at random in halves) is printed beside the real floor.
"""

from __future__ import annotations

import json
import time

from lurebot_sim import cliflags


def configure(ap) -> None:
    ap.add_argument("data", nargs="+", help="recorded experiments: files or folders (one experiment per file)")
    ap.add_argument("--fps", type=cliflags.positive, default=None,
                    help="frame rate of raw tracker files that do not record it")
    ap.add_argument("--test", nargs="+", required=True, metavar="NAME", help="the held-out experiments")
    ap.add_argument("--weights", nargs="*", default=["dli_default"], help="weights files or shipped names")
    ap.add_argument("--fish", nargs="*", default=[], metavar="PRESET", help="virtual fish presets to score too")
    ap.add_argument("--episodes", type=cliflags.count, default=10, help="simulated episodes per model")
    ap.add_argument("--minutes", type=cliflags.simulated("min"), default=30.0, help="minutes per simulated episode")
    cliflags.add_seed(ap, 0, "seed of the simulations and the bootstrap")
    cliflags.add_n_boot(ap)
    ap.add_argument("--n-perm", type=cliflags.nonneg, default=0,
                    help="partitions of each distance's size-matched permutation floor (0: none; the real floor "
                         "row is the reference)")
    ap.add_argument("--arena", choices=("disc", "ring_2019"), default="disc",
                    help="the recordings' arena: BOBI's disc or the 2019 zebrafish ring corridor")
    ap.add_argument("--selection", nargs="+", choices=("closest", "highest_acc"), default=["closest"],
                    help="groups with a pair network: the per-neighbour selections to score (one row each)")
    ap.add_argument("--raw-sim", action="store_true",
                    help="compare the simulated pairs as simulated, without observing them as the recordings were")
    cliflags.add_out(ap, what="folder for heldout.json (the distances)")
    cliflags.add_progress(ap)


def run(args) -> int:
    cliflags.check_simulated(f"--episodes {args.episodes} x --minutes {args.minutes:g}", args.episodes * args.minutes * 60.0)
    from lurebot_sim.analysis import OBS_KEYS, as_set, compare, split_half
    from lurebot_sim.analysis.observables import GROUP_KEYS
    from lurebot_sim.dli.model import load_weights
    from lurebot_sim.dli.rollout import simulate_dli_groups
    from lurebot_sim.dli import train_cli
    from lurebot_sim.dli.train_cli import read_experiments
    from lurebot_sim.trajectories.observe import observe_like
    from lurebot_sim.fish.targets import named, simulate
    from lurebot_sim.fish.params import BurstCoastParams

    # every model named is found before the recordings are read and anything is simulated
    with cliflags.naming("--weights"):
        models = {w: load_weights(w) for w in args.weights}
    with cliflags.naming("--fish"):
        fish = {p: BurstCoastParams.preset(p) for p in args.fish}
    experiments = read_experiments(args.data, args.fps, args.arena)
    test = [e for x in named(experiments, args.test, "--test") for e in x.episodes]
    rest = [e for x in experiments if x.name not in args.test for e in x.episodes]
    if not rest:
        raise ValueError("every experiment is a test experiment: no real floor")
    n_agents = test[0].n_agents
    walls = train_cli.arena(args)[0]
    # every distance measured in the recordings' arena; groups over the pair and the group observables
    obs = {"radius": walls} if walls is not None else {}
    keys = OBS_KEYS + GROUP_KEYS if n_agents > 2 else OBS_KEYS
    obs["observables"] = keys
    subsets = {"pair": OBS_KEYS, "group": GROUP_KEYS} if n_agents > 2 else {}
    test_set = as_set(test, "test", radius=obs.get("radius"))
    out = cliflags.writable_dir(args.out)
    bar = cliflags.bar(len(args.weights) + len(args.fish), "dli-heldout", cliflags.progress(args), "models")
    rows = {"real floor (other experiments)": compare(test_set, rest, n_boot=args.n_boot, n_perm=args.n_perm,
                                                      seed=args.seed, **obs)}
    halves = split_half(test + rest, n_splits=200, seed=args.seed, label="real", **obs)
    print(f"real split-half floor (all {halves.n_episodes} episodes, 200 splits): mean H {halves.mean:.3f} "
          f"± {halves.mean_sd:.3f}" + "".join(f"; {name} {_mean(halves.h, ks):.3f}" for name, ks in subsets.items()),
          flush=True)
    observed = {}

    def observe(sim, label):
        if args.raw_sim:
            return sim
        sim, c = observe_like(sim, test)
        observed[label] = c
        print(f"  {label}: observed {c['observation']}: of {c['observed_agent_samples']} agent-samples, "
              f"{c['observed_still_removed']} still, {c['observed_partner_removed']} partner, "
              f"{c['observed_short_segment_removed']} short-segment removed", flush=True)
        return sim

    for w, model in models.items():
        rules = args.selection if n_agents > 2 and model.arch.neighbours == "pair" else [None]
        for rule in rules:
            t = time.perf_counter()
            label = f"DLI-SP {w}" + (f" ({rule})" if rule else "")
            sim = simulate_dli_groups(model, n_agents=n_agents, n_episodes=args.episodes,
                                      duration=args.minutes * 60.0, seed=args.seed + 7919, var_coef=1.0, init=test,
                                      selection=rule or "closest")
            rows[label] = compare(test_set, observe(sim, label), n_boot=args.n_boot, n_perm=args.n_perm,
                                  seed=args.seed, **obs)
            print(f"  simulated {label} ({time.perf_counter() - t:.0f} s)", flush=True)
        bar.update(1)
    for preset, params in fish.items():
        sim = simulate(params, hours=args.episodes * args.minutes / 60.0,
                       seed=args.seed + 7919, episode_minutes=args.minutes)
        rows[f"fish {preset}"] = compare(test_set, observe(sim, f"fish {preset}"), n_boot=args.n_boot,
                                          n_perm=args.n_perm, seed=args.seed, **obs)
        bar.update(1)
    bar.close()
    print(f"\nagainst the test experiments {', '.join(args.test)} ({sum(e.duration for e in test) / 3600:.2f} h); "
          f"mean H ± bootstrap SE, then per observable")
    print(f"  {'':<34} {'mean':>14} " + "".join(f" {name:>6}" for name in subsets) + " "
          + " ".join(f"{k:>15}" for k in keys))
    for label, c in rows.items():
        print(f"  {label:<34} {c.mean:6.3f} ± {c.mean_se:5.3f} "
              + "".join(f" {_mean(c.h, ks):6.3f}" for ks in subsets.values()) + " "
              + " ".join(f"{c.h[k]:7.3f} ± {c.se[k]:5.3f}" for k in keys))
        if args.n_perm:
            print(f"  {'  size-matched floor mean, p95':<34} {c.floor.mean['mean']:6.3f}, {c.floor.p95['mean']:5.3f} "
                  + " ".join(f"{c.floor.mean[k]:7.3f}, {c.floor.p95[k]:5.3f}" for k in c.keys))
    record = {label: {"mean": c.mean, "mean_se": c.mean_se, "h": c.h, "se": c.se,
                      **{f"mean_{name}": _mean(c.h, ks) for name, ks in subsets.items()},
                      **({"floor_mean": c.floor.mean, "floor_p95": c.floor.p95, "p": c.floor.p}
                         if args.n_perm else {}),
                      **({"observation": observed[label]} if label in observed else {})} for label, c in rows.items()}
    record["real split-half floor"] = {"mean": halves.mean, "mean_sd": halves.mean_sd, "h": halves.h,
                                       "sd": halves.sd, "n_splits": halves.n_splits, "episodes": halves.n_episodes,
                                       **{f"mean_{name}": _mean(halves.h, ks) for name, ks in subsets.items()}}
    (out / "heldout.json").write_text(json.dumps(record, indent=2))
    return 0


def _mean(h: dict, keys) -> float:
    """The mean of ``h`` over ``keys`` that have a value (NaN when none has)."""
    import math

    v = [h[k] for k in keys if k in h and not math.isnan(h[k])]
    return sum(v) / len(v) if v else math.nan
