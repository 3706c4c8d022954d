"""Only what pyproject.toml cannot say: the wheel carries experiments.toml.

The file stays at the repository root (where it is edited and where `./experiments.toml`
is found from the checkout); building copies it into the package, so an installed safecli
finds its defaults through importlib.resources (see safecli.config.default_config_path).
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildWithExperiments(build_py):
    def run(self):
        super().run()
        source = Path(__file__).resolve().parent / "experiments.toml"
        target = Path(self.build_lib) / "safecli" / "experiments.toml"
        # An editable build copies no package files, so the folder may not exist yet (there
        # the checkout's own experiments.toml is found instead; the copy is harmless).
        self.mkpath(str(target.parent))
        self.copy_file(str(source), str(target))


setup(cmdclass={"build_py": BuildWithExperiments})
