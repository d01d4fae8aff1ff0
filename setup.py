"""Build hook: ship the top-level ``assets/`` folder inside the wheel as ``lurebot_sim/_assets``, and the
experiment files (``experiments/*.toml``, which ``calibrate-twin --rig plos2019`` reads) as ``lurebot_sim/_experiments``.

The MJCF model lives at the repository root (``assets/mjcf``) so that it reads as a
model folder of its own; an installed (non-editable) package finds it through
``lurebot_sim/_assets``. Editable installs read ``assets/`` in place.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithAssets(build_py):
    def run(self):
        super().run()
        src = Path(__file__).parent / "assets"
        dst = Path(self.build_lib) / "lurebot_sim" / "_assets"
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns("*.pyc", "__pycache__"))
        exp = Path(self.build_lib) / "lurebot_sim" / "_experiments"
        if exp.exists():
            shutil.rmtree(exp)
        exp.mkdir(parents=True)
        for f in (Path(__file__).parent / "experiments").glob("*.toml"):
            shutil.copy2(f, exp / f.name)


setup(cmdclass={"build_py": BuildPyWithAssets})
