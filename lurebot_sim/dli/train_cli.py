"""``lurebot-sim train-dli``: train the DLI on virtual fish pairs or on episode files, and save safetensors weights.

The shipped weights are reproduced by the command recorded in their own
provenance (``lurebot-sim train-dli --source fish --hours 10 ...``, see docs/dli.md).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from lurebot_sim import cliflags
from lurebot_sim.dli.dataset import DLI_DT, TANK_RADIUS, build_dataset, build_group_dataset
from lurebot_sim.provenance import code_version


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", default="fish", nargs="+", metavar="SOURCE",
                        help="'fish' (simulate virtual fish pairs) or episode files / folders to read")
    parser.add_argument("--hours", type=cliflags.simulated("h"), default=10.0, help="hours of virtual fish pairs (source fish)")
    parser.add_argument("--episode-minutes", type=cliflags.positive, default=30.0,
                        help="length of each simulated fish episode (source fish)")
    parser.add_argument("--epochs", type=cliflags.count, default=20)
    parser.add_argument("--batch-size", type=cliflags.count, default=512)
    parser.add_argument("--lr", type=cliflags.positive, default=1e-4, help="Adam learning rate (published: 1e-4)")
    parser.add_argument("--patience", type=cliflags.count, default=4, help="early stopping: epochs without improvement")
    parser.add_argument("--val-fraction", type=cliflags.open_fraction, default=0.2,
                        help="last fraction of each episode kept for validation")
    cliflags.add_seed(parser, 0, "seeds the fish data, the initial weights and the batches")
    cliflags.add_workers(parser, 1, "torch threads (the weights are bit-identical for equal seeds and workers)")
    parser.add_argument("--no-augment", action="store_true", help="no random rotations/reflections of the batches")
    parser.add_argument("--windows-per-epoch", type=cliflags.count, default=None, help="random subset of windows per epoch")
    parser.add_argument("--activations", nargs=6, default=None, metavar="ACT",
                        help="activations of the six hidden layers (default: relu relu tanh relu relu tanh)")
    parser.add_argument("--frame", choices=("world", "focal"), default="world",
                        help="axes of the inputs and of the predicted Gaussian: the tank's (published) or the focal "
                             "agent's radial and tangential axes (docs/dli.md)")
    parser.add_argument("--neighbours", choices=("pair", "set"), default="pair",
                        help="the network's input: one neighbour (published; on groups, each focal fish with its "
                             "closest neighbour, the one the 'closest' selection runs it with) or the set of all "
                             "neighbours, pooled (docs/dli.md, 'Groups')")
    parser.add_argument("--compact", nargs=2, type=cliflags.count, default=None, metavar=("LSTM", "DENSE"),
                        help="a small network instead of the published widths: LSTM units (relu), then dense units "
                             "(tanh), then the head")
    parser.add_argument("--encoder", type=cliflags.count, default=32,
                        help="with --neighbours set: units of the dense layer (relu) every neighbour goes through")
    parser.add_argument("--pooling", choices=("mean", "sum", "max"), default="mean",
                        help="with --neighbours set: how the neighbours' encodings are joined")
    parser.add_argument("--selection", choices=("closest", "highest_acc"), default="closest",
                        help="groups with a pair network: which neighbour's prediction the rollout scores keep")
    parser.add_argument("--arena", choices=("disc", "ring_2019"), default="disc",
                        help="the walls: BOBI's 0.25 m disc, or the 2019 zebrafish ring corridor (0.19-0.29 m; "
                             "lengths normalised by its outer radius)")
    parser.add_argument("--time-budget", type=cliflags.positive, default=None, metavar="SECONDS",
                        help="no epoch starts after this many seconds of training (a guard on a shared machine)")
    parser.add_argument("--select", choices=("val-loss", "rollout"), default="val-loss",
                        help="keep the epoch with the lowest validation NLL, or the lowest rollout score (mean Hellinger "
                             "of DLI-SP against the validation stretches of the data)")
    parser.add_argument("--monitor-rollout", action="store_true",
                        help="with --select val-loss: compute and record the rollout score after every epoch too "
                             "(it selects nothing)")
    parser.add_argument("--select-episodes", type=cliflags.count, default=10, help="DLI-SP episodes per rollout score")
    parser.add_argument("--select-minutes", type=cliflags.positive, default=10.0, help="minutes per rollout-score episode")
    parser.add_argument("--fish-preset", default=None, metavar="NAME",
                        help="virtual fish parameters for --source fish (a BurstCoastParams preset; default: the "
                             "default fish)")
    parser.add_argument("--fps", type=cliflags.positive, default=None,
                        help="frame rate of raw tracker files that do not record it (e.g. 30 for the rummy-nose pairs)")
    parser.add_argument("--val-experiments", nargs="+", default=None, metavar="NAME",
                        help="experiments (file names without suffixes) held out whole for the validation NLL and "
                             "the rollout score, instead of the last --val-fraction of every episode")
    parser.add_argument("--test-experiments", nargs="+", default=None, metavar="NAME",
                        help="experiments held out of training and selection; DLI-SP of the kept epoch is scored "
                             "against them at the end (recorded in the weights' metadata)")
    parser.add_argument("--test-episodes", type=cliflags.count, default=10, help="DLI-SP episodes of the final test score")
    parser.add_argument("--test-minutes", type=cliflags.positive, default=30.0, help="minutes per test-score episode")
    cliflags.add_out(parser, suffix=".safetensors", name="dli.safetensors", resumable=True,
                     what="output weights file (and OUT.json, its log); a run continues from the checkpoint of "
                          "the same settings")
    parser.add_argument("--checkpoint", default=None, help="checkpoint file rewritten every epoch (default: OUT.ckpt)")
    cliflags.add_progress(parser)


def resume_point(ckpt: Path, out: Path, settings: dict, arch, fresh: bool) -> int | None:
    """The epochs done by the checkpoint to continue (None: start afresh); a checkpoint of other settings, or
    weights at ``out`` with no checkpoint to continue, are refused (ValueError) unless ``fresh``."""
    from lurebot_sim.dli.training import check_checkpoint

    if fresh:
        return None
    if not ckpt.exists():
        if out.exists():
            raise ValueError(f"--out {out} holds weights with no checkpoint to continue ({ckpt}); --fresh replaces "
                             "them, or give another --out")
        return None
    meta = check_checkpoint(ckpt)
    state = json.loads(meta["state"])
    old = state.get("settings") or {}
    if json.loads(meta["architecture"]) != arch.to_dict():
        old = {**old, "architecture": None}
    differ = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
    if differ:
        raise ValueError(f"{ckpt}: a checkpoint of a training with other settings ({', '.join(differ)}); --fresh "
                         "starts over, or give another --out")
    return len(state["history"])


def load_split(args: argparse.Namespace) -> tuple[list, list | None, list | None, dict]:
    """Training episodes, whole held-out validation and test episodes (None when not asked for), and their record."""
    val_names = list(getattr(args, "val_experiments", None) or [])
    test_names = list(getattr(args, "test_experiments", None) or [])
    if args.source == ["fish"] or args.source == "fish":
        from lurebot_sim.fish import BurstCoastParams, simulate_fish_episodes

        if val_names or test_names:
            raise ValueError("--val-experiments / --test-experiments name recorded experiments; --source fish has none")
        preset = getattr(args, "fish_preset", None)
        params = BurstCoastParams.preset(preset) if preset else BurstCoastParams()
        n = max(1, round(args.hours * 60.0 / args.episode_minutes))
        eps = simulate_fish_episodes(n, n_fish=2, duration=args.episode_minutes * 60.0, dt=DLI_DT, seed=args.seed,
                                     params=params)
        record = {"source": "fish", "model": eps[0].metadata.get("model"), "hours": n * args.episode_minutes / 60.0,
                  "episodes": n, "episode_seconds": args.episode_minutes * 60.0, "seed": args.seed,
                  "seeding": "episode k uses child k of numpy SeedSequence(seed)",
                  "fish_params": params.to_dict()}
        return eps, None, None, record
    from lurebot_sim.fish.targets import load_experiments, named

    experiments = read_experiments(args.source, getattr(args, "fps", None), getattr(args, "arena", "disc"))
    named(experiments, val_names, "--val-experiments"), named(experiments, test_names, "--test-experiments")
    if set(val_names) & set(test_names):
        raise ValueError(f"experiments {sorted(set(val_names) & set(test_names))} are both validation and test")
    train_x = [x for x in experiments if x.name not in val_names and x.name not in test_names]
    if not train_x:
        raise ValueError("every experiment is held out: nothing is left to train on")

    def pick(names):
        return [e for x in experiments if x.name in names for e in x.episodes] if names else None

    def describe(xs):
        return [{"name": x.name, "hours": x.hours, "segments": len(x.episodes), **x.source} for x in xs]

    train = [e for x in train_x for e in x.episodes]
    record = {"source": "files", "paths": [str(p) for p in args.source], "seed": args.seed,
              "episodes": len(train), "hours": sum(x.hours for x in train_x),
              "experiments": {"train": describe(train_x),
                              "validation": describe([x for x in experiments if x.name in val_names]),
                              "test": describe([x for x in experiments if x.name in test_names])},
              "validation": "whole held-out experiments" if val_names else
                            f"the last {args.val_fraction:g} of every training episode"}
    return train, pick(val_names), pick(test_names), record


def read_experiments(paths, fps, arena: str = "disc") -> list:
    """The experiments of ``paths``: files, folders of files, or folders of trial folders.

    A folder of trial folders (``groups/fish_only/<trial>/trajectories.txt.gz``) is read by
    :func:`lurebot_sim.trajectories.groups.read_trials` (the authors' scale and the ring corridor's walls,
    recorded in each episode's ``metadata["arena"]``) and preprocessed by
    :func:`~lurebot_sim.trajectories.groups.preprocess_group` (each fish on its own: a sample is kept where
    that fish is tracked, whether or not the others are); one experiment per trial, named after its folder.
    ``fps`` defaults there to the authors' 15 frames/s. Every episode's walls must be those of ``arena``
    (``"disc"``: BOBI's disc; ``"ring_2019"``: :data:`lurebot_sim.walls.RING_2019`), or a ValueError names
    the experiment and its walls.
    """
    from pathlib import Path

    from lurebot_sim.fish.targets import Experiment, load_experiments, prepared
    from lurebot_sim.trajectories.groups import FPS_2019, GROUP_PREPROCESS, read_trials
    from lurebot_sim.walls import DISC, RING_2019

    def log(s):
        print(s, flush=True)

    out = []
    for p in map(Path, paths):
        if not (p.is_dir() and any(d.is_dir() and not d.name.startswith(".") for d in p.iterdir())):
            out += load_experiments([p], log=log, fps=fps)
            continue
        for tr in read_trials(p, fps=fps or FPS_2019):
            segments, record = prepared(tr, "idtracker", GROUP_PREPROCESS)
            x = Experiment(tr.metadata["trial"], segments,
                           {"path": str(p / tr.metadata["trial"]), "condition": tr.metadata["condition"],
                            "arena": tr.metadata.get("arena"), **record})
            log(f"  {x.name}: {x.hours:.2f} h ({record['preprocess']['usable_fraction']:.3f} of the samples "
                f"with at least one fish)")
            out.append(x)
    want = RING_2019 if arena == "ring_2019" else DISC
    for x in out:
        for ep in x.episodes:
            if ep.walls != want:
                raise ValueError(f"experiment {x.name}: its walls are {ep.walls} but --arena {arena} is "
                                 f"{want}; give the arena the recordings were made in")
    return out


def validation_stretches(episodes: list, val_fraction: float) -> list:
    """The last ``val_fraction`` of every episode (the part the training never sees), as episodes of their own."""
    import numpy as np

    from lurebot_sim.trajectories import Trajectories

    out = []
    for ep in episodes:
        cut = int(np.floor((1.0 - val_fraction) * ep.n_samples))
        md = {"condition": "validation stretch"}
        if "preprocess" in ep.metadata:  # a stretch of a recording is observed as the recording was
            md["preprocess"] = ep.metadata["preprocess"]
        out.append(Trajectories(positions=ep.positions[cut:], dt=ep.dt, agents=ep.agents, roles=dict(ep.roles),
                                t0=ep.t0 + cut * ep.dt, metadata=md))
    return out


def test_score(net, *, train: list, test: list, n_episodes: int, minutes: float, seed: int, walls=None,
               selection: str = "closest") -> dict:
    """DLI-SP (groups of the test episodes' size) of ``net`` against held-out test episodes, beside the
    real-vs-real floor of the same split."""
    import copy

    import numpy as np

    from lurebot_sim.analysis import compare
    from lurebot_sim.dli.model import DLIModel
    from lurebot_sim.dli.rollout import simulate_dli_groups
    from lurebot_sim.trajectories.observe import observe_like

    radius = TANK_RADIUS if walls is None else walls.outer
    obs = {} if walls is None else {"radius": walls}
    group = test[0].n_agents > 2
    if group:  # a group is scored over the pair and the group observables
        from lurebot_sim.analysis.observables import GROUP_KEYS, PAIR_KEYS

        obs["observables"] = PAIR_KEYS + GROUP_KEYS
    model = DLIModel(net=copy.deepcopy(net), dt=DLI_DT, radius=radius, walls=walls)
    raw = simulate_dli_groups(model, n_agents=test[0].n_agents, n_episodes=n_episodes, duration=minutes * 60.0,
                              seed=seed + 7919, var_coef=1.0, init=test, selection=selection)
    sim, observed = observe_like(raw, test)

    def record(c):
        parts = {} if not group else {
            f"mean_{name}": float(np.nanmean([c.h[k] for k in keys])) for name, keys in
            (("pair", PAIR_KEYS), ("group", GROUP_KEYS))}
        return {"mean": c.mean, "mean_se": c.mean_se, **parts, "h": c.h, "se": c.se}

    return {"episodes": n_episodes, "minutes": minutes, "var_coef": 1.0,
            **({"n_agents": test[0].n_agents, "selection": selection if net.arch.neighbours == "pair" else "set"}
               if test[0].n_agents > 2 else {}),
            "dli_sp": record(compare(test, sim, n_boot=200, n_perm=0, seed=seed, label_a="test", label_b="DLI-SP",
                                     **obs)),
            "real_floor": record(compare(test, train, n_boot=200, n_perm=0, seed=seed, label_a="test",
                                         label_b="train", **obs)),
            "observation": observed,
            "counts": {k: int(sum(e.metadata.get("counts", {}).get(k, 0) for e in raw))
                       for k in raw[0].metadata.get("counts", {})}}


def architecture(args: argparse.Namespace):
    """The network the flags ask for: the published widths (or ``--activations``), or ``--compact``; with
    ``--neighbours set`` a set network (``--compact`` widths, ``--encoder``, ``--pooling``)."""
    from lurebot_sim.dli.network import Architecture

    neighbours = getattr(args, "neighbours", "pair")
    compact = getattr(args, "compact", None)
    if neighbours == "set" and (compact is None or args.activations):
        raise ValueError("--neighbours set needs --compact LSTM DENSE (and takes no --activations)")
    if compact is not None:
        if args.activations:
            raise ValueError("--compact and --activations: give one of them")
        return Architecture.compact(*compact, frame=args.frame,
                                    encoder=args.encoder if neighbours == "set" else None, pooling=args.pooling)
    if args.activations:
        return Architecture.with_activations(args.activations, frame=args.frame)
    return Architecture(frame=args.frame)


def arena(args: argparse.Namespace):
    """The walls (None: BOBI's disc, as every pair network) and the normalising radius."""
    if getattr(args, "arena", "disc") == "ring_2019":
        from lurebot_sim.walls import RING_2019

        return RING_2019, RING_2019.outer
    return None, TANK_RADIUS


def run(args: argparse.Namespace) -> int:
    import torch

    from lurebot_sim.dli.model import save_weights
    from lurebot_sim.dli.network import Architecture
    from lurebot_sim.dli.training import TrainConfig, train
    from lurebot_sim.trajectories import package_versions

    out = Path(args.out)
    ckpt = Path(args.checkpoint) if args.checkpoint else out.with_suffix(".ckpt")
    args._kept = ckpt  # what an interrupted run keeps (cliflags.interrupted)
    cliflags.writable_file(out.with_suffix(".json"))  # the weights' log and the checkpoint: checked before any data is made
    cliflags.writable_file(ckpt, "--checkpoint")
    if args.monitor_rollout and args.select != "val-loss":
        raise ValueError("--monitor-rollout goes with --select val-loss (--select rollout scores every epoch already)")
    arch = architecture(args)
    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, patience=args.patience,
                         seed=args.seed, threads=args.workers or os.cpu_count() or 1, augment=not args.no_augment,
                         windows_per_epoch=args.windows_per_epoch, time_budget=args.time_budget)
    walls, radius = arena(args)
    # What must agree for a checkpoint to be continued (more --epochs may extend it).
    settings = json.loads(json.dumps({k: v for k, v in sorted(vars(args).items()) if not k.startswith("_")
                                      and k not in ("out", "checkpoint", "fresh", "epochs", "no_progress")}))
    done = resume_point(ckpt, out, settings, arch, args.fresh)  # before the data are read (tens of seconds)
    t0 = time.perf_counter()
    eps, val_eps, test_eps, record = load_split(args)
    groups = max(e.n_agents for e in eps) > 2
    if groups:
        if val_eps is None:
            raise ValueError("groups train with whole held-out trials: give --val-experiments")
        data = build_group_dataset(eps, val_eps, radius=radius, walls=walls,
                                   view="set" if arch.neighbours == "set" else "closest")
    elif arch.neighbours == "set":
        raise ValueError("--neighbours set learns from groups; these episodes are pairs")
    else:
        data = build_dataset(eps, val_fraction=args.val_fraction, validation=val_eps, radius=radius)
    print(f"data: {record['episodes']} episodes, {record['hours']:.2f} h, {data.counts} "
          f"({time.perf_counter() - t0:.1f} s)", flush=True)
    score = monitor = None
    if args.select == "rollout" or args.monitor_rollout:
        from lurebot_sim.dli.training import rollout_score

        reference = val_eps if val_eps is not None else validation_stretches(eps, args.val_fraction)
        fn = rollout_score(reference, n_episodes=args.select_episodes, minutes=args.select_minutes,
                           seed=args.seed, dt=DLI_DT, radius=radius, walls=walls, selection=args.selection)
        score, monitor = (fn, None) if args.select == "rollout" else (None, fn)
        print(f"{'selecting by' if score else 'monitoring'} rollout score: {args.select_episodes} DLI-SP episodes of "
              f"{args.select_minutes:g} min against {len(reference)} validation episodes "
              f"({sum(r.duration for r in reference) / 3600:.2f} h)", flush=True)
    bar = cliflags.bar(args.epochs, "train-dli", cliflags.progress(args), "epochs", initial=done or 0)
    with bar:
        result = train(data, arch, config, checkpoint=ckpt, resume=done is not None, score=score, monitor=monitor,
                       log=lambda s: print(s, flush=True), settings=settings, on_epoch=lambda k: bar.update(1))
    # A resumed run continues bit for bit: the weights are those of the same command run in one go, recorded.
    command = cliflags.command("train-dli", drop=("--checkpoint",))
    resumed = {"resumed": f"continued from the checkpoint {ckpt} after epoch {result.resumed_after}; a resumed run is "
                          "bit-identical to the uninterrupted one, which the recorded command runs"} \
        if done is not None else {}
    provenance = {**record, "command": command, **resumed, "selected_by": args.select, "git_commit": code_version()["commit"] or "unknown", "versions": package_versions(),
                  "torch_threads": config.threads, "dataset_counts": data.counts,
                  "trained_at_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    training = {**result.summary(), "config": vars(config) if hasattr(config, "__dict__") else {},
                "wall_seconds_total": time.perf_counter() - t0, "torch": torch.__version__}
    if test_eps is not None:
        # Saved first without the score: the weights survive an interrupted scoring.
        save_weights(out, result.net, dt=DLI_DT, radius=radius, provenance=provenance, training=training,
                     walls=walls)
        print(f"saved {out}; scoring DLI-SP against the test experiments", flush=True)
        provenance["test_score"] = test_score(result.net, train=eps + (val_eps or []), test=test_eps,
                                              n_episodes=args.test_episodes, minutes=args.test_minutes, seed=args.seed,
                                              walls=walls, selection=args.selection)
        ts = provenance["test_score"]
        print(f"test experiments: DLI-SP mean H {ts['dli_sp']['mean']:.4f} ± {ts['dli_sp']['mean_se']:.4f}, "
              f"real floor (training+validation experiments vs test) {ts['real_floor']['mean']:.4f}", flush=True)
    save_weights(out, result.net, dt=DLI_DT, radius=radius, provenance=provenance, training=training, walls=walls)
    log = out.with_suffix(".json")
    log.write_text(json.dumps({"provenance": provenance, "training": training}, indent=2, sort_keys=True))
    print(f"saved {out} (best epoch {result.best_epoch}, val NLL {result.best_val_loss:.4f}, "
          + (f"rollout score {result.best_score:.4f}, " if result.best_score is not None else "") +
          f"{result.seconds:.0f} s training, {time.perf_counter() - t0:.0f} s total); log {log}", flush=True)
    return 0
