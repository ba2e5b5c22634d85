//! The numerical core: pure functions on nalgebra types, in SI units (m, T, T/m, A·m²), with no
//! I/O, no serde and no async. Every transport of the service and the `reproduce` command call
//! into this module and nothing else computes physics.
//!
//! Conventions are those of `PHYSICS.md` (shared with the project): the world frame is
//! right-handed; the gradiometer frame has its origin at the centre of the cross, with sensors
//! s1 at (+h, 0, 0), s2 at (0, +h, 0), s3 at (−h, 0, 0), s4 at (0, −h, 0); an attitude
//! R = Rz(heading)·Ry(pitch)·Rx(roll) takes the gradiometer frame to the world (a heading alone
//! turns it about world Z, counter-clockwise seen from +Z); sensor k reports C_k·b + b_k of the
//! field b it sees. Equation numbers refer to Yan, Ma & Liu, *Sensors* 2020, 20, 1290.
//!
//! - [`dipole`]: the forward model (Eq 1, Eq 3), several dipoles plus a uniform background.
//! - [`gradiometer`]: the cross instrument, its sensor offsets and response, poses, readings,
//!   the Eq 4 tensor.
//! - [`survey`]: station lists and seeded noisy simulation.
//! - [`lag`]: where a sample's readings were taken when they were stamped late.
//! - [`euler`]: Euler deconvolution (Eq 5), the moment (Eq 6), errors (Eq 15–16), and the
//!   first-order offset correction (Eq 17, sign fixed).
//! - [`degrees`]: sin and cos of angles in degrees and the attitude's rotation, exactly
//!   reduced, lane by lane (one implementation for a single pose and the vector lanes).
//! - [`lanes`]: Euler with the offset correction and its residual on several stations at
//!   once (plain arrays, one station per vector lane): the localize job's fast path.
//! - [`residual`]: how well a dipole explains a sample's readings (the misfit diagnostic).
//! - [`sensitivity`]: the error a sensor offset predicts (Eq 8–10).
//! - [`calibration`]: Δh from a rotation dataset (Eq 12–14), linearised (Eq 7) or exact, and
//!   blind (source unknown).
//! - [`array`](mod@array): every sensor's gain and bias from attitudes in a uniform field.
//! - [`offsets`]: the offsets of all four sensors from attitudes near a source.
//! - [`inversion`]: nonlinear per-sample and joint localisation with standard errors.
//! - [`uncertainty`]: the covariance of an Euler estimate under reading noise (first order).
//! - [`noise`]: a real survey's reading noise (white, common-mode, the INS attitude error and its
//!   lever arm) as a 12 × 12 covariance, its Woodbury inverse, and the χ² p-value of a fit.
//! - [`object`]: what a fitted moment says of its object: size, direction, remanence angle,
//!   equivalent sphere.
//! - [`window`]: tensor Euler with a base level (and drift) over a sliding window of samples,
//!   in O(1) a sample.

pub mod align;
pub mod array;
pub mod calibration;
pub mod degrees;
pub mod dipole;
pub mod euler;
mod fit;
pub mod gradiometer;
pub mod inversion;
pub mod lag;
pub mod lane;
pub mod lanes;
pub mod noise;
pub mod object;
pub mod offsets;
pub mod residual;
pub mod sensitivity;
pub mod survey;
pub mod targets;
pub mod uncertainty;
pub mod window;

pub use calibration::{
    BlindCalibration, CalibrationModel, CalibrationResult, Rotation, calibrate_blind,
    calibrate_known_source,
};
pub use dipole::{Dipole, FieldModel};
pub use euler::{EulerSolution, LocationError, SourceEstimate, localize_euler};
pub use gradiometer::{CrossGradiometer, Pose, Readings};
pub use inversion::{BackgroundMode, NonlinearFit, fit_joint, fit_sample};
pub use residual::{reading_residual_rms, reading_residual_rms_local};
pub use survey::{Noise, line_stations, simulate};

/// 3-vector in SI units; which frame it lives in is said where it is used.
pub type Vec3 = nalgebra::Vector3<f64>;
/// 3×3 matrix in SI units.
pub type Mat3 = nalgebra::Matrix3<f64>;

/// Vacuum permeability μ0 = 4π×10⁻⁷ H/m (the pre-2019 exact value the paper uses).
/// Nanotesla in a tesla: a field in T times this is in nT.
pub const NT_PER_T: f64 = 1e9;
/// Tesla in a nanotesla: a field in nT times this is in T.
pub const T_PER_NT: f64 = 1e-9;

pub const MU0: f64 = 4.0e-7 * std::f64::consts::PI;
/// μ0/4π = 10⁻⁷ H/m: the prefactor of Eq 1 and Eq 3.
pub const MU0_OVER_4PI: f64 = 1.0e-7;

/// Why the core refused to compute something. Each variant names the offending quantity, so
/// that the service can map it to a field of the request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhysicsError {
    /// A number that must be finite is NaN or infinite.
    #[error("{what} must be finite")]
    NonFinite { what: &'static str },
    /// The half-baseline h must be a positive finite length.
    #[error("half_baseline must be > 0 m, got {0}")]
    NonPositiveBaseline(f64),
    /// A sensor offset would move a sensor by h or more, off its own arm's half.
    #[error("sensor {sensor} offset |δ| = {norm} m must be smaller than the half-baseline {h} m")]
    OffsetTooLarge { sensor: usize, norm: f64, h: f64 },
    /// A sensor sits on a source, where the dipole field is singular.
    #[error(
        "sensor {sensor} is at a source (distance {distance} m): the dipole field is singular there"
    )]
    SensorAtSource { sensor: usize, distance: f64 },
    /// Calibration needs at least two headings.
    #[error("at least {need} headings are needed, got {got}")]
    TooFewHeadings { got: usize, need: usize },
    /// Calibration headings must not all be the same.
    #[error("the rotations must not all have the same attitude")]
    HeadingsNotDistinct,
    /// A survey must have at least one station.
    #[error("a survey needs at least one station")]
    NoStations,
    /// Noise σ must be finite and ≥ 0.
    #[error("noise sigma must be finite and >= 0, got {0}")]
    InvalidSigma(f64),
    /// The offsets make the first-order correction singular.
    #[error("the sensor offsets make the first-order correction singular")]
    SingularCorrection,
    /// A fit could not start (its starting point is degenerate).
    #[error("fit cannot start: {0}")]
    BadStart(&'static str),
    /// The joint fit needs at least one sample.
    #[error("a joint fit needs at least one sample")]
    NoSamples,
    /// The caller asked a long computation to stop (its time is up).
    #[error("stopped: out of time")]
    Stopped,
}

/// Check that every component of `v` is finite.
pub(crate) fn check_finite(v: &Vec3, what: &'static str) -> Result<(), PhysicsError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(PhysicsError::NonFinite { what })
    }
}
