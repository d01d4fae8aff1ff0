"""docs/cli.md, the table of every verb's flags, is what the parsers say: it is made here from
``lurebot_sim.cli.VERBS`` and each verb's ``configure``. Regenerate it after changing a verb's arguments::

    python tests/cli/test_flag_table.py --write
"""

import argparse
import sys
from pathlib import Path

from lurebot_sim import cli

TABLE = Path(__file__).resolve().parents[2] / "docs" / "cli.md"
REGENERATE = "python tests/cli/test_flag_table.py --write"

SHARED = ("--out", "--fresh", "--seed", "--workers", "--set", "--n-boot", "--no-progress")


def _walk(parser, prefix: str = ""):
    """(sub-command words, parser, action) of every argument, sub-commands' included (action None: the sub-command)."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, p in a.choices.items():
                yield f"{prefix}{name} ", p, None
                yield from _walk(p, f"{prefix}{name} ")
        elif not isinstance(a, argparse._HelpAction):
            yield prefix, parser, a


def _default(a) -> str:
    d = a.default
    if isinstance(a, (argparse._StoreTrueAction, argparse._AppendAction)) or d in (None, "", []):
        return ""
    return "`" + (" ".join(map(str, d)) if isinstance(d, (list, tuple)) else str(d)) + "`"


def _row(words: str, p, a) -> str:
    """A row of a verb's table: an argument (``--flag METAVAR`` or a positional) or a sub-command."""
    if a is None:
        return f"| `{words.strip()}` | | {p.description} |"
    mv = a.metavar if isinstance(a.metavar, str) else "{" + ",".join(a.choices) + "}" if a.choices else (
        a.dest.upper() if a.option_strings else a.dest)
    name = " ".join(a.option_strings[:1] + ([mv] if a.nargs != 0 else [])) if a.option_strings else mv
    more = " ..." if a.nargs in ("+", "*") else ""
    return f"| {'`' + words.strip() + '` ' if words else ''}`{name}`{more} | {_default(a)} | " + (
        (a.help or "").replace("|", "/").replace("<", "&lt;").replace(">", "&gt;") + " |")


def flag_table() -> str:
    """``docs/cli.md``: every verb's arguments, read from its parser."""
    lines = ["# The command line", "", "Generated from the parsers (`lurebot_sim.cli.VERBS`, each verb's `configure`); regenerate with",
             "`python tests/cli/test_flag_table.py --write` (a test compares it with the parsers).", "",
             "## Shared flags", "", "Every verb spells and means these alike (`lurebot_sim/cliflags.py`). `--out` is "
             "checked before any work: a folder holding another verb's results, a file where a folder is expected "
             "and a path that cannot be written are refused; a verb that resumes continues its own results there "
             "(their settings checked) and `--fresh` starts over; another verb refuses an earlier run's results "
             "unless `--fresh`, which replaces them. Ctrl-C exits with status 130 saying what is kept and how to "
             "continue. A simulated time beyond 1000 h (a flag, or a verb's episodes together) and a render beyond 1 h "
             "are refused before any work (`cliflags.MAX_SIMULATED_HOURS`, `MAX_RENDERED_HOURS`; `run` and `gap` "
             "estimate their runs' needs instead, docs/runner.md). A cell gives the default (`file`: the experiment file's value; `✓`: the flag is there).",
             "", "| verb | " + " | ".join(f"`{s}`" for s in SHARED) + " |", "|---" * (len(SHARED) + 1) + "|"]
    rows = {verb: list(_walk(cli.verb_parser(verb))) for verb in cli.VERBS}
    for verb, walked in rows.items():
        found = {}
        for _, p, a in walked:
            for s in (a.option_strings if a else []):
                found.setdefault(s, (p, a))
        cells = ["" if s not in found else "starts over" if s == "--fresh" and found[s][0].get_default(
            "_out").resumable else "replaces" if s == "--fresh" else _default(found[s][1]) or (
            "file" if s in ("--seed", "--workers") else "[experiment] out, else `runs/<name>`" if s == "--out"
            else "✓") for s in SHARED]
        lines.append(f"| [`{verb}`](#lurebot-sim-{verb}) | " + " | ".join(cells) + " |")
    for verb, walked in rows.items():
        lines += ["", f"## lurebot-sim {verb}", "", cli.VERBS[verb][1][0].upper() + cli.VERBS[verb][1][1:] + ".", "",
                  "| argument | default | meaning |", "|---|---|---|"]
        lines += [_row(words, p, a) for words, p, a in walked]
    return "\n".join(lines) + "\n"



def test_the_committed_flag_table_matches_the_parsers():
    assert TABLE.read_text() == flag_table(), f"docs/cli.md is not what the parsers say; regenerate it: {REGENERATE}"


def test_the_table_lists_every_verb_and_its_flags():
    text = flag_table()
    for verb in cli.VERBS:
        assert f"## lurebot-sim {verb}\n" in text and f"[`{verb}`](#lurebot-sim-{verb})" in text
        for _, _, action in _walk(cli.verb_parser(verb)):
            for flag in (action.option_strings if action else []):
                assert f"`{flag}" in text, f"{verb} {flag}"


def test_the_table_can_fail():
    """A flag added to a verb's parser is missing from the committed table."""
    real = cli.verb_parser

    def with_extra(verb):
        p = real(verb)
        if verb == "loop":
            p.add_argument("--extra-flag", help="a flag docs/cli.md does not list")
        return p

    cli.verb_parser = with_extra
    try:
        assert "--extra-flag" in flag_table() and "--extra-flag" not in TABLE.read_text()
    finally:
        cli.verb_parser = real


def test_the_readme_lists_every_verb():
    readme = (TABLE.parents[1] / "README.md").read_text()
    missing = [v for v in cli.VERBS if f"`lurebot-sim {v}" not in readme]
    assert not missing, f"README.md's command table lacks {missing}"
    assert "docs/cli.md" in readme


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    TABLE.write_text(flag_table())
    print(f"wrote {TABLE}")
