"""Named twin presets: a calibrated set of physical parameters and closed-loop delays, with its provenance.

A preset is a TOML file in ``lurebot_sim/physics/presets/``: a ``[physics]`` table
(names of :data:`lurebot_sim.physics.PARAMETERS` and the firmware constants), a
``[link]`` table (:class:`lurebot_sim.physics.link.LinkConfig`), optionally a ``[scene]``
table (``arena``: a name of :data:`lurebot_sim.physics.scene.ARENAS`, the rig's tank) and a
``[provenance]`` table (how it was made: command, commit, seeds, the fitted values
with their uncertainty, the held-out score). An experiment file picks one with::

    [twin]
    preset = "paper2024"

and its own ``[physics]`` / ``[link]`` keys override the preset's. From Python:
``load_preset("paper2024")["physics"]`` gives ``lurebot_sim.load(**...)`` overrides.
"""

from __future__ import annotations

from pathlib import Path

PRESET_DIR = Path(__file__).with_name("presets")


class PresetError(ValueError):
    """A preset is unknown, unreadable or holds a bad value; the message names the file, table and key."""


def preset_names() -> list[str]:
    """The shipped presets (file stems)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def preset_path(name: str) -> Path:
    """The file of preset ``name`` (a shipped name or a path to a ``.toml`` file)."""
    p = Path(name)
    if p.suffix == ".toml" and p.is_file():
        return p
    path = PRESET_DIR / f"{name}.toml"
    if not path.is_file():
        raise PresetError(f"unknown twin preset {name!r}; known presets are {preset_names()} "
                          f"(or give a path to a .toml file)")
    return path


def load_preset(name: str) -> dict:
    """The preset's tables ``physics``, ``link`` and ``provenance``, validated (:class:`PresetError` if not)."""
    from lurebot_sim.physics.link import LinkConfig
    from lurebot_sim.physics.scene import read_physics_table
    from lurebot_sim.tables import TableError, read_toml

    path = preset_path(name)
    try:
        raw = read_toml(path)
    except ValueError as exc:  # not text, not TOML: named as a preset file
        raise PresetError(str(exc)) from None
    unknown = sorted(set(raw) - {"physics", "link", "scene", "provenance"})
    if unknown:
        raise PresetError(f"{path}: unknown table(s) {unknown}; a preset holds [physics], [link], [scene], "
                          f"[provenance]")
    out = {"physics": dict(raw.get("physics", {})), "link": dict(raw.get("link", {})),
           "scene": dict(raw.get("scene", {})), "provenance": dict(raw.get("provenance", {})), "path": str(path)}
    _check_scene(path, out["scene"])
    for table, check in (("physics", read_physics_table), ("link", LinkConfig.from_table)):
        try:
            check(out[table])
        except (TableError, ValueError) as exc:
            raise PresetError(f"{path}: [{table}] {exc}") from None
    return out


def _check_scene(path, scene: dict) -> None:
    """A preset's ``[scene]``: only ``arena``, a name of the scene's arenas."""
    from lurebot_sim.physics.scene import ARENAS

    unknown = sorted(set(scene) - {"arena"})
    if unknown:
        raise PresetError(f"{path}: [scene] unknown key(s) {unknown}; [scene] holds arena")
    if "arena" in scene and scene["arena"] not in ARENAS:
        raise PresetError(f"{path}: [scene] arena {scene['arena']!r} is not one of {sorted(ARENAS)}")
