"""magtensor_client: the magtensor service (magnetic tensor gradiometer: simulate, localize,
calibrate, targets) from Python, numpy arrays in and out.

    from magtensor_client import Client
    with Client("http://localhost:8080") as c:
        sim = c.simulate(gradiometer={"half_baseline_m": 0.5}, source=..., line=...)
        est = c.localize(sim.position_m, sim.readings_nt, heading_deg=sim.heading_deg,
                         gradiometer={"half_baseline_m": 0.5}, sigma_nt=0.001)
"""

from ._client import (
    GRPC_MESSAGE_LIMIT,
    Client,
    Estimates,
    MagtensorError,
    Simulation,
    StreamBatchError,
    TargetList,
    gradiometer_pb,
)
from ._xyz import read_xyz

__all__ = [
    "GRPC_MESSAGE_LIMIT",
    "Client",
    "Estimates",
    "MagtensorError",
    "Simulation",
    "StreamBatchError",
    "TargetList",
    "gradiometer_pb",
    "read_xyz",
]
__version__ = "0.1.0"
