//! What the jobs' pictures share (`Accept: image/svg+xml`; and the other documents a job may
//! answer, GeoJSON): the media types, the error of a
//! drawing that failed, distance along a survey. Each job draws its own picture in its folder
//! (`simulate/picture.rs`, `calibrate/picture.rs`, `targets/picture.rs`) with
//! [`crate::plots`].

use super::{JobError, JobErrorKind};

/// The SVG media type.
pub const SVG: &str = "image/svg+xml";
/// The GeoJSON media type (RFC 7946).
pub const GEOJSON: &str = "application/geo+json";
/// Every document a job may answer besides its data, in the order an `Accept` is read for
/// them.
pub const RENDERINGS: [&str; 2] = [SVG, GEOJSON];

/// The error of a picture that could not be drawn.
pub(crate) fn drawing_failed(e: impl std::fmt::Display) -> JobError {
    JobError::new(
        JobErrorKind::Internal,
        "the picture could not be drawn",
        e.to_string(),
    )
}

/// Distance along the survey from its first station, m: the path through the stations.
pub(crate) fn along(positions: &[[f64; 3]]) -> Vec<f64> {
    let mut d = 0.0;
    let mut out = Vec::with_capacity(positions.len());
    for (i, p) in positions.iter().enumerate() {
        if i > 0 {
            let q = positions[i - 1];
            d += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        }
        out.push(d);
    }
    out
}
