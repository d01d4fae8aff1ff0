"""What code produced a result: the package version and the git commit of the checkout."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

from lurebot_sim._version import __version__


def code_version() -> dict[str, Any]:
    """The package version and, in a git checkout, the commit (``+dirty`` with uncommitted changes)."""
    out: dict[str, Any] = {"lurebot_sim": __version__, "commit": None}
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5)
        if head.returncode == 0:
            out["commit"] = head.stdout.strip()
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no",
                                    "--", "lurebot_sim"], capture_output=True, text=True, timeout=5)
            if dirty.returncode == 0 and dirty.stdout.strip():
                out["commit"] += "+dirty"
    except (OSError, subprocess.SubprocessError):
        pass
    return out
