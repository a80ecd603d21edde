"""Ships the checkout's top-level networks/ and scenarios/ inside the wheel.

The two folders stay at the top of the repository (the product card fixes the layout); a
wheel carries them as package data under sapi_sumo/shipped/, where sapi_sumo/config.py looks
when no checkout surrounds the package. Everything else is in pyproject.toml. Copied: every
file of scenarios/ (families/ and behaviour/ included) and the sources of each shipped
network (network.toml and the plain XML netconvert reads, as sumo/build.py lists them), never
what the tools build there (`*.net.xml`, stamps, PNGs, networks/families/, networks/crops/).
MANIFEST.in puts the same files into the sdist, from which `python -m build` makes the wheel.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
NETWORK_SOURCES = ("network.toml", "*.nod.xml", "*.edg.xml", "*.con.xml", "*.tll.xml")


def shipped_files(root: Path) -> list[Path]:
    """The files of networks/ and scenarios/ that the wheel carries, relative to `root`."""
    files = [root / "networks" / "README.md"]
    for folder in sorted((root / "networks").glob("*/")):
        if (folder / "network.toml").is_file():
            files += [f for pattern in NETWORK_SOURCES for f in sorted(folder.glob(pattern))]
    files += sorted(f for f in (root / "scenarios").rglob("*") if f.is_file())
    return [f.relative_to(root) for f in files if f.is_file()]


class BuildPyWithShipped(build_py):
    """build_py, then networks/ and scenarios/ copied to <build_lib>/sapi_sumo/shipped/."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads the checkout's own folders
        for rel in shipped_files(ROOT):
            target = Path(self.build_lib) / "sapi_sumo" / "shipped" / rel
            self.mkpath(str(target.parent))
            self.copy_file(str(ROOT / rel), str(target))


setup(cmdclass={"build_py": BuildPyWithShipped})
