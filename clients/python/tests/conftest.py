"""The server the tests talk to: MAGTENSOR_URL when set, otherwise the repository's release
binary (MAGTENSOR_BIN, default ../../target/release/magtensor) started on a free loopback port."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import threading
import time

import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def server_url():
    if os.environ.get("MAGTENSOR_URL"):
        yield os.environ["MAGTENSOR_URL"].rstrip("/")
        return
    binary = pathlib.Path(os.environ.get("MAGTENSOR_BIN", REPO / "target" / "release" / "magtensor"))
    if not binary.exists():
        pytest.fail(f"no server: set MAGTENSOR_URL, or build {binary} (cargo build --release)")
    proc = subprocess.Popen(
        [str(binary), "serve", "--listen", "127.0.0.1:0", "--log-format", "json", "--log", "warn,magtensor=info"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    addr = None
    deadline = time.monotonic() + 20
    assert proc.stdout is not None
    while addr is None and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        try:
            addr = json.loads(line).get("addr")
        except ValueError:
            continue
    if addr is None:
        proc.kill()
        pytest.fail("the server did not say where it listens")
    # Keep reading its log, so that a full pipe never blocks it.
    threading.Thread(target=proc.stdout.read, daemon=True).start()
    try:
        yield f"http://{addr}"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture()
def client(server_url):
    from magtensor_client import Client

    with Client(server_url) as c:
        yield c
