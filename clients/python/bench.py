"""Samples per second of one localize job through the client, each wire, against MAGTENSOR_URL:
    python clients/python/bench.py [--samples 100000]"""

import argparse
import os
import time

import numpy as np

from magtensor_client import Client

parser = argparse.ArgumentParser()
parser.add_argument("--samples", type=int, default=100_000)
n = parser.parse_args().samples
c = Client(os.environ.get("MAGTENSOR_URL", "http://localhost:8080"))
g = {"half_baseline_m": 0.5}
sim = c.simulate(gradiometer=g, source={"position_m": [0, 0, 0], "moment_am2": [4.5e7, 1e5, 1e6]},
                 line={"start_m": [-300, 20, 100], "end_m": [300, 20, 100], "points": 1000}, skip_estimates=True)
pos = np.resize(sim.position_m, (n, 3))
readings = np.resize(sim.readings_nt, (n, 4, 3))
runs = {
    "REST, protobuf columns": lambda: c.localize(pos, readings, gradiometer=g),
    "REST, JSON columns": lambda: c.localize(pos, readings, gradiometer=g, wire="json"),
    "gRPC stream, 10,000-sample batches": lambda: list(c.localize_stream(
        ((pos[i:i + 10_000], readings[i:i + 10_000]) for i in range(0, n, 10_000)), gradiometer=g)),
}
for name, run in runs.items():
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    best = min(times)
    print(f"{name}: {n / best:,.0f} samples/s (best of 3, {best:.2f} s)")
