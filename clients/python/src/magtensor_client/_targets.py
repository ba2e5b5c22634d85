"""A target list as numpy columns, from the JSON answer or the protobuf one."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ._arrays import _float
from ._pb import magtensor_pb2 as pb


@dataclass
class TargetList:
    """A survey's target list as a table of columns (m targets, strongest first), and what it
    was made from.

    id: (m,) int; status: (m,) "ok" | "uncertain" | "inconsistent" | "unconverged"
    source_position_m, moment_am2: (m, 3), world frame; depth_below_sensors_m: (m,) below the
        mean sensor height of the target's window (positive down); depth_below_ground_m and
        its _std (NaN without sensor_height_m)
    moment_magnitude_am2, moment_inclination_deg (below the horizontal),
        moment_declination_deg (clockwise from north), remanence_angle_deg (to the ambient
        field), sphere_radius_m (the steel sphere the ambient field would magnetise to the
        moment: an estimate): (m,) each with its _std; ambient_field_nt: (m, 3)
    easting_m, northing_m (in summary["crs"]) with easting_std_m, northing_std_m, and lat_deg,
        lon_deg (WGS 84): (m,), NaN unless the request's crs was not local
    position_std_m, moment_std_am2: (m, 3); position_covariance_m2: (m, 3, 3); NaN where a
        standard error is not determined
    snr: (m,) the peak amplitude over the noise floor; model_snr: (m,) the fitted dipole's
    chi2, p_value: (m,) of the fit each target was part of (its group's); dof, samples,
        lines, iterations: (m,) int (dof 0 where chi2 is NaN)
    group: (m,) int, targets fitted together share a number
    own_chi2, own_p_value: (m,) over the samples each target dominates, what its status is
        judged by; own_dof, own_samples: (m,) int (own_dof 0 where own_chi2 is NaN)
    messages: id → why the status is not "ok"
    summary: {"samples", "lines", "candidates", "merged", "targets", "noise_floor_nt_per_m",
        "detect_snr", "expected_false_alarms"} and, with a lag, "lag_s" (and "lag_std_s" when
        it was estimated), with a crs, "crs" and "local_origin_deg"
    """

    id: np.ndarray
    status: np.ndarray
    source_position_m: np.ndarray
    moment_am2: np.ndarray
    depth_below_sensors_m: np.ndarray
    depth_below_ground_m: np.ndarray
    depth_below_ground_std_m: np.ndarray
    moment_magnitude_am2: np.ndarray
    moment_magnitude_std_am2: np.ndarray
    moment_inclination_deg: np.ndarray
    moment_inclination_std_deg: np.ndarray
    moment_declination_deg: np.ndarray
    moment_declination_std_deg: np.ndarray
    remanence_angle_deg: np.ndarray
    remanence_angle_std_deg: np.ndarray
    sphere_radius_m: np.ndarray
    sphere_radius_std_m: np.ndarray
    ambient_field_nt: np.ndarray
    easting_m: np.ndarray
    northing_m: np.ndarray
    easting_std_m: np.ndarray
    northing_std_m: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    position_std_m: np.ndarray
    moment_std_am2: np.ndarray
    position_covariance_m2: np.ndarray
    snr: np.ndarray
    model_snr: np.ndarray
    chi2: np.ndarray
    dof: np.ndarray
    p_value: np.ndarray
    samples: np.ndarray
    lines: np.ndarray
    iterations: np.ndarray
    group: np.ndarray
    own_chi2: np.ndarray
    own_dof: np.ndarray
    own_p_value: np.ndarray
    own_samples: np.ndarray
    messages: dict[int, str]
    summary: dict[str, Any]

    def __len__(self) -> int:
        return len(self.id)

    @property
    def ok(self) -> np.ndarray:
        """Mask of the targets whose status is "ok"."""
        return self.status == "ok"


_TARGET_STATUS = {1: "ok", 2: "uncertain", 3: "inconsistent", 4: "unconverged"}


def _targets_from_json(answer: Mapping[str, Any]) -> TargetList:
    ts = answer["targets"]
    m = len(ts)

    def vec(name: str) -> np.ndarray:
        return _float(v for t in ts for v in (t.get(name) or [np.nan] * 3)).reshape(m, 3)

    def scalar(name: str) -> np.ndarray:
        return _float(t.get(name) for t in ts)

    def diag(name: str, dtype: Any = float, part: str = "diagnostics") -> np.ndarray:
        if dtype is float:
            return _float(t[part].get(name) for t in ts)
        return np.array([t[part].get(name, 0) for t in ts], dtype=dtype)

    return TargetList(
        id=np.array([t["id"] for t in ts], dtype=int),
        status=np.array([t["status"] for t in ts], dtype=object),
        source_position_m=vec("source_position_m"),
        moment_am2=vec("moment_am2"),
        depth_below_sensors_m=scalar("depth_below_sensors_m"),
        depth_below_ground_m=scalar("depth_below_ground_m"),
        depth_below_ground_std_m=scalar("depth_below_ground_std_m"),
        moment_magnitude_am2=scalar("moment_magnitude_am2"),
        moment_magnitude_std_am2=scalar("moment_magnitude_std_am2"),
        moment_inclination_deg=scalar("moment_inclination_deg"),
        moment_inclination_std_deg=scalar("moment_inclination_std_deg"),
        moment_declination_deg=scalar("moment_declination_deg"),
        moment_declination_std_deg=scalar("moment_declination_std_deg"),
        remanence_angle_deg=scalar("remanence_angle_deg"),
        remanence_angle_std_deg=scalar("remanence_angle_std_deg"),
        sphere_radius_m=scalar("sphere_radius_m"),
        sphere_radius_std_m=scalar("sphere_radius_std_m"),
        ambient_field_nt=vec("ambient_field_nt"),
        easting_m=scalar("easting_m"),
        northing_m=scalar("northing_m"),
        easting_std_m=scalar("easting_std_m"),
        northing_std_m=scalar("northing_std_m"),
        lat_deg=scalar("lat_deg"),
        lon_deg=scalar("lon_deg"),

        position_std_m=vec("position_std_m"),
        moment_std_am2=vec("moment_std_am2"),
        position_covariance_m2=_float(
            v for t in ts for row in (t.get("position_covariance_m2") or [[np.nan] * 3] * 3) for v in row
        ).reshape(m, 3, 3),
        snr=scalar("snr"),
        model_snr=scalar("model_snr"),
        chi2=diag("chi2"),
        dof=diag("dof", int),
        p_value=diag("p_value"),
        samples=diag("samples", int),
        lines=diag("lines", int),
        iterations=diag("iterations", int),
        group=np.array([t["group"] for t in ts], dtype=int),
        own_chi2=diag("chi2", part="own"),
        own_dof=diag("dof", int, part="own"),
        own_p_value=diag("p_value", part="own"),
        own_samples=diag("samples", int, part="own"),
        messages={t["id"]: t["message"] for t in ts if t.get("message")},
        summary=dict(answer["summary"]),
    )


def _targets_from_pb(answer: pb.TargetsResponse) -> TargetList:
    ts = answer.targets
    m = len(ts)

    def vec(t: Any, name: str) -> list[float]:
        return [getattr(t, name).x, getattr(t, name).y, getattr(t, name).z] if t.HasField(name) else [np.nan] * 3

    def cov(t: Any) -> list[float]:
        rows = t.position_covariance_m2
        return [v for r in rows for v in (r.x, r.y, r.z)] if len(rows) == 3 else [np.nan] * 9

    s = answer.summary
    return TargetList(
        id=np.array([t.id for t in ts], dtype=int),
        status=np.array([_TARGET_STATUS.get(t.status, "inconsistent") for t in ts], dtype=object),
        source_position_m=_float(v for t in ts for v in vec(t, "source_position_m")).reshape(m, 3),
        moment_am2=_float(v for t in ts for v in vec(t, "moment_am2")).reshape(m, 3),
        depth_below_sensors_m=_float(t.depth_below_sensors_m for t in ts),
        depth_below_ground_m=_float(t.depth_below_ground_m if t.HasField("depth_below_ground_m") else np.nan for t in ts),
        depth_below_ground_std_m=_float(t.depth_below_ground_std_m if t.HasField("depth_below_ground_std_m") else np.nan for t in ts),
        moment_magnitude_am2=_float(t.moment_magnitude_am2 for t in ts),
        moment_magnitude_std_am2=_float(t.moment_magnitude_std_am2 if t.HasField("moment_magnitude_std_am2") else np.nan for t in ts),
        moment_inclination_deg=_float(t.moment_inclination_deg for t in ts),
        moment_inclination_std_deg=_float(t.moment_inclination_std_deg if t.HasField("moment_inclination_std_deg") else np.nan for t in ts),
        moment_declination_deg=_float(t.moment_declination_deg if t.HasField("moment_declination_deg") else np.nan for t in ts),
        moment_declination_std_deg=_float(t.moment_declination_std_deg if t.HasField("moment_declination_std_deg") else np.nan for t in ts),
        remanence_angle_deg=_float(t.remanence_angle_deg if t.HasField("remanence_angle_deg") else np.nan for t in ts),
        remanence_angle_std_deg=_float(t.remanence_angle_std_deg if t.HasField("remanence_angle_std_deg") else np.nan for t in ts),
        sphere_radius_m=_float(t.sphere_radius_m if t.HasField("sphere_radius_m") else np.nan for t in ts),
        sphere_radius_std_m=_float(t.sphere_radius_std_m if t.HasField("sphere_radius_std_m") else np.nan for t in ts),
        ambient_field_nt=_float(v for t in ts for v in vec(t, "ambient_field_nt")).reshape(m, 3),
        easting_m=_float(t.place.easting_m if t.HasField("place") else np.nan for t in ts),
        northing_m=_float(t.place.northing_m if t.HasField("place") else np.nan for t in ts),
        easting_std_m=_float(t.place.easting_std_m if t.HasField("place") and t.place.HasField("easting_std_m") else np.nan for t in ts),
        northing_std_m=_float(t.place.northing_std_m if t.HasField("place") and t.place.HasField("northing_std_m") else np.nan for t in ts),
        lat_deg=_float(t.place.lat_deg if t.HasField("place") else np.nan for t in ts),
        lon_deg=_float(t.place.lon_deg if t.HasField("place") else np.nan for t in ts),

        position_std_m=_float(v for t in ts for v in vec(t, "position_std_m")).reshape(m, 3),
        moment_std_am2=_float(v for t in ts for v in vec(t, "moment_std_am2")).reshape(m, 3),
        position_covariance_m2=_float(v for t in ts for v in cov(t)).reshape(m, 3, 3),
        snr=_float(t.snr for t in ts),
        model_snr=_float(t.model_snr for t in ts),
        chi2=_float(t.diagnostics.chi2 for t in ts),
        dof=np.array([t.diagnostics.dof for t in ts], dtype=int),
        p_value=_float(t.diagnostics.p_value if t.diagnostics.HasField("p_value") else np.nan for t in ts),
        samples=np.array([t.diagnostics.samples for t in ts], dtype=int),
        lines=np.array([t.diagnostics.lines for t in ts], dtype=int),
        iterations=np.array([t.diagnostics.iterations for t in ts], dtype=int),
        group=np.array([t.group for t in ts], dtype=int),
        own_chi2=_float(t.own.chi2 if t.own.HasField("chi2") else np.nan for t in ts),
        own_dof=np.array([t.own.dof for t in ts], dtype=int),
        own_p_value=_float(t.own.p_value if t.own.HasField("p_value") else np.nan for t in ts),
        own_samples=np.array([t.own.samples for t in ts], dtype=int),
        messages={t.id: t.message for t in ts if t.HasField("message")},
        summary={
            "samples": int(s.samples),
            "lines": int(s.lines),
            "candidates": int(s.candidates),
            "merged": int(s.merged),
            "targets": int(s.targets),
            "noise_floor_nt_per_m": s.noise_floor_nt_per_m,
            "detect_snr": s.detect_snr,
            "expected_false_alarms": s.expected_false_alarms,
            **({"lag_s": s.lag_s} if s.HasField("lag_s") else {}),
            **({"lag_std_s": s.lag_std_s} if s.HasField("lag_std_s") else {}),
            **({"crs": s.crs} if s.HasField("crs") else {}),
            **(
                {"local_origin_deg": [s.local_origin_lat_deg, s.local_origin_lon_deg]}
                if s.HasField("local_origin_lat_deg") and s.HasField("local_origin_lon_deg")
                else {}
            ),
        },
    )
