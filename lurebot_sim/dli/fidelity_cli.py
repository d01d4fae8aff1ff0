"""``lurebot-sim fidelity``: how close DLI simulated pairs come to the virtual fish pairs the DLI learnt from.

Simulates a reference set of virtual fish pairs (seeds distinct from the
training data's) and a set of DLI-SP episodes of the same size, then prints the
Hellinger distance of each of the six observables with bootstrap errors, their
mean, the reference's own split-half baseline and the rollout's fallback counts;
writes the PDFs and the three correlation functions of both conditions in one
figure each, plus a JSON record. ``--ideal`` adds DLI-ideal (one DLI agent with
one virtual fish) as a third condition.
"""

from __future__ import annotations

import argparse
import json
import time

from lurebot_sim import cliflags

#: Seed of the reference fish pairs; the shipped weights train on seed 0, so the reference is unseen data.
REFERENCE_SEED = 1000


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--weights", default=None, help="DLI weights (default: the shipped ones)")
    parser.add_argument("--episodes", type=cliflags.at_least(2), default=20,
                        help="episodes per condition (at least 2: the bootstrap resamples episodes)")
    parser.add_argument("--minutes", type=cliflags.simulated("min"), default=30.0, help="minutes per episode")
    parser.add_argument("--var-coef", type=cliflags.fraction, default=1.0, help="sampling scale of the DLI's sigma")
    cliflags.add_seed(parser, 0, "seed of the DLI rollouts and the bootstrap")
    parser.add_argument("--reference-seed", type=cliflags.nonneg, default=REFERENCE_SEED,
                        help="seed of the reference fish pairs")
    cliflags.add_n_boot(parser)
    cliflags.add_out(parser, what="folder for fidelity.json and the figures")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--ideal", action="store_true",
                        help="also run DLI-ideal (one DLI agent + one virtual fish) and report H(fish pairs, DLI-ideal)")


def fidelity(model, n_episodes: int = 20, minutes: float = 30.0, var_coef: float = 1.0, seed: int = 0,
             reference_seed: int = REFERENCE_SEED, n_boot: int = 1000):
    """(comparison, split-half baseline, reference episodes, DLI episodes, seconds spent simulating DLI-SP)."""
    from lurebot_sim.analysis import compare, split_half
    from lurebot_sim.dli.rollout import simulate_dli_pairs
    from lurebot_sim.fish import simulate_fish_episodes

    ref = simulate_fish_episodes(n_episodes, n_fish=2, duration=minutes * 60.0, dt=model.dt, seed=reference_seed)
    t0 = time.perf_counter()
    dli = simulate_dli_pairs(model, n_episodes=n_episodes, duration=minutes * 60.0, seed=seed, var_coef=var_coef)
    secs = time.perf_counter() - t0
    comp = compare(ref, dli, n_boot=n_boot, seed=seed, label_a="fish pairs", label_b="DLI-SP")
    base = split_half(ref, n_splits=100, seed=seed, label="fish pairs")
    return comp, base, ref, dli, secs


def run(args: argparse.Namespace) -> int:
    cliflags.check_simulated(f"--episodes {args.episodes} x --minutes {args.minutes:g}", args.episodes * args.minutes * 60.0)
    import torch

    from lurebot_sim.analysis import OBS_KEYS
    from lurebot_sim.dli.model import load_weights

    out = cliflags.writable_dir(args.out)
    print(f"writing to {out}/ (--out)", flush=True)
    torch.set_num_threads(1)
    model = load_weights(args.weights)
    comp, base, ref, dli, secs = fidelity(model, args.episodes, args.minutes, args.var_coef, args.seed,
                                          args.reference_seed, args.n_boot)
    hours = args.episodes * args.minutes / 60.0
    counts: dict[str, int] = {}
    for ep in dli:
        for k, v in ep.metadata["counts"].items():
            counts[k] = counts.get(k, 0) + int(v)
    print(f"DLI weights {model.path} (sha256 {model.sha256[:12]}), var_coef {args.var_coef}")
    print(f"{args.episodes} x {args.minutes:g} min per condition; DLI-SP {hours:g} h simulated in {secs:.1f} s")
    print(f"\n{'observable':<10} {'H(fish, DLI-SP)':>18} {'split-half H(fish)':>20}")
    for k in OBS_KEYS:
        print(f"{k:<10} {comp.h[k]:>10.3f} ± {comp.se[k]:.3f} {base.h[k]:>14.3f} ± {base.sd[k]:.3f}")
    print(f"{'mean':<10} {comp.mean:>10.3f} ± {comp.mean_se:.3f} {base.mean:>14.3f} ± {base.mean_sd:.3f}")
    print(f"\nDLI-SP counts: {counts}")
    ideal = None
    if args.ideal:
        from lurebot_sim.analysis import compare
        from lurebot_sim.dli.rollout import simulate_dli_with_fish
        from lurebot_sim.fish.agent import VirtualFish

        t0 = time.perf_counter()
        ideal = simulate_dli_with_fish(VirtualFish, model, n_episodes=args.episodes, duration=args.minutes * 60.0,
                                       seed=args.seed + 1, var_coef=args.var_coef)
        secs_ideal = time.perf_counter() - t0
        ci = compare(ref, ideal, n_boot=args.n_boot, seed=args.seed, label_a="fish pairs", label_b="DLI-ideal")
        print(f"\nDLI-ideal (one DLI agent + one virtual fish, {secs_ideal:.1f} s):")
        for k in OBS_KEYS:
            print(f"{k:<10} {ci.h[k]:>10.3f} ± {ci.se[k]:.3f}")
        print(f"{'mean':<10} {ci.mean:>10.3f} ± {ci.mean_se:.3f}")
    record = {"weights": model.describe(), "var_coef": args.var_coef, "episodes": args.episodes,
              "minutes": args.minutes, "seed": args.seed, "reference_seed": args.reference_seed,
              "n_boot": args.n_boot, "H": comp.h, "H_se": comp.se, "mean_H": comp.mean, "mean_H_se": comp.mean_se,
              "split_half_H": base.h, "split_half_mean": base.mean, "dli_counts": counts,
              "dli_sp_seconds": secs, "dli_sp_hours": hours}
    if ideal is not None:
        record.update({"ideal_H": ci.h, "ideal_H_se": ci.se, "ideal_mean_H": ci.mean, "ideal_mean_H_se": ci.mean_se})
    (out / "fidelity.json").write_text(json.dumps(record, indent=2, default=float))
    if not args.no_plots:
        from lurebot_sim.analysis import as_set, plot_correlations, plot_pdfs

        sets = {"fish pairs": as_set(ref, "fish pairs"), "DLI-SP": as_set(dli, "DLI-SP")}
        if ideal is not None:
            sets["DLI-ideal"] = as_set(ideal, "DLI-ideal")
        plot_correlations(sets).savefig(out / "correlations.png", dpi=130)
        plot_pdfs(sets).savefig(out / "pdfs.png", dpi=130)
        print(f"figures: {out / 'correlations.png'}, {out / 'pdfs.png'}")
    print(f"record: {out / 'fidelity.json'}")
    return 0
