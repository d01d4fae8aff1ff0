"""Where the package finds its shipped files: the MJCF model, the DLI weights and the experiment files."""

from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent


def assets_dir() -> Path:
    """The folder holding ``mjcf/`` (the model).

    Order: ``$LUREBOT_SIM_ASSETS``; the repository's ``assets/`` (source tree or
    editable install); ``lurebot_sim/_assets`` (copied there when a wheel is built).
    """
    env = os.environ.get("LUREBOT_SIM_ASSETS")
    candidates = [Path(env)] if env else []
    candidates += [_PKG.parent / "assets", _PKG / "_assets"]
    for c in candidates:
        if (c / "mjcf").is_dir():
            return c
    raise FileNotFoundError(
        "lurebot-sim cannot find its MJCF model; looked in: "
        + ", ".join(str(c / "mjcf") for c in candidates)
        + ". Set LUREBOT_SIM_ASSETS to the folder that holds mjcf/."
    )


def experiments_dir() -> Path:
    """The folder of the shipped experiment files (``plos2019_follower.toml``, ...).

    Order: ``$LUREBOT_SIM_EXPERIMENTS`` (a folder, else an error naming it); the repository's
    ``experiments/`` (source tree or editable install); ``lurebot_sim/_experiments`` (copied there when a
    wheel is built). Each of the last two counts only if it holds the 2019 rig's files (a site's other
    ``experiments`` folder does not).
    """
    env = os.environ.get("LUREBOT_SIM_EXPERIMENTS")
    if env:
        if not Path(env).is_dir():
            raise FileNotFoundError(f"LUREBOT_SIM_EXPERIMENTS={env!r} is not a folder")
        return Path(env)
    candidates = [_PKG.parent / "experiments", _PKG / "_experiments"]
    for c in candidates:
        if (c / "plos2019_despotic.toml").is_file():
            return c
    raise FileNotFoundError(
        "lurebot-sim cannot find its experiment files; looked in: " + ", ".join(str(c) for c in candidates)
        + ". Set LUREBOT_SIM_EXPERIMENTS to the folder that holds them (the repository's experiments/)."
    )


def mjcf_dir() -> Path:
    return assets_dir() / "mjcf"


def weights_dir() -> Path:
    """Shipped trained artefacts (the default DLI weights)."""
    return _PKG / "weights"


#: File name of the shipped default weights inside :func:`weights_dir`.
DEFAULT_WEIGHTS = "dli_default.safetensors"
#: Shipped weights by name: ``dli_default`` (trained on recorded pairs, what ``default`` loads) and
#: ``dli_virtual`` (trained on virtual fish pairs of the published burst-and-coast model).
SHIPPED_WEIGHTS = ("dli_default", "dli_virtual")
#: Shipped weights of the group DLI (docs/dli.md, "Groups"): the set network and the pair network of the same
#: zebrafish trials, both in the 2019 ring corridor.
GROUP_WEIGHTS = ("dli_groups", "dli_groups_pair")


def default_weights_path() -> Path:
    return weights_dir() / DEFAULT_WEIGHTS


def weights_path(weights: str | Path | None = None) -> Path:
    """The file of ``weights``: None or ``"default"`` the shipped default, a name of :data:`SHIPPED_WEIGHTS`
    the shipped file of that name, anything else a path. (Here, not in the DLI package, so that resolving a
    name does not import torch.)"""
    if weights is None or weights == "default":
        return default_weights_path()
    if isinstance(weights, str) and (weights in SHIPPED_WEIGHTS or weights in GROUP_WEIGHTS):
        return weights_dir() / f"{weights}.safetensors"
    return Path(weights)
