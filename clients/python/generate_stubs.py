"""Generate the protobuf and gRPC modules of magtensor_client from the service's proto.

    python generate_stubs.py          # write src/magtensor_client/_pb/
    python generate_stubs.py --check  # exit 1 when the committed modules differ from the proto

Needs grpcio-tools (the `dev` extra pins it). The generated modules are committed, so that
installing the package needs neither grpcio-tools nor the proto; the test suite runs --check.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
PROTO_ROOT = HERE.parent.parent / "proto"
PROTO = "magtensor/v1/magtensor.proto"
OUT = HERE / "src" / "magtensor_client" / "_pb"
FILES = ("magtensor_pb2.py", "magtensor_pb2.pyi", "magtensor_pb2_grpc.py")


def generate() -> dict[str, str]:
    """The generated modules' text by file name, imports made relative to the package."""
    import grpc_tools
    from grpc_tools import protoc

    include = pathlib.Path(grpc_tools.__file__).parent / "_proto"
    with tempfile.TemporaryDirectory() as tmp:
        rc = protoc.main(
            [
                "protoc",
                f"-I{PROTO_ROOT}",
                f"-I{include}",
                f"--python_out={tmp}",
                f"--pyi_out={tmp}",
                f"--grpc_python_out={tmp}",
                PROTO,
            ]
        )
        if rc != 0:
            sys.exit(f"protoc failed on {PROTO_ROOT / PROTO} (exit {rc})")
        out = {}
        for name in FILES:
            text = (pathlib.Path(tmp) / "magtensor" / "v1" / name).read_text()
            out[name] = text.replace(
                "from magtensor.v1 import magtensor_pb2", "from . import magtensor_pb2"
            )
        return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args()
    fresh = generate()
    if args.check:
        stale = [n for n, text in fresh.items() if not (OUT / n).exists() or (OUT / n).read_text() != text]
        if stale:
            print(f"stale: {', '.join(stale)} — run python {pathlib.Path(__file__).name}", file=sys.stderr)
            return 1
        print(f"{OUT} matches {PROTO}")
        return 0
    OUT.mkdir(parents=True, exist_ok=True)
    for name, text in fresh.items():
        (OUT / name).write_text(text)
    print(f"wrote {', '.join(fresh)} into {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
