from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class GainsFrame(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    GAINS_FRAME_UNSPECIFIED: _ClassVar[GainsFrame]
    GAINS_FRAME_GRADIOMETER: _ClassVar[GainsFrame]
    GAINS_FRAME_SENSOR_1: _ClassVar[GainsFrame]

class EstimateStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ESTIMATE_STATUS_UNSPECIFIED: _ClassVar[EstimateStatus]
    ESTIMATE_STATUS_OK: _ClassVar[EstimateStatus]
    ESTIMATE_STATUS_SINGULAR: _ClassVar[EstimateStatus]
    ESTIMATE_STATUS_FAILED: _ClassVar[EstimateStatus]
    ESTIMATE_STATUS_UNCERTAIN: _ClassVar[EstimateStatus]
    ESTIMATE_STATUS_INCONSISTENT: _ClassVar[EstimateStatus]

class Method(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    METHOD_UNSPECIFIED: _ClassVar[Method]
    METHOD_EULER: _ClassVar[Method]
    METHOD_NONLINEAR: _ClassVar[Method]
    METHOD_EULER_WINDOW: _ClassVar[Method]
    METHOD_WINDOW: _ClassVar[Method]

class BackgroundMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    BACKGROUND_MODE_UNSPECIFIED: _ClassVar[BackgroundMode]
    BACKGROUND_MODE_NONE: _ClassVar[BackgroundMode]
    BACKGROUND_MODE_KNOWN: _ClassVar[BackgroundMode]
    BACKGROUND_MODE_ESTIMATE: _ClassVar[BackgroundMode]

class Drift(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    DRIFT_UNSPECIFIED: _ClassVar[Drift]
    DRIFT_CONSTANT: _ClassVar[Drift]
    DRIFT_LINEAR: _ClassVar[Drift]

class CalibrationModel(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    CALIBRATION_MODEL_UNSPECIFIED: _ClassVar[CalibrationModel]
    CALIBRATION_MODEL_EXACT: _ClassVar[CalibrationModel]
    CALIBRATION_MODEL_LINEARIZED: _ClassVar[CalibrationModel]
    CALIBRATION_MODEL_ARRAY: _ClassVar[CalibrationModel]
    CALIBRATION_MODEL_OFFSETS: _ClassVar[CalibrationModel]
    CALIBRATION_MODEL_ALIGN: _ClassVar[CalibrationModel]

class LagMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    LAG_MODE_UNSPECIFIED: _ClassVar[LagMode]
    LAG_MODE_NONE: _ClassVar[LagMode]
    LAG_MODE_KNOWN: _ClassVar[LagMode]
    LAG_MODE_ESTIMATE: _ClassVar[LagMode]

class TargetStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TARGET_STATUS_UNSPECIFIED: _ClassVar[TargetStatus]
    TARGET_STATUS_OK: _ClassVar[TargetStatus]
    TARGET_STATUS_UNCERTAIN: _ClassVar[TargetStatus]
    TARGET_STATUS_INCONSISTENT: _ClassVar[TargetStatus]
    TARGET_STATUS_UNCONVERGED: _ClassVar[TargetStatus]
GAINS_FRAME_UNSPECIFIED: GainsFrame
GAINS_FRAME_GRADIOMETER: GainsFrame
GAINS_FRAME_SENSOR_1: GainsFrame
ESTIMATE_STATUS_UNSPECIFIED: EstimateStatus
ESTIMATE_STATUS_OK: EstimateStatus
ESTIMATE_STATUS_SINGULAR: EstimateStatus
ESTIMATE_STATUS_FAILED: EstimateStatus
ESTIMATE_STATUS_UNCERTAIN: EstimateStatus
ESTIMATE_STATUS_INCONSISTENT: EstimateStatus
METHOD_UNSPECIFIED: Method
METHOD_EULER: Method
METHOD_NONLINEAR: Method
METHOD_EULER_WINDOW: Method
METHOD_WINDOW: Method
BACKGROUND_MODE_UNSPECIFIED: BackgroundMode
BACKGROUND_MODE_NONE: BackgroundMode
BACKGROUND_MODE_KNOWN: BackgroundMode
BACKGROUND_MODE_ESTIMATE: BackgroundMode
DRIFT_UNSPECIFIED: Drift
DRIFT_CONSTANT: Drift
DRIFT_LINEAR: Drift
CALIBRATION_MODEL_UNSPECIFIED: CalibrationModel
CALIBRATION_MODEL_EXACT: CalibrationModel
CALIBRATION_MODEL_LINEARIZED: CalibrationModel
CALIBRATION_MODEL_ARRAY: CalibrationModel
CALIBRATION_MODEL_OFFSETS: CalibrationModel
CALIBRATION_MODEL_ALIGN: CalibrationModel
LAG_MODE_UNSPECIFIED: LagMode
LAG_MODE_NONE: LagMode
LAG_MODE_KNOWN: LagMode
LAG_MODE_ESTIMATE: LagMode
TARGET_STATUS_UNSPECIFIED: TargetStatus
TARGET_STATUS_OK: TargetStatus
TARGET_STATUS_UNCERTAIN: TargetStatus
TARGET_STATUS_INCONSISTENT: TargetStatus
TARGET_STATUS_UNCONVERGED: TargetStatus

class Vec3(_message.Message):
    __slots__ = ("x", "y", "z")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    z: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ...) -> None: ...

class Matrix3(_message.Message):
    __slots__ = ("rows",)
    ROWS_FIELD_NUMBER: _ClassVar[int]
    rows: _containers.RepeatedCompositeFieldContainer[Vec3]
    def __init__(self, rows: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ...) -> None: ...

class Gradiometer(_message.Message):
    __slots__ = ("half_baseline_m", "sensor_offsets_m", "sensor_gains", "sensor_biases_nt", "gains_frame")
    HALF_BASELINE_M_FIELD_NUMBER: _ClassVar[int]
    SENSOR_OFFSETS_M_FIELD_NUMBER: _ClassVar[int]
    SENSOR_GAINS_FIELD_NUMBER: _ClassVar[int]
    SENSOR_BIASES_NT_FIELD_NUMBER: _ClassVar[int]
    GAINS_FRAME_FIELD_NUMBER: _ClassVar[int]
    half_baseline_m: float
    sensor_offsets_m: _containers.RepeatedCompositeFieldContainer[Vec3]
    sensor_gains: _containers.RepeatedCompositeFieldContainer[Matrix3]
    sensor_biases_nt: _containers.RepeatedCompositeFieldContainer[Vec3]
    gains_frame: GainsFrame
    def __init__(self, half_baseline_m: _Optional[float] = ..., sensor_offsets_m: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., sensor_gains: _Optional[_Iterable[_Union[Matrix3, _Mapping]]] = ..., sensor_biases_nt: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., gains_frame: _Optional[_Union[GainsFrame, str]] = ...) -> None: ...

class Dipole(_message.Message):
    __slots__ = ("position_m", "moment_am2")
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_AM2_FIELD_NUMBER: _ClassVar[int]
    position_m: Vec3
    moment_am2: Vec3
    def __init__(self, position_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_am2: _Optional[_Union[Vec3, _Mapping]] = ...) -> None: ...

class Sample(_message.Message):
    __slots__ = ("position_m", "heading_deg", "readings_nt", "attitude_deg", "line", "time_s")
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    HEADING_DEG_FIELD_NUMBER: _ClassVar[int]
    READINGS_NT_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    LINE_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    position_m: Vec3
    heading_deg: float
    readings_nt: _containers.RepeatedCompositeFieldContainer[Vec3]
    attitude_deg: Vec3
    line: str
    time_s: float
    def __init__(self, position_m: _Optional[_Union[Vec3, _Mapping]] = ..., heading_deg: _Optional[float] = ..., readings_nt: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., attitude_deg: _Optional[_Union[Vec3, _Mapping]] = ..., line: _Optional[str] = ..., time_s: _Optional[float] = ...) -> None: ...

class SampleList(_message.Message):
    __slots__ = ("samples",)
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    samples: _containers.RepeatedCompositeFieldContainer[Sample]
    def __init__(self, samples: _Optional[_Iterable[_Union[Sample, _Mapping]]] = ...) -> None: ...

class SampleColumns(_message.Message):
    __slots__ = ("position_m", "heading_deg", "readings_nt", "attitude_deg", "line", "time_s")
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    HEADING_DEG_FIELD_NUMBER: _ClassVar[int]
    READINGS_NT_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    LINE_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    position_m: _containers.RepeatedScalarFieldContainer[float]
    heading_deg: _containers.RepeatedScalarFieldContainer[float]
    readings_nt: _containers.RepeatedScalarFieldContainer[float]
    attitude_deg: _containers.RepeatedScalarFieldContainer[float]
    line: _containers.RepeatedScalarFieldContainer[float]
    time_s: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, position_m: _Optional[_Iterable[float]] = ..., heading_deg: _Optional[_Iterable[float]] = ..., readings_nt: _Optional[_Iterable[float]] = ..., attitude_deg: _Optional[_Iterable[float]] = ..., line: _Optional[_Iterable[float]] = ..., time_s: _Optional[_Iterable[float]] = ...) -> None: ...

class Line(_message.Message):
    __slots__ = ("start_m", "end_m", "points", "heading_deg", "attitude_deg")
    START_M_FIELD_NUMBER: _ClassVar[int]
    END_M_FIELD_NUMBER: _ClassVar[int]
    POINTS_FIELD_NUMBER: _ClassVar[int]
    HEADING_DEG_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    start_m: Vec3
    end_m: Vec3
    points: int
    heading_deg: float
    attitude_deg: Vec3
    def __init__(self, start_m: _Optional[_Union[Vec3, _Mapping]] = ..., end_m: _Optional[_Union[Vec3, _Mapping]] = ..., points: _Optional[int] = ..., heading_deg: _Optional[float] = ..., attitude_deg: _Optional[_Union[Vec3, _Mapping]] = ...) -> None: ...

class Lines(_message.Message):
    __slots__ = ("start_m", "end_m", "count", "spacing_m", "points", "heading_deg", "attitude_deg")
    START_M_FIELD_NUMBER: _ClassVar[int]
    END_M_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    SPACING_M_FIELD_NUMBER: _ClassVar[int]
    POINTS_FIELD_NUMBER: _ClassVar[int]
    HEADING_DEG_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    start_m: Vec3
    end_m: Vec3
    count: int
    spacing_m: float
    points: int
    heading_deg: float
    attitude_deg: Vec3
    def __init__(self, start_m: _Optional[_Union[Vec3, _Mapping]] = ..., end_m: _Optional[_Union[Vec3, _Mapping]] = ..., count: _Optional[int] = ..., spacing_m: _Optional[float] = ..., points: _Optional[int] = ..., heading_deg: _Optional[float] = ..., attitude_deg: _Optional[_Union[Vec3, _Mapping]] = ...) -> None: ...

class Station(_message.Message):
    __slots__ = ("position_m", "heading_deg", "attitude_deg")
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    HEADING_DEG_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    position_m: Vec3
    heading_deg: float
    attitude_deg: Vec3
    def __init__(self, position_m: _Optional[_Union[Vec3, _Mapping]] = ..., heading_deg: _Optional[float] = ..., attitude_deg: _Optional[_Union[Vec3, _Mapping]] = ...) -> None: ...

class StationList(_message.Message):
    __slots__ = ("stations",)
    STATIONS_FIELD_NUMBER: _ClassVar[int]
    stations: _containers.RepeatedCompositeFieldContainer[Station]
    def __init__(self, stations: _Optional[_Iterable[_Union[Station, _Mapping]]] = ...) -> None: ...

class Noise(_message.Message):
    __slots__ = ("sigma_nt", "seed", "sigma_common_nt", "attitude_sigma_deg", "position_sigma_m", "position_correlation_s", "heading_bias_deg", "lag_s")
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    SIGMA_COMMON_NT_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_SIGMA_DEG_FIELD_NUMBER: _ClassVar[int]
    POSITION_SIGMA_M_FIELD_NUMBER: _ClassVar[int]
    POSITION_CORRELATION_S_FIELD_NUMBER: _ClassVar[int]
    HEADING_BIAS_DEG_FIELD_NUMBER: _ClassVar[int]
    LAG_S_FIELD_NUMBER: _ClassVar[int]
    sigma_nt: float
    seed: int
    sigma_common_nt: float
    attitude_sigma_deg: float
    position_sigma_m: Vec3
    position_correlation_s: float
    heading_bias_deg: float
    lag_s: float
    def __init__(self, sigma_nt: _Optional[float] = ..., seed: _Optional[int] = ..., sigma_common_nt: _Optional[float] = ..., attitude_sigma_deg: _Optional[float] = ..., position_sigma_m: _Optional[_Union[Vec3, _Mapping]] = ..., position_correlation_s: _Optional[float] = ..., heading_bias_deg: _Optional[float] = ..., lag_s: _Optional[float] = ...) -> None: ...

class SimulateRequest(_message.Message):
    __slots__ = ("gradiometer", "source", "line", "stations", "lines", "noise", "background_nt", "skip_estimates", "sources", "background_drift_nt_per_s", "speed_m_s", "method", "background", "window")
    GRADIOMETER_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    LINE_FIELD_NUMBER: _ClassVar[int]
    STATIONS_FIELD_NUMBER: _ClassVar[int]
    LINES_FIELD_NUMBER: _ClassVar[int]
    NOISE_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_NT_FIELD_NUMBER: _ClassVar[int]
    SKIP_ESTIMATES_FIELD_NUMBER: _ClassVar[int]
    SOURCES_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_DRIFT_NT_PER_S_FIELD_NUMBER: _ClassVar[int]
    SPEED_M_S_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_FIELD_NUMBER: _ClassVar[int]
    WINDOW_FIELD_NUMBER: _ClassVar[int]
    gradiometer: Gradiometer
    source: Dipole
    line: Line
    stations: StationList
    lines: Lines
    noise: Noise
    background_nt: Vec3
    skip_estimates: bool
    sources: _containers.RepeatedCompositeFieldContainer[Dipole]
    background_drift_nt_per_s: Vec3
    speed_m_s: float
    method: Method
    background: Background
    window: Window
    def __init__(self, gradiometer: _Optional[_Union[Gradiometer, _Mapping]] = ..., source: _Optional[_Union[Dipole, _Mapping]] = ..., line: _Optional[_Union[Line, _Mapping]] = ..., stations: _Optional[_Union[StationList, _Mapping]] = ..., lines: _Optional[_Union[Lines, _Mapping]] = ..., noise: _Optional[_Union[Noise, _Mapping]] = ..., background_nt: _Optional[_Union[Vec3, _Mapping]] = ..., skip_estimates: _Optional[bool] = ..., sources: _Optional[_Iterable[_Union[Dipole, _Mapping]]] = ..., background_drift_nt_per_s: _Optional[_Union[Vec3, _Mapping]] = ..., speed_m_s: _Optional[float] = ..., method: _Optional[_Union[Method, str]] = ..., background: _Optional[_Union[Background, _Mapping]] = ..., window: _Optional[_Union[Window, _Mapping]] = ...) -> None: ...

class Diagnostics(_message.Message):
    __slots__ = ("tensor_condition_number", "residual_rms_nt", "iterations", "converged", "message", "sigma_nt", "sigma_dof", "chi2", "dof", "p_value")
    TENSOR_CONDITION_NUMBER_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_RMS_NT_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    CONVERGED_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    SIGMA_DOF_FIELD_NUMBER: _ClassVar[int]
    CHI2_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    P_VALUE_FIELD_NUMBER: _ClassVar[int]
    tensor_condition_number: float
    residual_rms_nt: float
    iterations: int
    converged: bool
    message: str
    sigma_nt: float
    sigma_dof: int
    chi2: float
    dof: int
    p_value: float
    def __init__(self, tensor_condition_number: _Optional[float] = ..., residual_rms_nt: _Optional[float] = ..., iterations: _Optional[int] = ..., converged: _Optional[bool] = ..., message: _Optional[str] = ..., sigma_nt: _Optional[float] = ..., sigma_dof: _Optional[int] = ..., chi2: _Optional[float] = ..., dof: _Optional[int] = ..., p_value: _Optional[float] = ...) -> None: ...

class Estimate(_message.Message):
    __slots__ = ("status", "source_position_m", "moment_am2", "range_m", "position_std_m", "moment_std_am2", "diagnostics", "location_error_m", "moment_error_am2", "location_error_vector_m", "moment_error_vector_am2", "position_covariance_m2", "predicted_location_error_m", "predicted_location_error_vector_m", "window")
    STATUS_FIELD_NUMBER: _ClassVar[int]
    SOURCE_POSITION_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_AM2_FIELD_NUMBER: _ClassVar[int]
    RANGE_M_FIELD_NUMBER: _ClassVar[int]
    POSITION_STD_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_STD_AM2_FIELD_NUMBER: _ClassVar[int]
    DIAGNOSTICS_FIELD_NUMBER: _ClassVar[int]
    LOCATION_ERROR_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_ERROR_AM2_FIELD_NUMBER: _ClassVar[int]
    LOCATION_ERROR_VECTOR_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_ERROR_VECTOR_AM2_FIELD_NUMBER: _ClassVar[int]
    POSITION_COVARIANCE_M2_FIELD_NUMBER: _ClassVar[int]
    PREDICTED_LOCATION_ERROR_M_FIELD_NUMBER: _ClassVar[int]
    PREDICTED_LOCATION_ERROR_VECTOR_M_FIELD_NUMBER: _ClassVar[int]
    WINDOW_FIELD_NUMBER: _ClassVar[int]
    status: EstimateStatus
    source_position_m: Vec3
    moment_am2: Vec3
    range_m: float
    position_std_m: Vec3
    moment_std_am2: Vec3
    diagnostics: Diagnostics
    location_error_m: float
    moment_error_am2: float
    location_error_vector_m: Vec3
    moment_error_vector_am2: Vec3
    position_covariance_m2: _containers.RepeatedCompositeFieldContainer[Vec3]
    predicted_location_error_m: float
    predicted_location_error_vector_m: Vec3
    window: WindowFit
    def __init__(self, status: _Optional[_Union[EstimateStatus, str]] = ..., source_position_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_am2: _Optional[_Union[Vec3, _Mapping]] = ..., range_m: _Optional[float] = ..., position_std_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_std_am2: _Optional[_Union[Vec3, _Mapping]] = ..., diagnostics: _Optional[_Union[Diagnostics, _Mapping]] = ..., location_error_m: _Optional[float] = ..., moment_error_am2: _Optional[float] = ..., location_error_vector_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_error_vector_am2: _Optional[_Union[Vec3, _Mapping]] = ..., position_covariance_m2: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., predicted_location_error_m: _Optional[float] = ..., predicted_location_error_vector_m: _Optional[_Union[Vec3, _Mapping]] = ..., window: _Optional[_Union[WindowFit, _Mapping]] = ...) -> None: ...

class WindowFit(_message.Message):
    __slots__ = ("samples", "first", "background_nt", "background_std_nt", "drift_nt_per_s", "drift_std_nt_per_s")
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    FIRST_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_NT_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_STD_NT_FIELD_NUMBER: _ClassVar[int]
    DRIFT_NT_PER_S_FIELD_NUMBER: _ClassVar[int]
    DRIFT_STD_NT_PER_S_FIELD_NUMBER: _ClassVar[int]
    samples: int
    first: int
    background_nt: Vec3
    background_std_nt: Vec3
    drift_nt_per_s: Vec3
    drift_std_nt_per_s: Vec3
    def __init__(self, samples: _Optional[int] = ..., first: _Optional[int] = ..., background_nt: _Optional[_Union[Vec3, _Mapping]] = ..., background_std_nt: _Optional[_Union[Vec3, _Mapping]] = ..., drift_nt_per_s: _Optional[_Union[Vec3, _Mapping]] = ..., drift_std_nt_per_s: _Optional[_Union[Vec3, _Mapping]] = ...) -> None: ...

class SimulatedSample(_message.Message):
    __slots__ = ("position_m", "heading_deg", "readings_nt", "tensor_nt_per_m", "field_nt", "estimate", "attitude_deg", "true_attitude_deg", "line", "time_s", "true_position_m")
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    HEADING_DEG_FIELD_NUMBER: _ClassVar[int]
    READINGS_NT_FIELD_NUMBER: _ClassVar[int]
    TENSOR_NT_PER_M_FIELD_NUMBER: _ClassVar[int]
    FIELD_NT_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    TRUE_ATTITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    LINE_FIELD_NUMBER: _ClassVar[int]
    TIME_S_FIELD_NUMBER: _ClassVar[int]
    TRUE_POSITION_M_FIELD_NUMBER: _ClassVar[int]
    position_m: Vec3
    heading_deg: float
    readings_nt: _containers.RepeatedCompositeFieldContainer[Vec3]
    tensor_nt_per_m: _containers.RepeatedCompositeFieldContainer[Vec3]
    field_nt: Vec3
    estimate: Estimate
    attitude_deg: Vec3
    true_attitude_deg: Vec3
    line: str
    time_s: float
    true_position_m: Vec3
    def __init__(self, position_m: _Optional[_Union[Vec3, _Mapping]] = ..., heading_deg: _Optional[float] = ..., readings_nt: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., tensor_nt_per_m: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., field_nt: _Optional[_Union[Vec3, _Mapping]] = ..., estimate: _Optional[_Union[Estimate, _Mapping]] = ..., attitude_deg: _Optional[_Union[Vec3, _Mapping]] = ..., true_attitude_deg: _Optional[_Union[Vec3, _Mapping]] = ..., line: _Optional[str] = ..., time_s: _Optional[float] = ..., true_position_m: _Optional[_Union[Vec3, _Mapping]] = ...) -> None: ...

class Summary(_message.Message):
    __slots__ = ("max_location_error_m", "median_location_error_m", "max_moment_error_am2", "median_moment_error_am2")
    MAX_LOCATION_ERROR_M_FIELD_NUMBER: _ClassVar[int]
    MEDIAN_LOCATION_ERROR_M_FIELD_NUMBER: _ClassVar[int]
    MAX_MOMENT_ERROR_AM2_FIELD_NUMBER: _ClassVar[int]
    MEDIAN_MOMENT_ERROR_AM2_FIELD_NUMBER: _ClassVar[int]
    max_location_error_m: float
    median_location_error_m: float
    max_moment_error_am2: float
    median_moment_error_am2: float
    def __init__(self, max_location_error_m: _Optional[float] = ..., median_location_error_m: _Optional[float] = ..., max_moment_error_am2: _Optional[float] = ..., median_moment_error_am2: _Optional[float] = ...) -> None: ...

class SimulateResponse(_message.Message):
    __slots__ = ("samples", "summary")
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    SUMMARY_FIELD_NUMBER: _ClassVar[int]
    samples: _containers.RepeatedCompositeFieldContainer[SimulatedSample]
    summary: Summary
    def __init__(self, samples: _Optional[_Iterable[_Union[SimulatedSample, _Mapping]]] = ..., summary: _Optional[_Union[Summary, _Mapping]] = ...) -> None: ...

class IndexedMessage(_message.Message):
    __slots__ = ("index", "message")
    INDEX_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    index: int
    message: str
    def __init__(self, index: _Optional[int] = ..., message: _Optional[str] = ...) -> None: ...

class EstimateColumns(_message.Message):
    __slots__ = ("status", "source_position_m", "moment_am2", "range_m", "tensor_condition_number", "residual_rms_nt", "position_std_m", "moment_std_am2", "iterations", "converged", "messages", "position_covariance_m2", "sigma_nt", "sigma_dof", "window_samples", "window_first", "background_nt", "background_std_nt", "drift_nt_per_s", "drift_std_nt_per_s", "chi2", "dof", "p_value")
    STATUS_FIELD_NUMBER: _ClassVar[int]
    SOURCE_POSITION_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_AM2_FIELD_NUMBER: _ClassVar[int]
    RANGE_M_FIELD_NUMBER: _ClassVar[int]
    TENSOR_CONDITION_NUMBER_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_RMS_NT_FIELD_NUMBER: _ClassVar[int]
    POSITION_STD_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_STD_AM2_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    CONVERGED_FIELD_NUMBER: _ClassVar[int]
    MESSAGES_FIELD_NUMBER: _ClassVar[int]
    POSITION_COVARIANCE_M2_FIELD_NUMBER: _ClassVar[int]
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    SIGMA_DOF_FIELD_NUMBER: _ClassVar[int]
    WINDOW_SAMPLES_FIELD_NUMBER: _ClassVar[int]
    WINDOW_FIRST_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_NT_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_STD_NT_FIELD_NUMBER: _ClassVar[int]
    DRIFT_NT_PER_S_FIELD_NUMBER: _ClassVar[int]
    DRIFT_STD_NT_PER_S_FIELD_NUMBER: _ClassVar[int]
    CHI2_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    P_VALUE_FIELD_NUMBER: _ClassVar[int]
    status: _containers.RepeatedScalarFieldContainer[EstimateStatus]
    source_position_m: _containers.RepeatedScalarFieldContainer[float]
    moment_am2: _containers.RepeatedScalarFieldContainer[float]
    range_m: _containers.RepeatedScalarFieldContainer[float]
    tensor_condition_number: _containers.RepeatedScalarFieldContainer[float]
    residual_rms_nt: _containers.RepeatedScalarFieldContainer[float]
    position_std_m: _containers.RepeatedScalarFieldContainer[float]
    moment_std_am2: _containers.RepeatedScalarFieldContainer[float]
    iterations: _containers.RepeatedScalarFieldContainer[int]
    converged: _containers.RepeatedScalarFieldContainer[bool]
    messages: _containers.RepeatedCompositeFieldContainer[IndexedMessage]
    position_covariance_m2: _containers.RepeatedScalarFieldContainer[float]
    sigma_nt: _containers.RepeatedScalarFieldContainer[float]
    sigma_dof: _containers.RepeatedScalarFieldContainer[int]
    window_samples: _containers.RepeatedScalarFieldContainer[int]
    window_first: _containers.RepeatedScalarFieldContainer[int]
    background_nt: _containers.RepeatedScalarFieldContainer[float]
    background_std_nt: _containers.RepeatedScalarFieldContainer[float]
    drift_nt_per_s: _containers.RepeatedScalarFieldContainer[float]
    drift_std_nt_per_s: _containers.RepeatedScalarFieldContainer[float]
    chi2: _containers.RepeatedScalarFieldContainer[float]
    dof: _containers.RepeatedScalarFieldContainer[int]
    p_value: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, status: _Optional[_Iterable[_Union[EstimateStatus, str]]] = ..., source_position_m: _Optional[_Iterable[float]] = ..., moment_am2: _Optional[_Iterable[float]] = ..., range_m: _Optional[_Iterable[float]] = ..., tensor_condition_number: _Optional[_Iterable[float]] = ..., residual_rms_nt: _Optional[_Iterable[float]] = ..., position_std_m: _Optional[_Iterable[float]] = ..., moment_std_am2: _Optional[_Iterable[float]] = ..., iterations: _Optional[_Iterable[int]] = ..., converged: _Optional[_Iterable[bool]] = ..., messages: _Optional[_Iterable[_Union[IndexedMessage, _Mapping]]] = ..., position_covariance_m2: _Optional[_Iterable[float]] = ..., sigma_nt: _Optional[_Iterable[float]] = ..., sigma_dof: _Optional[_Iterable[int]] = ..., window_samples: _Optional[_Iterable[int]] = ..., window_first: _Optional[_Iterable[int]] = ..., background_nt: _Optional[_Iterable[float]] = ..., background_std_nt: _Optional[_Iterable[float]] = ..., drift_nt_per_s: _Optional[_Iterable[float]] = ..., drift_std_nt_per_s: _Optional[_Iterable[float]] = ..., chi2: _Optional[_Iterable[float]] = ..., dof: _Optional[_Iterable[int]] = ..., p_value: _Optional[_Iterable[float]] = ...) -> None: ...

class Window(_message.Message):
    __slots__ = ("samples", "length_m")
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    samples: int
    length_m: float
    def __init__(self, samples: _Optional[int] = ..., length_m: _Optional[float] = ...) -> None: ...

class LocalizeRequest(_message.Message):
    __slots__ = ("gradiometer", "samples", "sample_columns", "method", "joint", "background_nt", "estimate_background", "sigma_nt", "max_relative_error", "background", "noise", "window", "min_p_value", "lag")
    GRADIOMETER_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    SAMPLE_COLUMNS_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_NT_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_BACKGROUND_FIELD_NUMBER: _ClassVar[int]
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    MAX_RELATIVE_ERROR_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_FIELD_NUMBER: _ClassVar[int]
    NOISE_FIELD_NUMBER: _ClassVar[int]
    WINDOW_FIELD_NUMBER: _ClassVar[int]
    MIN_P_VALUE_FIELD_NUMBER: _ClassVar[int]
    LAG_FIELD_NUMBER: _ClassVar[int]
    gradiometer: Gradiometer
    samples: SampleList
    sample_columns: SampleColumns
    method: Method
    joint: bool
    background_nt: Vec3
    estimate_background: bool
    sigma_nt: float
    max_relative_error: float
    background: Background
    noise: NoiseModel
    window: Window
    min_p_value: float
    lag: Lag
    def __init__(self, gradiometer: _Optional[_Union[Gradiometer, _Mapping]] = ..., samples: _Optional[_Union[SampleList, _Mapping]] = ..., sample_columns: _Optional[_Union[SampleColumns, _Mapping]] = ..., method: _Optional[_Union[Method, str]] = ..., joint: _Optional[bool] = ..., background_nt: _Optional[_Union[Vec3, _Mapping]] = ..., estimate_background: _Optional[bool] = ..., sigma_nt: _Optional[float] = ..., max_relative_error: _Optional[float] = ..., background: _Optional[_Union[Background, _Mapping]] = ..., noise: _Optional[_Union[NoiseModel, _Mapping]] = ..., window: _Optional[_Union[Window, _Mapping]] = ..., min_p_value: _Optional[float] = ..., lag: _Optional[_Union[Lag, _Mapping]] = ...) -> None: ...

class Background(_message.Message):
    __slots__ = ("mode", "field_nt", "sigma_nt", "drift")
    MODE_FIELD_NUMBER: _ClassVar[int]
    FIELD_NT_FIELD_NUMBER: _ClassVar[int]
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    DRIFT_FIELD_NUMBER: _ClassVar[int]
    mode: BackgroundMode
    field_nt: Vec3
    sigma_nt: float
    drift: Drift
    def __init__(self, mode: _Optional[_Union[BackgroundMode, str]] = ..., field_nt: _Optional[_Union[Vec3, _Mapping]] = ..., sigma_nt: _Optional[float] = ..., drift: _Optional[_Union[Drift, str]] = ...) -> None: ...

class NoiseModel(_message.Message):
    __slots__ = ("sigma_nt", "sigma_common_nt", "attitude_sigma_deg", "position_sigma_m", "position_correlation_s", "heading_bias_sigma_deg")
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    SIGMA_COMMON_NT_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_SIGMA_DEG_FIELD_NUMBER: _ClassVar[int]
    POSITION_SIGMA_M_FIELD_NUMBER: _ClassVar[int]
    POSITION_CORRELATION_S_FIELD_NUMBER: _ClassVar[int]
    HEADING_BIAS_SIGMA_DEG_FIELD_NUMBER: _ClassVar[int]
    sigma_nt: float
    sigma_common_nt: float
    attitude_sigma_deg: float
    position_sigma_m: Vec3
    position_correlation_s: float
    heading_bias_sigma_deg: float
    def __init__(self, sigma_nt: _Optional[float] = ..., sigma_common_nt: _Optional[float] = ..., attitude_sigma_deg: _Optional[float] = ..., position_sigma_m: _Optional[_Union[Vec3, _Mapping]] = ..., position_correlation_s: _Optional[float] = ..., heading_bias_sigma_deg: _Optional[float] = ...) -> None: ...

class JointFit(_message.Message):
    __slots__ = ("source_position_m", "moment_am2", "position_std_m", "moment_std_am2", "background_nt", "background_std_nt", "residual_rms_nt", "iterations", "converged", "position_covariance_m2", "sigma_nt", "sigma_dof", "status", "chi2", "dof", "p_value", "message")
    SOURCE_POSITION_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_AM2_FIELD_NUMBER: _ClassVar[int]
    POSITION_STD_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_STD_AM2_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_NT_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_STD_NT_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_RMS_NT_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    CONVERGED_FIELD_NUMBER: _ClassVar[int]
    POSITION_COVARIANCE_M2_FIELD_NUMBER: _ClassVar[int]
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    SIGMA_DOF_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    CHI2_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    P_VALUE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    source_position_m: Vec3
    moment_am2: Vec3
    position_std_m: Vec3
    moment_std_am2: Vec3
    background_nt: Vec3
    background_std_nt: Vec3
    residual_rms_nt: float
    iterations: int
    converged: bool
    position_covariance_m2: _containers.RepeatedCompositeFieldContainer[Vec3]
    sigma_nt: float
    sigma_dof: int
    status: EstimateStatus
    chi2: float
    dof: int
    p_value: float
    message: str
    def __init__(self, source_position_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_am2: _Optional[_Union[Vec3, _Mapping]] = ..., position_std_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_std_am2: _Optional[_Union[Vec3, _Mapping]] = ..., background_nt: _Optional[_Union[Vec3, _Mapping]] = ..., background_std_nt: _Optional[_Union[Vec3, _Mapping]] = ..., residual_rms_nt: _Optional[float] = ..., iterations: _Optional[int] = ..., converged: _Optional[bool] = ..., position_covariance_m2: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., sigma_nt: _Optional[float] = ..., sigma_dof: _Optional[int] = ..., status: _Optional[_Union[EstimateStatus, str]] = ..., chi2: _Optional[float] = ..., dof: _Optional[int] = ..., p_value: _Optional[float] = ..., message: _Optional[str] = ...) -> None: ...

class LocalizeResponse(_message.Message):
    __slots__ = ("estimates", "joint", "estimate_columns", "noise_estimate", "warnings")
    ESTIMATES_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_COLUMNS_FIELD_NUMBER: _ClassVar[int]
    NOISE_ESTIMATE_FIELD_NUMBER: _ClassVar[int]
    WARNINGS_FIELD_NUMBER: _ClassVar[int]
    estimates: _containers.RepeatedCompositeFieldContainer[Estimate]
    joint: JointFit
    estimate_columns: EstimateColumns
    noise_estimate: NoiseEstimate
    warnings: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, estimates: _Optional[_Iterable[_Union[Estimate, _Mapping]]] = ..., joint: _Optional[_Union[JointFit, _Mapping]] = ..., estimate_columns: _Optional[_Union[EstimateColumns, _Mapping]] = ..., noise_estimate: _Optional[_Union[NoiseEstimate, _Mapping]] = ..., warnings: _Optional[_Iterable[str]] = ...) -> None: ...

class NoiseEstimate(_message.Message):
    __slots__ = ("sigma_nt", "dof", "estimates")
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    ESTIMATES_FIELD_NUMBER: _ClassVar[int]
    sigma_nt: float
    dof: int
    estimates: int
    def __init__(self, sigma_nt: _Optional[float] = ..., dof: _Optional[int] = ..., estimates: _Optional[int] = ...) -> None: ...

class Rotation(_message.Message):
    __slots__ = ("heading_deg", "readings_nt", "attitude_deg")
    HEADING_DEG_FIELD_NUMBER: _ClassVar[int]
    READINGS_NT_FIELD_NUMBER: _ClassVar[int]
    ATTITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    heading_deg: float
    readings_nt: _containers.RepeatedCompositeFieldContainer[Vec3]
    attitude_deg: Vec3
    def __init__(self, heading_deg: _Optional[float] = ..., readings_nt: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., attitude_deg: _Optional[_Union[Vec3, _Mapping]] = ...) -> None: ...

class CalibrateRequest(_message.Message):
    __slots__ = ("gradiometer", "position_m", "rotations", "source", "model", "background_nt", "field_nt", "field_magnitude_nt", "noise")
    GRADIOMETER_FIELD_NUMBER: _ClassVar[int]
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    ROTATIONS_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    MODEL_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_NT_FIELD_NUMBER: _ClassVar[int]
    FIELD_NT_FIELD_NUMBER: _ClassVar[int]
    FIELD_MAGNITUDE_NT_FIELD_NUMBER: _ClassVar[int]
    NOISE_FIELD_NUMBER: _ClassVar[int]
    gradiometer: Gradiometer
    position_m: Vec3
    rotations: _containers.RepeatedCompositeFieldContainer[Rotation]
    source: Dipole
    model: CalibrationModel
    background_nt: Vec3
    field_nt: Vec3
    field_magnitude_nt: float
    noise: NoiseModel
    def __init__(self, gradiometer: _Optional[_Union[Gradiometer, _Mapping]] = ..., position_m: _Optional[_Union[Vec3, _Mapping]] = ..., rotations: _Optional[_Iterable[_Union[Rotation, _Mapping]]] = ..., source: _Optional[_Union[Dipole, _Mapping]] = ..., model: _Optional[_Union[CalibrationModel, str]] = ..., background_nt: _Optional[_Union[Vec3, _Mapping]] = ..., field_nt: _Optional[_Union[Vec3, _Mapping]] = ..., field_magnitude_nt: _Optional[float] = ..., noise: _Optional[_Union[NoiseModel, _Mapping]] = ...) -> None: ...

class CalibratedSource(_message.Message):
    __slots__ = ("position_m", "moment_am2", "position_std_m", "moment_std_am2", "position_covariance_m2")
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_AM2_FIELD_NUMBER: _ClassVar[int]
    POSITION_STD_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_STD_AM2_FIELD_NUMBER: _ClassVar[int]
    POSITION_COVARIANCE_M2_FIELD_NUMBER: _ClassVar[int]
    position_m: Vec3
    moment_am2: Vec3
    position_std_m: Vec3
    moment_std_am2: Vec3
    position_covariance_m2: _containers.RepeatedCompositeFieldContainer[Vec3]
    def __init__(self, position_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_am2: _Optional[_Union[Vec3, _Mapping]] = ..., position_std_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_std_am2: _Optional[_Union[Vec3, _Mapping]] = ..., position_covariance_m2: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ...) -> None: ...

class OffsetDirection(_message.Message):
    __slots__ = ("components",)
    COMPONENTS_FIELD_NUMBER: _ClassVar[int]
    components: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, components: _Optional[_Iterable[float]] = ...) -> None: ...

class CalibrateResponse(_message.Message):
    __slots__ = ("delta_h_m", "delta_h_std_m", "residual_rms_nt_per_m", "iterations", "converged", "model", "source", "sensor_gains", "sensor_gains_std", "sensor_biases_nt", "sensor_biases_std_nt", "sensor_offsets_m", "sensor_offsets_std_m", "rank", "undetermined_directions", "residual_rms_nt", "gradiometer", "convention", "background_held_nt", "gains_frame", "alignment_deg", "alignment_std_deg", "chi2", "dof", "p_value")
    DELTA_H_M_FIELD_NUMBER: _ClassVar[int]
    DELTA_H_STD_M_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_RMS_NT_PER_M_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    CONVERGED_FIELD_NUMBER: _ClassVar[int]
    MODEL_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    SENSOR_GAINS_FIELD_NUMBER: _ClassVar[int]
    SENSOR_GAINS_STD_FIELD_NUMBER: _ClassVar[int]
    SENSOR_BIASES_NT_FIELD_NUMBER: _ClassVar[int]
    SENSOR_BIASES_STD_NT_FIELD_NUMBER: _ClassVar[int]
    SENSOR_OFFSETS_M_FIELD_NUMBER: _ClassVar[int]
    SENSOR_OFFSETS_STD_M_FIELD_NUMBER: _ClassVar[int]
    RANK_FIELD_NUMBER: _ClassVar[int]
    UNDETERMINED_DIRECTIONS_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_RMS_NT_FIELD_NUMBER: _ClassVar[int]
    GRADIOMETER_FIELD_NUMBER: _ClassVar[int]
    CONVENTION_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_HELD_NT_FIELD_NUMBER: _ClassVar[int]
    GAINS_FRAME_FIELD_NUMBER: _ClassVar[int]
    ALIGNMENT_DEG_FIELD_NUMBER: _ClassVar[int]
    ALIGNMENT_STD_DEG_FIELD_NUMBER: _ClassVar[int]
    CHI2_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    P_VALUE_FIELD_NUMBER: _ClassVar[int]
    delta_h_m: float
    delta_h_std_m: float
    residual_rms_nt_per_m: float
    iterations: int
    converged: bool
    model: CalibrationModel
    source: CalibratedSource
    sensor_gains: _containers.RepeatedCompositeFieldContainer[Matrix3]
    sensor_gains_std: _containers.RepeatedCompositeFieldContainer[Matrix3]
    sensor_biases_nt: _containers.RepeatedCompositeFieldContainer[Vec3]
    sensor_biases_std_nt: _containers.RepeatedCompositeFieldContainer[Vec3]
    sensor_offsets_m: _containers.RepeatedCompositeFieldContainer[Vec3]
    sensor_offsets_std_m: _containers.RepeatedCompositeFieldContainer[Vec3]
    rank: int
    undetermined_directions: _containers.RepeatedCompositeFieldContainer[OffsetDirection]
    residual_rms_nt: float
    gradiometer: Gradiometer
    convention: str
    background_held_nt: Vec3
    gains_frame: GainsFrame
    alignment_deg: Vec3
    alignment_std_deg: Vec3
    chi2: float
    dof: int
    p_value: float
    def __init__(self, delta_h_m: _Optional[float] = ..., delta_h_std_m: _Optional[float] = ..., residual_rms_nt_per_m: _Optional[float] = ..., iterations: _Optional[int] = ..., converged: _Optional[bool] = ..., model: _Optional[_Union[CalibrationModel, str]] = ..., source: _Optional[_Union[CalibratedSource, _Mapping]] = ..., sensor_gains: _Optional[_Iterable[_Union[Matrix3, _Mapping]]] = ..., sensor_gains_std: _Optional[_Iterable[_Union[Matrix3, _Mapping]]] = ..., sensor_biases_nt: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., sensor_biases_std_nt: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., sensor_offsets_m: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., sensor_offsets_std_m: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., rank: _Optional[int] = ..., undetermined_directions: _Optional[_Iterable[_Union[OffsetDirection, _Mapping]]] = ..., residual_rms_nt: _Optional[float] = ..., gradiometer: _Optional[_Union[Gradiometer, _Mapping]] = ..., convention: _Optional[str] = ..., background_held_nt: _Optional[_Union[Vec3, _Mapping]] = ..., gains_frame: _Optional[_Union[GainsFrame, str]] = ..., alignment_deg: _Optional[_Union[Vec3, _Mapping]] = ..., alignment_std_deg: _Optional[_Union[Vec3, _Mapping]] = ..., chi2: _Optional[float] = ..., dof: _Optional[int] = ..., p_value: _Optional[float] = ...) -> None: ...

class StreamConfig(_message.Message):
    __slots__ = ("gradiometer", "method", "background_nt", "sigma_nt", "max_relative_error", "background", "noise", "min_p_value")
    GRADIOMETER_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_NT_FIELD_NUMBER: _ClassVar[int]
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    MAX_RELATIVE_ERROR_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_FIELD_NUMBER: _ClassVar[int]
    NOISE_FIELD_NUMBER: _ClassVar[int]
    MIN_P_VALUE_FIELD_NUMBER: _ClassVar[int]
    gradiometer: Gradiometer
    method: Method
    background_nt: Vec3
    sigma_nt: float
    max_relative_error: float
    background: Background
    noise: NoiseModel
    min_p_value: float
    def __init__(self, gradiometer: _Optional[_Union[Gradiometer, _Mapping]] = ..., method: _Optional[_Union[Method, str]] = ..., background_nt: _Optional[_Union[Vec3, _Mapping]] = ..., sigma_nt: _Optional[float] = ..., max_relative_error: _Optional[float] = ..., background: _Optional[_Union[Background, _Mapping]] = ..., noise: _Optional[_Union[NoiseModel, _Mapping]] = ..., min_p_value: _Optional[float] = ...) -> None: ...

class SampleBatch(_message.Message):
    __slots__ = ("samples", "columns")
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    COLUMNS_FIELD_NUMBER: _ClassVar[int]
    samples: SampleList
    columns: SampleColumns
    def __init__(self, samples: _Optional[_Union[SampleList, _Mapping]] = ..., columns: _Optional[_Union[SampleColumns, _Mapping]] = ...) -> None: ...

class LocalizeStreamRequest(_message.Message):
    __slots__ = ("config", "batch")
    CONFIG_FIELD_NUMBER: _ClassVar[int]
    BATCH_FIELD_NUMBER: _ClassVar[int]
    config: StreamConfig
    batch: SampleBatch
    def __init__(self, config: _Optional[_Union[StreamConfig, _Mapping]] = ..., batch: _Optional[_Union[SampleBatch, _Mapping]] = ...) -> None: ...

class FieldViolation(_message.Message):
    __slots__ = ("pointer", "detail")
    POINTER_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    pointer: str
    detail: str
    def __init__(self, pointer: _Optional[str] = ..., detail: _Optional[str] = ...) -> None: ...

class Problem(_message.Message):
    __slots__ = ("title", "detail", "field_violations")
    TITLE_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    FIELD_VIOLATIONS_FIELD_NUMBER: _ClassVar[int]
    title: str
    detail: str
    field_violations: _containers.RepeatedCompositeFieldContainer[FieldViolation]
    def __init__(self, title: _Optional[str] = ..., detail: _Optional[str] = ..., field_violations: _Optional[_Iterable[_Union[FieldViolation, _Mapping]]] = ...) -> None: ...

class LocalizeStreamResponse(_message.Message):
    __slots__ = ("first_index", "estimates", "estimate_columns", "error", "noise_estimate", "warnings")
    FIRST_INDEX_FIELD_NUMBER: _ClassVar[int]
    ESTIMATES_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_COLUMNS_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    NOISE_ESTIMATE_FIELD_NUMBER: _ClassVar[int]
    WARNINGS_FIELD_NUMBER: _ClassVar[int]
    first_index: int
    estimates: _containers.RepeatedCompositeFieldContainer[Estimate]
    estimate_columns: EstimateColumns
    error: Problem
    noise_estimate: NoiseEstimate
    warnings: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, first_index: _Optional[int] = ..., estimates: _Optional[_Iterable[_Union[Estimate, _Mapping]]] = ..., estimate_columns: _Optional[_Union[EstimateColumns, _Mapping]] = ..., error: _Optional[_Union[Problem, _Mapping]] = ..., noise_estimate: _Optional[_Union[NoiseEstimate, _Mapping]] = ..., warnings: _Optional[_Iterable[str]] = ...) -> None: ...

class TargetsRequest(_message.Message):
    __slots__ = ("gradiometer", "samples", "sample_columns", "background", "noise", "sigma_nt", "detect_snr", "max_targets", "min_p_value", "false_alarms", "lag", "sensor_height_m", "crs")
    GRADIOMETER_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    SAMPLE_COLUMNS_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_FIELD_NUMBER: _ClassVar[int]
    NOISE_FIELD_NUMBER: _ClassVar[int]
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    DETECT_SNR_FIELD_NUMBER: _ClassVar[int]
    MAX_TARGETS_FIELD_NUMBER: _ClassVar[int]
    MIN_P_VALUE_FIELD_NUMBER: _ClassVar[int]
    FALSE_ALARMS_FIELD_NUMBER: _ClassVar[int]
    LAG_FIELD_NUMBER: _ClassVar[int]
    SENSOR_HEIGHT_M_FIELD_NUMBER: _ClassVar[int]
    CRS_FIELD_NUMBER: _ClassVar[int]
    gradiometer: Gradiometer
    samples: SampleList
    sample_columns: SampleColumns
    background: Background
    noise: NoiseModel
    sigma_nt: float
    detect_snr: float
    max_targets: int
    min_p_value: float
    false_alarms: float
    lag: Lag
    sensor_height_m: float
    crs: str
    def __init__(self, gradiometer: _Optional[_Union[Gradiometer, _Mapping]] = ..., samples: _Optional[_Union[SampleList, _Mapping]] = ..., sample_columns: _Optional[_Union[SampleColumns, _Mapping]] = ..., background: _Optional[_Union[Background, _Mapping]] = ..., noise: _Optional[_Union[NoiseModel, _Mapping]] = ..., sigma_nt: _Optional[float] = ..., detect_snr: _Optional[float] = ..., max_targets: _Optional[int] = ..., min_p_value: _Optional[float] = ..., false_alarms: _Optional[float] = ..., lag: _Optional[_Union[Lag, _Mapping]] = ..., sensor_height_m: _Optional[float] = ..., crs: _Optional[str] = ...) -> None: ...

class Lag(_message.Message):
    __slots__ = ("mode", "lag_s")
    MODE_FIELD_NUMBER: _ClassVar[int]
    LAG_S_FIELD_NUMBER: _ClassVar[int]
    mode: LagMode
    lag_s: float
    def __init__(self, mode: _Optional[_Union[LagMode, str]] = ..., lag_s: _Optional[float] = ...) -> None: ...

class TargetDiagnostics(_message.Message):
    __slots__ = ("chi2", "dof", "p_value", "samples", "lines", "iterations", "converged")
    CHI2_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    P_VALUE_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    LINES_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    CONVERGED_FIELD_NUMBER: _ClassVar[int]
    chi2: float
    dof: int
    p_value: float
    samples: int
    lines: int
    iterations: int
    converged: bool
    def __init__(self, chi2: _Optional[float] = ..., dof: _Optional[int] = ..., p_value: _Optional[float] = ..., samples: _Optional[int] = ..., lines: _Optional[int] = ..., iterations: _Optional[int] = ..., converged: _Optional[bool] = ...) -> None: ...

class OwnFit(_message.Message):
    __slots__ = ("chi2", "dof", "p_value", "samples")
    CHI2_FIELD_NUMBER: _ClassVar[int]
    DOF_FIELD_NUMBER: _ClassVar[int]
    P_VALUE_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    chi2: float
    dof: int
    p_value: float
    samples: int
    def __init__(self, chi2: _Optional[float] = ..., dof: _Optional[int] = ..., p_value: _Optional[float] = ..., samples: _Optional[int] = ...) -> None: ...

class Target(_message.Message):
    __slots__ = ("id", "status", "source_position_m", "moment_am2", "position_std_m", "moment_std_am2", "position_covariance_m2", "depth_below_sensors_m", "snr", "model_snr", "diagnostics", "message", "revised", "group", "own", "depth_below_ground_m", "depth_below_ground_std_m", "moment_magnitude_am2", "moment_magnitude_std_am2", "moment_inclination_deg", "moment_inclination_std_deg", "moment_declination_deg", "moment_declination_std_deg", "remanence_angle_deg", "remanence_angle_std_deg", "sphere_radius_m", "sphere_radius_std_m", "ambient_field_nt", "place")
    ID_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    SOURCE_POSITION_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_AM2_FIELD_NUMBER: _ClassVar[int]
    POSITION_STD_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_STD_AM2_FIELD_NUMBER: _ClassVar[int]
    POSITION_COVARIANCE_M2_FIELD_NUMBER: _ClassVar[int]
    DEPTH_BELOW_SENSORS_M_FIELD_NUMBER: _ClassVar[int]
    SNR_FIELD_NUMBER: _ClassVar[int]
    MODEL_SNR_FIELD_NUMBER: _ClassVar[int]
    DIAGNOSTICS_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    REVISED_FIELD_NUMBER: _ClassVar[int]
    GROUP_FIELD_NUMBER: _ClassVar[int]
    OWN_FIELD_NUMBER: _ClassVar[int]
    DEPTH_BELOW_GROUND_M_FIELD_NUMBER: _ClassVar[int]
    DEPTH_BELOW_GROUND_STD_M_FIELD_NUMBER: _ClassVar[int]
    MOMENT_MAGNITUDE_AM2_FIELD_NUMBER: _ClassVar[int]
    MOMENT_MAGNITUDE_STD_AM2_FIELD_NUMBER: _ClassVar[int]
    MOMENT_INCLINATION_DEG_FIELD_NUMBER: _ClassVar[int]
    MOMENT_INCLINATION_STD_DEG_FIELD_NUMBER: _ClassVar[int]
    MOMENT_DECLINATION_DEG_FIELD_NUMBER: _ClassVar[int]
    MOMENT_DECLINATION_STD_DEG_FIELD_NUMBER: _ClassVar[int]
    REMANENCE_ANGLE_DEG_FIELD_NUMBER: _ClassVar[int]
    REMANENCE_ANGLE_STD_DEG_FIELD_NUMBER: _ClassVar[int]
    SPHERE_RADIUS_M_FIELD_NUMBER: _ClassVar[int]
    SPHERE_RADIUS_STD_M_FIELD_NUMBER: _ClassVar[int]
    AMBIENT_FIELD_NT_FIELD_NUMBER: _ClassVar[int]
    PLACE_FIELD_NUMBER: _ClassVar[int]
    id: int
    status: TargetStatus
    source_position_m: Vec3
    moment_am2: Vec3
    position_std_m: Vec3
    moment_std_am2: Vec3
    position_covariance_m2: _containers.RepeatedCompositeFieldContainer[Vec3]
    depth_below_sensors_m: float
    snr: float
    model_snr: float
    diagnostics: TargetDiagnostics
    message: str
    revised: bool
    group: int
    own: OwnFit
    depth_below_ground_m: float
    depth_below_ground_std_m: float
    moment_magnitude_am2: float
    moment_magnitude_std_am2: float
    moment_inclination_deg: float
    moment_inclination_std_deg: float
    moment_declination_deg: float
    moment_declination_std_deg: float
    remanence_angle_deg: float
    remanence_angle_std_deg: float
    sphere_radius_m: float
    sphere_radius_std_m: float
    ambient_field_nt: Vec3
    place: TargetPlace
    def __init__(self, id: _Optional[int] = ..., status: _Optional[_Union[TargetStatus, str]] = ..., source_position_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_am2: _Optional[_Union[Vec3, _Mapping]] = ..., position_std_m: _Optional[_Union[Vec3, _Mapping]] = ..., moment_std_am2: _Optional[_Union[Vec3, _Mapping]] = ..., position_covariance_m2: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ..., depth_below_sensors_m: _Optional[float] = ..., snr: _Optional[float] = ..., model_snr: _Optional[float] = ..., diagnostics: _Optional[_Union[TargetDiagnostics, _Mapping]] = ..., message: _Optional[str] = ..., revised: _Optional[bool] = ..., group: _Optional[int] = ..., own: _Optional[_Union[OwnFit, _Mapping]] = ..., depth_below_ground_m: _Optional[float] = ..., depth_below_ground_std_m: _Optional[float] = ..., moment_magnitude_am2: _Optional[float] = ..., moment_magnitude_std_am2: _Optional[float] = ..., moment_inclination_deg: _Optional[float] = ..., moment_inclination_std_deg: _Optional[float] = ..., moment_declination_deg: _Optional[float] = ..., moment_declination_std_deg: _Optional[float] = ..., remanence_angle_deg: _Optional[float] = ..., remanence_angle_std_deg: _Optional[float] = ..., sphere_radius_m: _Optional[float] = ..., sphere_radius_std_m: _Optional[float] = ..., ambient_field_nt: _Optional[_Union[Vec3, _Mapping]] = ..., place: _Optional[_Union[TargetPlace, _Mapping]] = ...) -> None: ...

class TargetPlace(_message.Message):
    __slots__ = ("easting_m", "northing_m", "easting_std_m", "northing_std_m", "lat_deg", "lon_deg")
    EASTING_M_FIELD_NUMBER: _ClassVar[int]
    NORTHING_M_FIELD_NUMBER: _ClassVar[int]
    EASTING_STD_M_FIELD_NUMBER: _ClassVar[int]
    NORTHING_STD_M_FIELD_NUMBER: _ClassVar[int]
    LAT_DEG_FIELD_NUMBER: _ClassVar[int]
    LON_DEG_FIELD_NUMBER: _ClassVar[int]
    easting_m: float
    northing_m: float
    easting_std_m: float
    northing_std_m: float
    lat_deg: float
    lon_deg: float
    def __init__(self, easting_m: _Optional[float] = ..., northing_m: _Optional[float] = ..., easting_std_m: _Optional[float] = ..., northing_std_m: _Optional[float] = ..., lat_deg: _Optional[float] = ..., lon_deg: _Optional[float] = ...) -> None: ...

class TargetsSummary(_message.Message):
    __slots__ = ("samples", "lines", "candidates", "merged", "targets", "noise_floor_nt_per_m", "detect_snr", "expected_false_alarms", "lag_s", "lag_std_s", "crs", "local_origin_lat_deg", "local_origin_lon_deg")
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    LINES_FIELD_NUMBER: _ClassVar[int]
    CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    MERGED_FIELD_NUMBER: _ClassVar[int]
    TARGETS_FIELD_NUMBER: _ClassVar[int]
    NOISE_FLOOR_NT_PER_M_FIELD_NUMBER: _ClassVar[int]
    DETECT_SNR_FIELD_NUMBER: _ClassVar[int]
    EXPECTED_FALSE_ALARMS_FIELD_NUMBER: _ClassVar[int]
    LAG_S_FIELD_NUMBER: _ClassVar[int]
    LAG_STD_S_FIELD_NUMBER: _ClassVar[int]
    CRS_FIELD_NUMBER: _ClassVar[int]
    LOCAL_ORIGIN_LAT_DEG_FIELD_NUMBER: _ClassVar[int]
    LOCAL_ORIGIN_LON_DEG_FIELD_NUMBER: _ClassVar[int]
    samples: int
    lines: int
    candidates: int
    merged: int
    targets: int
    noise_floor_nt_per_m: float
    detect_snr: float
    expected_false_alarms: float
    lag_s: float
    lag_std_s: float
    crs: str
    local_origin_lat_deg: float
    local_origin_lon_deg: float
    def __init__(self, samples: _Optional[int] = ..., lines: _Optional[int] = ..., candidates: _Optional[int] = ..., merged: _Optional[int] = ..., targets: _Optional[int] = ..., noise_floor_nt_per_m: _Optional[float] = ..., detect_snr: _Optional[float] = ..., expected_false_alarms: _Optional[float] = ..., lag_s: _Optional[float] = ..., lag_std_s: _Optional[float] = ..., crs: _Optional[str] = ..., local_origin_lat_deg: _Optional[float] = ..., local_origin_lon_deg: _Optional[float] = ...) -> None: ...

class TargetsResponse(_message.Message):
    __slots__ = ("targets", "summary")
    TARGETS_FIELD_NUMBER: _ClassVar[int]
    SUMMARY_FIELD_NUMBER: _ClassVar[int]
    targets: _containers.RepeatedCompositeFieldContainer[Target]
    summary: TargetsSummary
    def __init__(self, targets: _Optional[_Iterable[_Union[Target, _Mapping]]] = ..., summary: _Optional[_Union[TargetsSummary, _Mapping]] = ...) -> None: ...

class TargetsStreamConfig(_message.Message):
    __slots__ = ("gradiometer", "background", "noise", "sigma_nt", "detect_snr", "max_targets", "min_p_value", "lag", "sensor_height_m", "crs")
    GRADIOMETER_FIELD_NUMBER: _ClassVar[int]
    BACKGROUND_FIELD_NUMBER: _ClassVar[int]
    NOISE_FIELD_NUMBER: _ClassVar[int]
    SIGMA_NT_FIELD_NUMBER: _ClassVar[int]
    DETECT_SNR_FIELD_NUMBER: _ClassVar[int]
    MAX_TARGETS_FIELD_NUMBER: _ClassVar[int]
    MIN_P_VALUE_FIELD_NUMBER: _ClassVar[int]
    LAG_FIELD_NUMBER: _ClassVar[int]
    SENSOR_HEIGHT_M_FIELD_NUMBER: _ClassVar[int]
    CRS_FIELD_NUMBER: _ClassVar[int]
    gradiometer: Gradiometer
    background: Background
    noise: NoiseModel
    sigma_nt: float
    detect_snr: float
    max_targets: int
    min_p_value: float
    lag: Lag
    sensor_height_m: float
    crs: str
    def __init__(self, gradiometer: _Optional[_Union[Gradiometer, _Mapping]] = ..., background: _Optional[_Union[Background, _Mapping]] = ..., noise: _Optional[_Union[NoiseModel, _Mapping]] = ..., sigma_nt: _Optional[float] = ..., detect_snr: _Optional[float] = ..., max_targets: _Optional[int] = ..., min_p_value: _Optional[float] = ..., lag: _Optional[_Union[Lag, _Mapping]] = ..., sensor_height_m: _Optional[float] = ..., crs: _Optional[str] = ...) -> None: ...

class TargetsStreamRequest(_message.Message):
    __slots__ = ("config", "batch")
    CONFIG_FIELD_NUMBER: _ClassVar[int]
    BATCH_FIELD_NUMBER: _ClassVar[int]
    config: TargetsStreamConfig
    batch: SampleBatch
    def __init__(self, config: _Optional[_Union[TargetsStreamConfig, _Mapping]] = ..., batch: _Optional[_Union[SampleBatch, _Mapping]] = ...) -> None: ...

class TargetsStreamResponse(_message.Message):
    __slots__ = ("first_index", "targets", "withdrawn", "error", "summary")
    FIRST_INDEX_FIELD_NUMBER: _ClassVar[int]
    TARGETS_FIELD_NUMBER: _ClassVar[int]
    WITHDRAWN_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    SUMMARY_FIELD_NUMBER: _ClassVar[int]
    first_index: int
    targets: _containers.RepeatedCompositeFieldContainer[Target]
    withdrawn: _containers.RepeatedScalarFieldContainer[int]
    error: Problem
    summary: TargetsSummary
    def __init__(self, first_index: _Optional[int] = ..., targets: _Optional[_Iterable[_Union[Target, _Mapping]]] = ..., withdrawn: _Optional[_Iterable[int]] = ..., error: _Optional[_Union[Problem, _Mapping]] = ..., summary: _Optional[_Union[TargetsSummary, _Mapping]] = ...) -> None: ...
