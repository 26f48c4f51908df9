"""Generates ker_actor's gRPC stubs from the ``.proto`` files, the one source of truth.

The stubs are made when the package is built (``setup.py``'s build step, which calls
:func:`generate`) and, for the repository's editable install, by ``scripts/setup-venv.sh``
(``python actor/build_proto.py``) into the source tree's ``ker_actor/_proto/``. protoc's
modules import each other absolutely (``from ker.v1 import replay_pb2``); here they are
rewritten to relative imports, so the stubs live inside ``ker_actor`` and nothing is put on
``sys.path``. ``STAMP`` beside them holds the sha256 of the ``.proto`` files they were made
from (``actor/tests/test_package.py`` fails when it is stale against ``proto/``).

Needs grpcio-tools (a build dependency only) to generate, nothing but the standard library
to import: ``digest`` and ``proto_dir`` are what the tests use.
"""

from __future__ import annotations

import argparse
import hashlib
import re
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
# The stubs of an editable install (the repository's venv).
OUT = HERE / "ker_actor" / "_proto"
PROTOS = ("ker/v1/replay.proto", "ker/v1/policy.proto")
_ABSOLUTE_IMPORT = re.compile(r"^(from|import)\s+ker\b", re.M)


def proto_dir() -> Path:
    """``actor/proto`` inside an sdist (which carries a copy), else the repository's ``proto/``."""
    for d in (HERE / "proto", HERE.parent / "proto"):
        if all((d / p).is_file() for p in PROTOS):
            return d
    raise FileNotFoundError(
        f"no {', '.join(PROTOS)} under {HERE / 'proto'} or {HERE.parent / 'proto'}: build the "
        "package from the repository's actor/ folder or from its sdist"
    )


def digest(src: Path) -> str:
    """The sha256 of the .proto files (names and contents) that the stubs are made from."""
    h = hashlib.sha256()
    for p in PROTOS:
        h.update(p.encode() + b"\0" + (src / p).read_bytes())
    return h.hexdigest()


def relative_imports(text: str) -> str:
    """protoc's ``from ker.v1 import x`` (and ``import ker.v1.x as y``) made relative."""
    text = re.sub(r"^from ker\.v1 import ", "from . import ", text, flags=re.M)
    text = re.sub(r"^import ker\.v1\.(\w+) as ", r"from . import \1 as ", text, flags=re.M)
    left = _ABSOLUTE_IMPORT.search(text)
    if left:
        line = text[left.start() : text.find("\n", left.start())]
        raise RuntimeError(f"an absolute import of the ker package is left: {line!r}")
    return text


def generate(out: Path = OUT, src: Path | None = None) -> bool:
    """Writes the stubs into ``out`` unless its STAMP already matches the .proto files;
    returns whether it wrote them."""
    src = src or proto_dir()
    want = digest(src)
    stamp = out / "STAMP"
    if stamp.is_file() and stamp.read_text().strip() == want:
        return False
    from grpc_tools import protoc

    include = Path(protoc.__file__).parent / "_proto"
    with tempfile.TemporaryDirectory() as tmp:
        args = [
            "protoc",
            f"-I{src}",
            f"-I{include}",
            f"--python_out={tmp}",
            f"--pyi_out={tmp}",
            f"--grpc_python_out={tmp}",
        ]
        if protoc.main(args + [str(src / p) for p in PROTOS]) != 0:
            raise RuntimeError(f"protoc failed on {PROTOS} in {src}")
        out.mkdir(parents=True, exist_ok=True)
        for f in sorted((Path(tmp) / "ker" / "v1").iterdir()):
            (out / f.name).write_text(relative_imports(f.read_text()))
    (out / "__init__.py").write_text(
        f'"""gRPC stubs generated from {", ".join(PROTOS)} by actor/build_proto.py; '
        'do not edit."""\n'
    )
    # Last, so that an interrupted run is redone.
    stamp.write_text(want + "\n")
    return True


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=OUT, help="where the stubs go")
    a = p.parse_args()
    wrote = generate(a.out)
    print(f"stubs {'generated' if wrote else 'up to date'} in {a.out}")


if __name__ == "__main__":
    main()
