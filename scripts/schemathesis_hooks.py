"""Schemathesis hooks for magtensor: schema-valid data must be accepted.

The built-in `positive_data_acceptance` check fails a schema-valid request that gets a 4xx. Our
jobs refuse some schema-valid requests on purpose, by rules that relate fields to each other or
to the physics, which a JSON Schema cannot say. This check is that one with those rules, and
only those, allowed: a schema-valid request must get a 2xx, or a 422 every one of whose field
errors is one of the rules below (matched on its detail). Any other refusal fails, naming it.
"""

import schemathesis
from schemathesis.openapi.checks import RejectedPositiveData
from schemathesis.specs.openapi.checks import _openapi_positive_data_acceptance

# Each rule as the service words it (the start of a field error's detail, or a part of it).
CROSS_FIELD_RULES = (
    # An offset relates to the half-baseline.
    "|offset| must be smaller than half_baseline_m",
    # A sensor on the source: the dipole field is singular there (source vs. stations).
    "is at a source",
    # The background: a per-sample method must be told it; only the joint fit estimates it
    # (a constant one); a known field and an estimated one exclude each other.
    "say what the readings carry besides the anomaly",
    "the background is estimated by the joint fit",
    "the joint fit fits a constant background",
    "background_nt says the background is known",
    # The window methods: a window belongs to one; they fit the background themselves; a
    # drifting background needs more samples; times for every sample or none.
    "is the window of a window method",
    "the window methods fit the uniform background themselves",
    "give samples or length_m",
    "with a drifting background",
    "give time_s for every sample or for none",
    # A simulated survey: a drift needs times, and is not one known field for a per-sample
    # method; lines are spaced across a horizontal direction.
    "a drift needs the samples' times",
    "a drifting background is not one known field",
    "must differ horizontally",
    # Targets: detection needs a noise model (here or as sigma_nt), fits the background
    # itself, and a linear drift needs times.
    "is required: the detection threshold",
    "every target's window fits the uniform background",
    "a linear drift is a rate in time",
    # The navigation's errors: only the fits that marginalise them take them (targets, the
    # window method without joint), a correlation belongs to a position error, and a
    # correlation in time needs the samples' times.
    "do not model the navigation's errors",
    "is the correlation of position_sigma_m's error",
    "a correlation in time needs",
    # A lag: it needs the samples' times (and, in simulate, their speed), times that increase
    # along a line, a window method without the joint fit, and lines flown both ways to be
    # estimated (targets only).
    "a lag moves each sample back along its line",
    "must increase along its line",
    "two stations of a line coincide",
    "a window is one line, where a lag",
    "does not change with the lag",
    # A line's name is at most 31 bytes of UTF-8 (the schema's maxLength counts characters).
    "a string of at most 31 bytes",
    # Calibration: the attitudes must differ; blind calibration is exact only.
    "the rotations must not all have the same attitude",
    "blind calibration (no source) uses the exact model",
    # Fields that exclude each other, or need each other, by model.
    "not both",
    "give exactly one of",
    "with field_nt every rotation needs its attitude",
    "array calibration needs a uniform field",
    "array calibration takes its uniform field",
    "only models array and align (field_nt) take a uniform field",
    # Align: the field's direction, no source or background beside it, a turn it can see.
    "align needs the field's direction",
    "is required: the uniform field",
    "must not be zero: align turns its direction",
    "align needs a uniform field",
    "align takes its uniform field in field_nt",
    "at least 3 attitudes are needed",
    "takes one direction at every attitude",
    "the readings and attitudes give a field that is not finite",
    # Gains in sensor 1's frame with a known background (a property of the gradiometer given).
    "gains in sensor 1's frame",
    # A noise model whose covariance overflows for the readings given.
    "the noise model's covariance of these readings",
    "the noise model's Σ is not positive definite",
    "Δh is calibrated for ideal sensors",
    "is required (the station of the rotations)",
    "the offsets are what model offsets fits",
    # A sensor gain must be invertible, well enough (a property of the matrix).
    "the gain is singular",
    "condition number σ_max/σ_min",
    # Array and offsets calibrations that the attitudes do not determine.
    "attitudes are needed",
    "tilt the gradiometer",
    "do not span three dimensions",
    "the fit does not determine",
    "the fit diverged",
    # Fits that the data do not determine.
    "the joint fit cannot start",
    "the joint fit diverged",
    "fit cannot start",
    # The columns' lengths relate to each other.
    "numbers per sample",
    "number per sample",
    # Calibrate estimates the offset of a nominal gradiometer (the type is shared with the
    # other jobs, which take offsets).
    "leave the offsets out",
    # Limits set at start-up (--max-samples, --max-rotations, --max-joint-samples).
    "(limit --",
    # The field overflows f64 for extreme moments at short range.
    "outside any physical range",
    # What a position may be depends on the request's crs (latitude within ±90°, a UTM
    # position within its zone's reach).
    "is not a position of this CRS",
    "the projection failed",
)


def _explained(detail: str) -> bool:
    return any(rule in detail for rule in CROSS_FIELD_RULES)


@schemathesis.check
def schema_valid_data_is_accepted(ctx, response, case):
    """`positive_data_acceptance`, with the service's cross-field rules allowed as 422."""
    try:
        return _openapi_positive_data_acceptance(ctx, response, case)
    except RejectedPositiveData:
        if response.status_code != 422:
            raise
        try:
            problem = response.json()
        except ValueError:
            raise AssertionError("a 422 without a JSON problem body") from None
        errors = problem.get("errors") or [{"pointer": "", "detail": problem.get("detail", "")}]
        unexplained = [e for e in errors if not _explained(e.get("detail", ""))]
        if unexplained:
            raise AssertionError(
                "schema-valid data refused by a rule the schema does not say: "
                + "; ".join(f"{e.get('pointer')}: {e.get('detail')}" for e in unexplained)
            ) from None
        return None
