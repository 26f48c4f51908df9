"""The build steps of ker-actor that pyproject.toml cannot declare: the gRPC stubs are
generated into the package when it is built (``build_py``), and the sdist carries a copy
of the ``.proto`` files (under ``proto/``) so that a wheel can be built from it."""

import shutil
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

# build_proto.py sits beside this file, in the repository's actor/ and in the sdist.
sys.path.insert(0, str(Path(__file__).resolve().parent))
import build_proto  # noqa: E402


class BuildPyWithStubs(build_py):
    """Generates ker_actor/_proto into the wheel's tree (into the source tree for an
    editable install, whose package is the source tree)."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            build_proto.generate()
        else:
            build_proto.generate(Path(self.build_lib) / "ker_actor" / "_proto")


class SdistWithProtos(sdist):
    """Copies the .proto files into the sdist, where build_proto finds them."""

    def make_release_tree(self, base_dir, files):
        super().make_release_tree(base_dir, files)
        src = build_proto.proto_dir()
        for p in build_proto.PROTOS:
            dst = Path(base_dir) / "proto" / p
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / p, dst)


setup(cmdclass={"build_py": BuildPyWithStubs, "sdist": SdistWithProtos})
