"""The magtensor service from Python: numpy in, numpy out.

REST (JSON, or protobuf columns for localize) for simulate, localize and calibrate; gRPC for
the localize stream. Units are the service's: metres, nanotesla, A·m², degrees; positions and
moments in the world frame (x east, y north, z up), readings in the gradiometer frame.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator, Mapping, Sequence
from urllib.parse import urlsplit

import numpy as np
import requests

from ._arrays import _array, _float
from ._pb import magtensor_pb2 as pb
from ._targets import TargetList, _targets_from_json, _targets_from_pb

JSON = "application/json"
PROTOBUF = "application/x-protobuf"
# gRPC messages up to 1 GiB both ways: a million-sample batch's answer is ~150 MB.
GRPC_MESSAGE_LIMIT = 1 << 30

_STATUS = {
    pb.ESTIMATE_STATUS_OK: "ok",
    pb.ESTIMATE_STATUS_SINGULAR: "singular",
    pb.ESTIMATE_STATUS_FAILED: "failed",
    pb.ESTIMATE_STATUS_UNCERTAIN: "uncertain",
    pb.ESTIMATE_STATUS_INCONSISTENT: "inconsistent",
}
_METHOD = {
    "euler": pb.METHOD_EULER,
    "nonlinear": pb.METHOD_NONLINEAR,
    "euler_window": pb.METHOD_EULER_WINDOW,
    "window": pb.METHOD_WINDOW,
}


class MagtensorError(Exception):
    """The service refused a request: an RFC 9457 problem (REST) or an INVALID_ARGUMENT /
    other status with BadRequest field violations (gRPC).

    `status` is the HTTP status (or the gRPC code's name), `title` and `detail` the problem's,
    `pointers` the JSON pointers of the offending fields, `errors` the (pointer, detail) pairs.
    """

    def __init__(self, status: int | str, title: str, detail: str, errors: Sequence[tuple[str, str]] = ()):
        self.status = status
        self.title = title
        self.detail = detail
        self.errors = list(errors)
        super().__init__(f"{status} {title}: {detail}")

    @property
    def pointers(self) -> list[str]:
        return [p for p, _ in self.errors]


class StreamBatchError(MagtensorError):
    """A batch of a localize stream was refused; the stream goes on. `first_index` is the index,
    in the stream, of the batch's first sample."""

    def __init__(self, first_index: int, title: str, detail: str, errors: Sequence[tuple[str, str]] = ()):
        self.first_index = first_index
        super().__init__("INVALID_ARGUMENT", title, detail, errors)


@dataclass
class Estimates:
    """Per-sample estimates as arrays (n samples). A value a sample does not have (no source
    for a singular sample) is NaN; the optional columns are None when the answer has none (the
    uncertainties without `sigma_nt` for Euler, `iterations` and `converged` but for nonlinear).

    status: "ok" | "uncertain" | "inconsistent" | "singular" | "failed", shape (n,)
    source_position_m, moment_am2: (n, 3), world frame
    range_m, tensor_condition_number, residual_rms_nt, sigma_nt: (n,)
    position_std_m, moment_std_am2: (n, 3); position_covariance_m2: (n, 3, 3)
    iterations, sigma_dof: (n,) int; converged: (n,) bool (nonlinear only)
    window_samples, window_first: (n,) int; background_nt, background_std_nt, drift_nt_per_s,
    drift_std_nt_per_s: (n, 3) (window methods)
    chi2, p_value: (n,), NaN where there is none; dof: (n,) int, 0 where there is none (the
    fits, nonlinear and window, with a noise model)
    messages: sample index → diagnostic message
    joint: the joint fit's answer (a dict of arrays) when the request asked for one
    noise_estimate: without a noise model, σ pooled over the estimates that estimated it from
        their residuals: {"sigma_nt": float, "dof": int, "estimates": int}, else None
    warnings: what the job noticed of its input that its estimates cannot say (e.g. readings
        that hold an Earth-sized field under background "none"); empty when nothing
    """

    status: np.ndarray
    source_position_m: np.ndarray
    moment_am2: np.ndarray
    range_m: np.ndarray
    tensor_condition_number: np.ndarray
    residual_rms_nt: np.ndarray
    position_std_m: np.ndarray | None = None
    moment_std_am2: np.ndarray | None = None
    position_covariance_m2: np.ndarray | None = None
    sigma_nt: np.ndarray | None = None
    sigma_dof: np.ndarray | None = None
    iterations: np.ndarray | None = None
    converged: np.ndarray | None = None
    window_samples: np.ndarray | None = None
    window_first: np.ndarray | None = None
    background_nt: np.ndarray | None = None
    background_std_nt: np.ndarray | None = None
    drift_nt_per_s: np.ndarray | None = None
    drift_std_nt_per_s: np.ndarray | None = None
    chi2: np.ndarray | None = None
    dof: np.ndarray | None = None
    p_value: np.ndarray | None = None
    messages: dict[int, str] = field(default_factory=dict)
    joint: dict[str, Any] | None = None
    noise_estimate: dict[str, Any] | None = None
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.status)

    @property
    def ok(self) -> np.ndarray:
        """Mask of the samples whose status is "ok"."""
        return self.status == "ok"


@dataclass
class Simulation:
    """A simulated survey as arrays (n stations), and the service's JSON answer in `raw`.

    position_m: (n, 3) gradiometer centres; heading_deg: (n,); attitude_deg: (n, 3) or None
    (with an attitude error: the reported attitude; true_attitude_deg (n, 3) the truth)
    line: (n,) int line ids (`lines`) or None; time_s: (n,) (`speed_m_s`) or None
    readings_nt: (n, 4, 3) raw readings, sensor k's in its own frame
    tensor_nt_per_m: (n, 3, 3) Eq 4's tensor from the readings; field_nt: (n, 3) their mean
    estimates: the request's method (default Euler) on the readings with the nominal instrument
    (None with skip_estimates)
    location_error_m, moment_error_am2: (n,) against the (nearest) true source
    predicted_location_error_m: (n,) what the instrument's offsets and response predict
    summary: the service's summary (dict) or None
    """

    position_m: np.ndarray
    heading_deg: np.ndarray
    attitude_deg: np.ndarray | None
    readings_nt: np.ndarray
    tensor_nt_per_m: np.ndarray
    field_nt: np.ndarray
    estimates: Estimates | None
    location_error_m: np.ndarray | None
    moment_error_am2: np.ndarray | None
    predicted_location_error_m: np.ndarray | None
    summary: dict[str, Any] | None
    raw: dict[str, Any]
    true_attitude_deg: np.ndarray | None = None
    line: np.ndarray | None = None
    time_s: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.position_m)


def _samples(position_m: Any, readings_nt: Any, heading_deg: Any, attitude_deg: Any) -> tuple:
    """Check and shape the sample arrays: positions (n, 3), readings (n, 4, 3) or (n, 12),
    heading (n,) or a scalar, or attitude (n, 3). A ValueError names the argument whose shape
    is wrong; nothing is transposed or guessed."""
    pos = _array("position_m", position_m, [(-1, 3)])
    n = len(pos)
    readings = _array("readings_nt", readings_nt, [(-1, 4, 3), (-1, 12)])
    if len(readings) != n:
        raise ValueError(f"readings_nt: {len(readings)} samples, position_m has {n}")
    readings = readings.reshape(n, 4, 3)
    if heading_deg is not None and attitude_deg is not None:
        raise ValueError("give heading_deg or attitude_deg, not both")
    heading = None
    if heading_deg is not None:
        h = np.asarray(heading_deg, dtype=float)
        if h.ndim == 0:
            heading = np.full(n, float(h))
        else:
            heading = _array("heading_deg", h, [(-1,)])
            if len(heading) != n:
                raise ValueError(f"heading_deg: {len(heading)} headings for {n} samples")
    attitude = None
    if attitude_deg is not None:
        attitude = _array("attitude_deg", attitude_deg, [(-1, 3)])
        if len(attitude) != n:
            raise ValueError(f"attitude_deg: {len(attitude)} attitudes for {n} samples")
    return pos, readings, heading, attitude


def _columns_json(pos, readings, heading, attitude) -> dict[str, Any]:
    cols: dict[str, Any] = {"position_m": pos.ravel().tolist(), "readings_nt": readings.ravel().tolist()}
    if attitude is not None:
        cols["attitude_deg"] = attitude.ravel().tolist()
    elif heading is not None:
        cols["heading_deg"] = np.ascontiguousarray(heading).tolist()
    return cols


def _columns_pb(pos, readings, heading, attitude) -> pb.SampleColumns:
    cols = pb.SampleColumns()
    cols.position_m.extend(pos.ravel())
    cols.readings_nt.extend(readings.ravel())
    if attitude is not None:
        cols.attitude_deg.extend(attitude.ravel())
    elif heading is not None:
        cols.heading_deg.extend(np.ascontiguousarray(heading))
    return cols


def _vec3(v: Any) -> pb.Vec3:
    x, y, z = (float(c) for c in np.asarray(v, dtype=float).reshape(3))
    return pb.Vec3(x=x, y=y, z=z)


_BACKGROUND_MODE = {"none": 1, "known": 2, "estimate": 3}
_DRIFT = {"constant": 1, "linear": 2}


def _background_json(background: str | Mapping[str, Any] | None) -> dict[str, Any] | None:
    """`background` as its JSON object: "none", "estimate", or a mapping with `mode` (and
    `field_nt`, `sigma_nt`, `drift`) as the service takes it."""
    if background is None:
        return None
    if isinstance(background, str):
        if background not in ("none", "estimate"):
            raise ValueError(f"background must be 'none', 'estimate' or a mapping, got {background!r}")
        return {"mode": background}
    out = dict(background)
    if "field_nt" in out:
        out["field_nt"] = _array("background.field_nt", out["field_nt"], [(3,)]).tolist()
    return out


def _background_pb(background: dict[str, Any]) -> pb.Background:
    mode = background.get("mode")
    if mode not in _BACKGROUND_MODE:
        raise ValueError(f"background mode must be none, known or estimate, got {mode!r}")
    msg = pb.Background(mode=_BACKGROUND_MODE[mode])
    if "field_nt" in background:
        msg.field_nt.CopyFrom(_vec3(background["field_nt"]))
    if background.get("sigma_nt") is not None:
        msg.sigma_nt = float(background["sigma_nt"])
    if background.get("drift") is not None:
        msg.drift = _DRIFT[background["drift"]]
    return msg


def _lag_pb(lag: Mapping[str, Any]) -> pb.Lag:
    """A `lag` dict as its message; a mode the service does not know is sent as unspecified,
    which it refuses naming the field."""
    modes = {"none": pb.LAG_MODE_NONE, "known": pb.LAG_MODE_KNOWN, "estimate": pb.LAG_MODE_ESTIMATE}
    msg = pb.Lag(mode=modes.get(lag.get("mode"), pb.LAG_MODE_UNSPECIFIED))
    if lag.get("lag_s") is not None:
        msg.lag_s = float(lag["lag_s"])
    return msg


def _noise_pb(noise: Mapping[str, Any]) -> pb.NoiseModel:
    msg = pb.NoiseModel(sigma_nt=float(noise["sigma_nt"]))
    for name in ("sigma_common_nt", "attitude_sigma_deg", "position_correlation_s", "heading_bias_sigma_deg"):
        if noise.get(name) is not None:
            setattr(msg, name, float(noise[name]))
    if noise.get("position_sigma_m") is not None:
        e, n, u = (float(v) for v in noise["position_sigma_m"])
        msg.position_sigma_m.CopyFrom(pb.Vec3(x=e, y=n, z=u))
    return msg


def _set_options(
    msg: Any,
    background: dict[str, Any] | None,
    background_nt: Any,
    noise: Mapping[str, Any] | None,
    sigma_nt: float | None,
    max_relative_error: float | None,
    min_p_value: float | None = None,
) -> None:
    """The options a LocalizeRequest and a StreamConfig share, set where given."""
    if background is not None:
        msg.background.CopyFrom(_background_pb(background))
    if background_nt is not None:
        msg.background_nt.CopyFrom(_vec3(background_nt))
    if noise is not None:
        msg.noise.CopyFrom(_noise_pb(noise))
    if sigma_nt is not None:
        msg.sigma_nt = float(sigma_nt)
    if max_relative_error is not None:
        msg.max_relative_error = float(max_relative_error)
    if min_p_value is not None:
        msg.min_p_value = float(min_p_value)


def gradiometer_pb(g: Mapping[str, Any]) -> pb.Gradiometer:
    """The JSON gradiometer object (`half_baseline_m`, optional `sensor_offsets_m` 4×3,
    `sensor_gains` 4×3×3, `sensor_biases_nt` 4×3, `gains_frame` "gradiometer" or "sensor_1") as
    its protobuf message."""
    unknown = set(g) - {"half_baseline_m", "sensor_offsets_m", "sensor_gains", "sensor_biases_nt", "gains_frame"}
    if unknown:
        raise ValueError(f"gradiometer: unknown field(s) {sorted(unknown)}")
    msg = pb.Gradiometer(half_baseline_m=float(g["half_baseline_m"]))
    for v in g.get("sensor_offsets_m") or []:
        msg.sensor_offsets_m.append(_vec3(v))
    for m in g.get("sensor_gains") or []:
        msg.sensor_gains.append(pb.Matrix3(rows=[_vec3(r) for r in np.asarray(m, dtype=float).reshape(3, 3)]))
    for v in g.get("sensor_biases_nt") or []:
        msg.sensor_biases_nt.append(_vec3(v))
    frame = g.get("gains_frame")
    if frame is not None:
        frames = {"gradiometer": pb.GAINS_FRAME_GRADIOMETER, "sensor_1": pb.GAINS_FRAME_SENSOR_1}
        if frame not in frames:
            raise ValueError(f"gradiometer.gains_frame must be 'gradiometer' or 'sensor_1', got {frame!r}")
        msg.gains_frame = frames[frame]
    return msg


def _estimates_from_json(cols: Mapping[str, Any]) -> Estimates:
    n = len(cols["status"])

    def opt(name: str, shape: tuple[int, ...]) -> np.ndarray | None:
        values = cols.get(name)
        if values is None:
            return None
        return _float(values).reshape((n, *shape))

    def opt_int(name: str) -> np.ndarray | None:
        values = cols.get(name)
        if values is None:
            return None
        return np.array(values, dtype=np.int64)

    return Estimates(
        status=np.array(cols["status"], dtype=object).astype(str),
        source_position_m=_float(cols["source_position_m"]).reshape(n, 3),
        moment_am2=_float(cols["moment_am2"]).reshape(n, 3),
        range_m=_float(cols["range_m"]),
        tensor_condition_number=_float(cols["tensor_condition_number"]),
        residual_rms_nt=_float(cols["residual_rms_nt"]),
        position_std_m=opt("position_std_m", (3,)),
        moment_std_am2=opt("moment_std_am2", (3,)),
        position_covariance_m2=opt("position_covariance_m2", (3, 3)),
        sigma_nt=opt("sigma_nt", ()),
        sigma_dof=opt_int("sigma_dof"),
        iterations=opt_int("iterations"),
        converged=None if cols.get("converged") is None else np.array([bool(v) for v in cols["converged"]]),
        window_samples=opt_int("window_samples"),
        window_first=opt_int("window_first"),
        background_nt=opt("background_nt", (3,)),
        background_std_nt=opt("background_std_nt", (3,)),
        drift_nt_per_s=opt("drift_nt_per_s", (3,)),
        drift_std_nt_per_s=opt("drift_std_nt_per_s", (3,)),
        chi2=opt("chi2", ()),
        dof=opt_int("dof"),
        p_value=opt("p_value", ()),
        messages={int(m["index"]): m["message"] for m in cols.get("messages") or []},
    )


def _estimates_from_pb(cols: pb.EstimateColumns, index_base: int = 0) -> Estimates:
    n = len(cols.status)

    def arr(values, shape: tuple[int, ...] = ()) -> np.ndarray | None:
        if len(values) == 0 and n > 0:
            return None
        return np.array(values, dtype=float).reshape((n, *shape))

    def ints(values) -> np.ndarray | None:
        return None if len(values) == 0 and n > 0 else np.array(values, dtype=np.int64)

    statuses = np.array([_STATUS.get(s, "failed") for s in cols.status], dtype=str)
    return Estimates(
        status=statuses,
        source_position_m=np.array(cols.source_position_m, dtype=float).reshape(n, 3),
        moment_am2=np.array(cols.moment_am2, dtype=float).reshape(n, 3),
        range_m=np.array(cols.range_m, dtype=float),
        tensor_condition_number=np.array(cols.tensor_condition_number, dtype=float),
        residual_rms_nt=np.array(cols.residual_rms_nt, dtype=float),
        position_std_m=arr(cols.position_std_m, (3,)),
        moment_std_am2=arr(cols.moment_std_am2, (3,)),
        position_covariance_m2=arr(cols.position_covariance_m2, (3, 3)),
        sigma_nt=arr(cols.sigma_nt),
        sigma_dof=ints(cols.sigma_dof),
        iterations=ints(cols.iterations),
        converged=None if len(cols.converged) == 0 and n > 0 else np.array(cols.converged, dtype=bool),
        window_samples=ints(cols.window_samples),
        window_first=ints(cols.window_first),
        background_nt=arr(cols.background_nt, (3,)),
        background_std_nt=arr(cols.background_std_nt, (3,)),
        drift_nt_per_s=arr(cols.drift_nt_per_s, (3,)),
        drift_std_nt_per_s=arr(cols.drift_std_nt_per_s, (3,)),
        chi2=arr(cols.chi2),
        dof=ints(cols.dof),
        p_value=arr(cols.p_value),
        messages={int(m.index) - index_base: m.message for m in cols.messages},
    )


def _joint_from_json(j: Mapping[str, Any] | None) -> dict[str, Any] | None:
    if j is None:
        return None
    out: dict[str, Any] = {}
    for k, v in j.items():
        out[k] = np.array(v, dtype=float) if isinstance(v, list) else v
    return out


def _problem(r: requests.Response) -> MagtensorError:
    try:
        p = r.json()
        return MagtensorError(
            r.status_code,
            p.get("title", r.reason),
            p.get("detail", ""),
            [(e.get("pointer", ""), e.get("detail", "")) for e in p.get("errors") or []],
        )
    except ValueError:
        return MagtensorError(r.status_code, r.reason or "error", r.text[:500])


def _grpc_error(err: Any) -> MagtensorError:
    """A grpc.RpcError as a MagtensorError, with the BadRequest field violations if any."""
    from google.rpc import error_details_pb2
    from grpc_status import rpc_status

    errors: list[tuple[str, str]] = []
    status = rpc_status.from_call(err)
    if status is not None:
        for detail in status.details:
            if detail.Is(error_details_pb2.BadRequest.DESCRIPTOR):
                bad = error_details_pb2.BadRequest()
                detail.Unpack(bad)
                errors += [(v.field, v.description) for v in bad.field_violations]
    message = err.details() or ""
    title, _, detail = message.partition(": ")
    return MagtensorError(err.code().name, title, detail or message, errors)


class Client:
    """A client of one magtensor server.

    url: the server's base URL, e.g. "http://localhost:8080" (REST and gRPC share the port;
    gRPC is plaintext h2c). timeout: seconds for a REST request. session: a requests.Session to
    reuse (connection pooling, proxies, auth headers).
    """

    def __init__(self, url: str = "http://localhost:8080", timeout: float = 300.0, session: requests.Session | None = None):
        self.url = url.rstrip("/")
        self.timeout = timeout
        self.session = session or requests.Session()
        parts = urlsplit(self.url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"url must be http://host:port, got {url!r}")
        port = parts.port or (443 if parts.scheme == "https" else 80)
        self.grpc_target = f"{parts.hostname}:{port}"
        self._secure = parts.scheme == "https"
        self._channel = None

    # ---- REST ------------------------------------------------------------------------------

    def _post(self, path: str, body: bytes, content_type: str, accept: str) -> requests.Response:
        r = self.session.post(
            self.url + path,
            data=body,
            headers={"content-type": content_type, "accept": accept},
            timeout=self.timeout,
        )
        if r.status_code != 200:
            raise _problem(r)
        return r

    def request(self, job: str, body: Mapping[str, Any]) -> dict[str, Any]:
        """POST a JSON request body to /v1/{job} ("simulate", "localize", "calibrate") and
        return the JSON answer as a dict: the REST API as it is, for what the helpers below do
        not cover."""
        if job not in ("simulate", "localize", "calibrate", "targets"):
            raise ValueError(f"job must be simulate, localize, calibrate or targets, got {job!r}")
        try:
            text = json.dumps(body, allow_nan=False)
        except ValueError:
            raise ValueError(
                f"{job}: the request holds NaN or infinity, which JSON cannot carry "
                "(for localize, wire='protobuf' lets the service name the sample)"
            ) from None
        return self._post(f"/v1/{job}", text.encode(), JSON, JSON).json()

    def simulate(self, **request: Any) -> Simulation:
        """Simulate a survey: the keyword arguments are the JSON request's fields
        (`gradiometer`, `source` or `sources`, `line`, `lines` or `stations`, `noise`,
        `background_nt`, `background_drift_nt_per_s`, `speed_m_s`, `method`, `background`,
        `window`, `skip_estimates`); numpy arrays are accepted wherever the JSON takes numbers."""
        answer = self.request("simulate", _jsonable(request))
        samples = answer["samples"]
        n = len(samples)
        att = [s.get("attitude_deg") for s in samples]
        true_att = [s.get("true_attitude_deg") for s in samples]

        def optional(name: str, dtype: Any) -> np.ndarray | None:
            values = [s.get(name) for s in samples]
            if all(v is None for v in values):
                return None
            return np.array(values, dtype=dtype)

        estimates = None
        if n and samples[0].get("estimate") is not None:
            estimates = _estimates_from_json(_rows_to_columns([s["estimate"] for s in samples]))

        def per(name: str) -> np.ndarray | None:
            if not n or samples[0].get("estimate") is None:
                return None
            return _float([s["estimate"].get(name) for s in samples])

        return Simulation(
            position_m=_float(v for s in samples for v in s["position_m"]).reshape(n, 3),
            heading_deg=_float(s.get("heading_deg", 0.0) for s in samples),
            attitude_deg=None if all(a is None for a in att) else _float(v for a in att for v in (a or [np.nan] * 3)).reshape(n, 3),
            readings_nt=_float(v for s in samples for r in s["readings_nt"] for v in r).reshape(n, 4, 3),
            tensor_nt_per_m=_float(v for s in samples for r in s["tensor_nt_per_m"] for v in r).reshape(n, 3, 3),
            field_nt=_float(v for s in samples for v in s["field_nt"]).reshape(n, 3),
            estimates=estimates,
            location_error_m=per("location_error_m"),
            moment_error_am2=per("moment_error_am2"),
            predicted_location_error_m=per("predicted_location_error_m"),
            summary=answer.get("summary"),
            raw=answer,
            true_attitude_deg=None if all(a is None for a in true_att) else _float(v for a in true_att for v in (a or [np.nan] * 3)).reshape(n, 3),
            line=optional("line", object),
            time_s=optional("time_s", float),
        )

    def localize(
        self,
        position_m: Any,
        readings_nt: Any,
        *,
        gradiometer: Mapping[str, Any],
        heading_deg: Any = None,
        attitude_deg: Any = None,
        method: str = "euler",
        sigma_nt: float | None = None,
        max_relative_error: float | None = None,
        joint: bool = False,
        background: str | Mapping[str, Any] | None = None,
        background_nt: Any = None,
        estimate_background: bool = False,
        noise: Mapping[str, Any] | None = None,
        line: Any = None,
        time_s: Any = None,
        window: Mapping[str, Any] | None = None,
        min_p_value: float | None = None,
        wire: str = "protobuf",
    ) -> Estimates:
        """Localise n samples: position_m (n, 3) gradiometer centres, readings_nt (n, 4, 3) raw
        readings, heading_deg (n,) or a scalar, or attitude_deg (n, 3) [roll, pitch, heading];
        neither means level, heading 0. The samples go as columns: `wire="protobuf"` (packed
        doubles, the fast form) or `"json"`; both give the same numbers.

        `background` says what the readings carry besides the anomaly — "none" (removed),
        "estimate" (with `joint`), or {"mode": "known", "field_nt": [x, y, z], "sigma_nt": s};
        `background_nt` and `estimate_background` are its shorthands. The per-sample methods
        need one of them. `noise` is the noise model {"sigma_nt", "sigma_common_nt",
        "attitude_sigma_deg"}; `sigma_nt` its shorthand.

        `method="euler_window"` (linear) and `"window"` (the nonlinear fit of the window's
        readings, with χ²) fit each sample with its neighbours along its line: `line` (n,)
        integer line ids (default: one line), `time_s` (n,) times (default: sample counts) and
        `window` {"samples": K} or {"length_m": L} (default: chosen per line). A fit whose χ²
        has a p-value below `min_p_value` (default 0.001) is "inconsistent"."""
        pos, readings, heading, attitude = _samples(position_m, readings_nt, heading_deg, attitude_deg)
        if method not in _METHOD:
            raise ValueError(f"method must be one of {sorted(_METHOD)}, got {method!r}")
        n = len(pos)
        lines = None if line is None else _array("line", line, [(n,)]).astype(float)
        times = None if time_s is None else _array("time_s", time_s, [(n,)])
        if wire == "json":
            body: dict[str, Any] = {
                "gradiometer": _jsonable(gradiometer),
                "sample_columns": _columns_json(pos, readings, heading, attitude),
                "method": method,
            }
            if lines is not None:
                body["sample_columns"]["line"] = lines.tolist()
            if times is not None:
                body["sample_columns"]["time_s"] = times.tolist()
            if window is not None:
                body["window"] = dict(window)
            bg = _background_json(background)
            if bg is not None:
                body["background"] = bg
            if noise is not None:
                body["noise"] = dict(noise)
            if joint:
                body["joint"] = True
            if estimate_background:
                body["estimate_background"] = True
            if background_nt is not None:
                body["background_nt"] = _array("background_nt", background_nt, [(3,)]).tolist()
            if sigma_nt is not None:
                body["sigma_nt"] = float(sigma_nt)
            if max_relative_error is not None:
                body["max_relative_error"] = float(max_relative_error)
            if min_p_value is not None:
                body["min_p_value"] = float(min_p_value)
            answer = self.request("localize", body)
            est = _estimates_from_json(answer["estimate_columns"])
            est.joint = _joint_from_json(answer.get("joint"))
            est.noise_estimate = answer.get("noise_estimate")
            est.warnings = list(answer.get("warnings", []))
            return est
        if wire != "protobuf":
            raise ValueError(f"wire must be protobuf or json, got {wire!r}")
        msg = pb.LocalizeRequest(
            gradiometer=gradiometer_pb(gradiometer),
            sample_columns=_columns_pb(pos, readings, heading, attitude),
            method=_METHOD[method],
            joint=joint,
            estimate_background=estimate_background,
        )
        if lines is not None:
            msg.sample_columns.line.extend(lines.tolist())
        if times is not None:
            msg.sample_columns.time_s.extend(times.tolist())
        if window is not None:
            if window.get("samples") is not None:
                msg.window.samples = int(window["samples"])
            if window.get("length_m") is not None:
                msg.window.length_m = float(window["length_m"])
        _set_options(msg, _background_json(background), background_nt, noise, sigma_nt, max_relative_error, min_p_value)
        r = self._post("/v1/localize", msg.SerializeToString(), PROTOBUF, PROTOBUF)
        answer = pb.LocalizeResponse.FromString(r.content)
        est = _estimates_from_pb(answer.estimate_columns)
        if answer.HasField("joint"):
            est.joint = _joint_from_pb(answer.joint)
        if answer.HasField("noise_estimate"):
            n = answer.noise_estimate
            est.noise_estimate = {"sigma_nt": n.sigma_nt, "dof": int(n.dof), "estimates": int(n.estimates)}
        est.warnings = list(answer.warnings)
        return est

    def targets(
        self,
        position_m: Any,
        readings_nt: Any,
        *,
        gradiometer: Mapping[str, Any],
        heading_deg: Any = None,
        attitude_deg: Any = None,
        line: Any = None,
        time_s: Any = None,
        noise: Mapping[str, Any] | None = None,
        sigma_nt: float | None = None,
        detect_snr: float | None = None,
        max_targets: int | None = None,
        min_p_value: float | None = None,
        background: str | Mapping[str, Any] | None = None,
        wire: str = "protobuf",
        false_alarms: float | None = None,
        lag: Mapping[str, Any] | None = None,
        sensor_height_m: float | None = None,
        crs: str | None = None,
    ) -> TargetList:
        """A survey's target list: the samples as `localize` takes them — position_m (n, 3),
        readings_nt (n, 4, 3), heading_deg or attitude_deg, `line` (n,) integer line ids (a
        line's samples in the order recorded; default one line) and `time_s` (n,) (a drift is
        fitted with them) — and the noise model `noise` {"sigma_nt", "sigma_common_nt",
        "attitude_sigma_deg"} (or `sigma_nt`), which detection needs: a peak is a candidate when
        the amplitude reaches `detect_snr` (default 6) times its noise floor, or (not both) the
        ratio that noise alone passes `false_alarms` times over the survey. Every target's
        window fits the background itself (`background` may only be "estimate" or
        {"mode": "estimate", "drift": "constant" | "linear"}). `lag` (needs `time_s`):
        {"mode": "none"}, {"mode": "known", "lag_s": τ} or {"mode": "estimate"} (one lag for the
        survey, in the summary with its standard error). `sensor_height_m`: the sensors' height
        above the ground, m, for each target's depth_below_ground_m. `crs`: the positions'
        coordinate reference system, "local" (default), "EPSG:4326" ([lat, lon, height]) or a
        WGS 84 UTM zone "EPSG:326zz"/"EPSG:327zz" ([easting, northing, height]); each target
        then has easting_m, northing_m and lat_deg, lon_deg. Both wires give the same numbers."""
        pos, readings, heading, attitude = _samples(position_m, readings_nt, heading_deg, attitude_deg)
        n = len(pos)
        lines = None if line is None else _array("line", line, [(n,)]).astype(float)
        times = None if time_s is None else _array("time_s", time_s, [(n,)])
        if wire == "json":
            body: dict[str, Any] = {
                "gradiometer": _jsonable(gradiometer),
                "sample_columns": _columns_json(pos, readings, heading, attitude),
            }
            if lines is not None:
                body["sample_columns"]["line"] = lines.tolist()
            if times is not None:
                body["sample_columns"]["time_s"] = times.tolist()
            bg = _background_json(background)
            if bg is not None:
                body["background"] = bg
            if noise is not None:
                body["noise"] = dict(noise)
            for name, value in (("sigma_nt", sigma_nt), ("detect_snr", detect_snr), ("min_p_value", min_p_value),
                            ("false_alarms", false_alarms), ("sensor_height_m", sensor_height_m)):
                if value is not None:
                    body[name] = float(value)
            if max_targets is not None:
                body["max_targets"] = int(max_targets)
            if lag is not None:
                body["lag"] = dict(lag)
            if crs is not None:
                body["crs"] = str(crs)
            return _targets_from_json(self.request("targets", body))
        if wire != "protobuf":
            raise ValueError(f"wire must be protobuf or json, got {wire!r}")
        msg = pb.TargetsRequest(
            gradiometer=gradiometer_pb(gradiometer),
            sample_columns=_columns_pb(pos, readings, heading, attitude),
        )
        if lines is not None:
            msg.sample_columns.line.extend(lines.tolist())
        if times is not None:
            msg.sample_columns.time_s.extend(times.tolist())
        bg = _background_json(background)
        if bg is not None:
            msg.background.CopyFrom(_background_pb(bg))
        if noise is not None:
            msg.noise.CopyFrom(_noise_pb(noise))
        for name, value in (("sigma_nt", sigma_nt), ("detect_snr", detect_snr), ("min_p_value", min_p_value),
                            ("false_alarms", false_alarms), ("sensor_height_m", sensor_height_m)):
            if value is not None:
                setattr(msg, name, float(value))
        if max_targets is not None:
            msg.max_targets = int(max_targets)
        if lag is not None:
            msg.lag.CopyFrom(_lag_pb(lag))
        if crs is not None:
            msg.crs = str(crs)
        r = self._post("/v1/targets", msg.SerializeToString(), PROTOBUF, PROTOBUF)
        return _targets_from_pb(pb.TargetsResponse.FromString(r.content))

    def calibrate(
        self,
        readings_nt: Any,
        *,
        gradiometer: Mapping[str, Any],
        heading_deg: Any = None,
        attitude_deg: Any = None,
        model: str = "exact",
        position_m: Any = None,
        source: Mapping[str, Any] | None = None,
        field_nt: Any = None,
        field_magnitude_nt: float | None = None,
        background_nt: Any = None,
        noise: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Calibrate from r rotations: readings_nt (r, 4, 3), and heading_deg (r,) or
        attitude_deg (r, 3) per rotation. `model`: "exact", "linearized" (Δh), "array" (gains
        and biases in a uniform field: `field_nt` or `field_magnitude_nt`), "offsets" (all
        twelve offsets near a known `source`), "align" (the common rotation of gains in
        sensor 1's frame, from attitudes in a known `field_nt`). `noise` (as localize's) weights
        any model's fit and gives its chi2. The answer is the service's, arrays as numpy; its
        "gradiometer" (a dict) goes straight into localize."""
        readings = _array("readings_nt", readings_nt, [(-1, 4, 3), (-1, 12)]).reshape(-1, 4, 3)
        r = len(readings)
        if r == 0:
            raise ValueError("readings_nt: no rotations")
        if heading_deg is not None and attitude_deg is not None:
            raise ValueError("give heading_deg or attitude_deg, not both")
        # The rotations' angles, checked as a localize job's samples are (r positions of 0).
        _, _, headings, attitudes = _samples(np.zeros((r, 3)), readings, heading_deg, attitude_deg)
        rotations = []
        for i in range(r):
            rot: dict[str, Any] = {"readings_nt": readings[i].tolist()}
            if attitudes is not None:
                rot["attitude_deg"] = attitudes[i].tolist()
            elif headings is not None:
                rot["heading_deg"] = float(headings[i])
            rotations.append(rot)
        body: dict[str, Any] = {"gradiometer": _jsonable(gradiometer), "rotations": rotations, "model": model}
        for name, value in (("position_m", position_m), ("field_nt", field_nt), ("background_nt", background_nt)):
            if value is not None:
                body[name] = _array(name, value, [(3,)]).tolist()
        if source is not None:
            body["source"] = _jsonable(source)
        if field_magnitude_nt is not None:
            body["field_magnitude_nt"] = float(field_magnitude_nt)
        if noise is not None:
            body["noise"] = _jsonable(noise)
        answer = self.request("calibrate", body)
        out: dict[str, Any] = {}
        for k, v in answer.items():
            if k in ("gradiometer", "source", "undetermined_directions"):
                out[k] = v
            elif isinstance(v, list):
                out[k] = np.array(v, dtype=float)
            else:
                out[k] = v
        return out

    # ---- gRPC ------------------------------------------------------------------------------

    def _grpc_channel(self):
        import grpc

        if self._channel is None:
            options = [
                ("grpc.max_receive_message_length", GRPC_MESSAGE_LIMIT),
                ("grpc.max_send_message_length", GRPC_MESSAGE_LIMIT),
            ]
            if self._secure:
                self._channel = grpc.secure_channel(self.grpc_target, grpc.ssl_channel_credentials(), options=options)
            else:
                self._channel = grpc.insecure_channel(self.grpc_target, options=options)
        return self._channel

    def localize_stream(
        self,
        batches: Iterable[tuple[Any, ...] | Mapping[str, Any]],
        *,
        gradiometer: Mapping[str, Any],
        method: str = "euler",
        sigma_nt: float | None = None,
        max_relative_error: float | None = None,
        background: str | Mapping[str, Any] | None = None,
        background_nt: Any = None,
        noise: Mapping[str, Any] | None = None,
        min_p_value: float | None = None,
    ) -> Iterator[Estimates]:
        """Localise batches as they come, over gRPC's LocalizeStream: a generator of one
        Estimates per batch, in order. Each batch is (position_m, readings_nt),
        (position_m, readings_nt, heading_deg) or a dict with those keys (or attitude_deg).
        `background` ("none" or a known field, as in `localize`; a stream has no joint fit),
        `background_nt`, `noise` and `sigma_nt` are as in `localize`.
        A refused batch raises StreamBatchError (with its first_index); a refused stream
        (bad config, the server at capacity) raises MagtensorError."""
        import grpc

        from ._pb import magtensor_pb2_grpc

        if method not in _METHOD:
            raise ValueError(f"method must be euler or nonlinear, got {method!r}")
        config = pb.StreamConfig(gradiometer=gradiometer_pb(gradiometer), method=_METHOD[method])
        _set_options(config, _background_json(background), background_nt, noise, sigma_nt, max_relative_error, min_p_value)

        def requests_() -> Iterator[pb.LocalizeStreamRequest]:
            yield pb.LocalizeStreamRequest(config=config)
            for b in batches:
                if isinstance(b, Mapping):
                    parts = _samples(b["position_m"], b["readings_nt"], b.get("heading_deg"), b.get("attitude_deg"))
                else:
                    parts = _samples(b[0], b[1], b[2] if len(b) > 2 else None, None)
                yield pb.LocalizeStreamRequest(batch=pb.SampleBatch(columns=_columns_pb(*parts)))

        stub = magtensor_pb2_grpc.MagtensorServiceStub(self._grpc_channel())
        try:
            for answer in stub.LocalizeStream(requests_()):
                if answer.HasField("error"):
                    e = answer.error
                    raise StreamBatchError(
                        answer.first_index, e.title, e.detail, [(v.pointer, v.detail) for v in e.field_violations]
                    )
                yield _estimates_from_pb(answer.estimate_columns, index_base=answer.first_index)
        except grpc.RpcError as err:
            raise _grpc_error(err) from None

    def close(self) -> None:
        """Close the HTTP session and the gRPC channel."""
        self.session.close()
        if self._channel is not None:
            self._channel.close()
            self._channel = None

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _joint_from_pb(j: pb.JointFit) -> dict[str, Any]:
    v = lambda m: np.array([m.x, m.y, m.z])  # noqa: E731
    out: dict[str, Any] = {
        "status": _STATUS.get(j.status, "failed"),
        "source_position_m": v(j.source_position_m),
        "moment_am2": v(j.moment_am2),
        "position_std_m": v(j.position_std_m),
        "moment_std_am2": v(j.moment_std_am2),
        "residual_rms_nt": j.residual_rms_nt,
        "iterations": j.iterations,
        "converged": j.converged,
        "position_covariance_m2": np.array([[r.x, r.y, r.z] for r in j.position_covariance_m2]),
    }
    if j.HasField("background_nt"):
        out["background_nt"] = v(j.background_nt)
        out["background_std_nt"] = v(j.background_std_nt)
    if j.HasField("sigma_nt"):
        out["sigma_nt"] = j.sigma_nt
    if j.HasField("sigma_dof"):
        out["sigma_dof"] = j.sigma_dof
    for name in ("chi2", "dof", "p_value", "message"):
        if j.HasField(name):
            out[name] = getattr(j, name)
    return out


def _rows_to_columns(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """simulate's per-sample estimate objects as the columns that localize answers."""
    diag = [r.get("diagnostics") or {} for r in rows]
    windows = [r.get("window") or {} for r in rows]
    nan3 = [None] * 3

    def window_flat(name: str) -> list | None:
        if all(w.get(name) is None for w in windows):
            return None
        return [v for w in windows for v in (w.get(name) or nan3)]

    def flat(name: str) -> list | None:
        if all(r.get(name) is None for r in rows):
            return None
        out: list = []
        for r in rows:
            value = r.get(name)
            if value is None:
                out += nan3 * (3 if name == "position_covariance_m2" else 1)
            elif name == "position_covariance_m2":
                out += [c for row in value for c in row]
            else:
                out += value
        return out

    def scalar(source: Sequence[Mapping[str, Any]], name: str) -> list | None:
        if all(s.get(name) is None for s in source):
            return None
        return [s.get(name) for s in source]

    return {
        "status": [r["status"] for r in rows],
        "source_position_m": flat("source_position_m") or [],
        "moment_am2": flat("moment_am2") or [],
        "range_m": [r.get("range_m") for r in rows],
        "tensor_condition_number": [d.get("tensor_condition_number") for d in diag],
        "residual_rms_nt": [d.get("residual_rms_nt") for d in diag],
        "position_std_m": flat("position_std_m"),
        "moment_std_am2": flat("moment_std_am2"),
        "position_covariance_m2": flat("position_covariance_m2"),
        "sigma_nt": scalar(diag, "sigma_nt"),
        "sigma_dof": scalar(diag, "sigma_dof"),
        "iterations": scalar(diag, "iterations"),
        "converged": scalar(diag, "converged"),
        "chi2": scalar(diag, "chi2"),
        "dof": scalar(diag, "dof"),
        "p_value": scalar(diag, "p_value"),
        "window_samples": scalar(windows, "samples"),
        "window_first": scalar(windows, "first"),
        "background_nt": window_flat("background_nt"),
        "background_std_nt": window_flat("background_std_nt"),
        "drift_nt_per_s": window_flat("drift_nt_per_s"),
        "drift_std_nt_per_s": window_flat("drift_std_nt_per_s"),
        "messages": [{"index": i, "message": d["message"]} for i, d in enumerate(diag) if d.get("message")],
    }


def _jsonable(value: Any) -> Any:
    """numpy arrays and scalars inside a request as JSON's lists and numbers."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value
