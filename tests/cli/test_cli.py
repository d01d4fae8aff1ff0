"""The command line: every verb is wired to a module that really implements it."""

import importlib
import subprocess
import sys

import pytest

from lurebot_sim import cli


@pytest.mark.parametrize("verb", sorted(cli.VERBS))
def test_every_verb_has_an_implementation(verb):
    module = importlib.import_module(cli.VERBS[verb][0])
    assert callable(getattr(module, "configure", None)), f"{verb}: no configure(parser)"
    assert callable(getattr(module, "run", None)), f"{verb}: no run(args)"


@pytest.mark.parametrize("verb", sorted(cli.VERBS))
def test_every_verb_prints_its_help(verb):
    out = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", verb, "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"lurebot-sim {verb}" in out.stdout


def test_unknown_verb_is_refused_by_name():
    out = subprocess.run([sys.executable, "-m", "lurebot_sim.cli", "frobnicate"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "frobnicate" in out.stderr
