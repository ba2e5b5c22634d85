//! What each target of the list is, as the contract gives it: its depth below the ground, the
//! moment's size and direction, its angle to the ambient field and an equivalent sphere
//! ([`crate::physics::object`] does the reading).

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::jobs::schema;
use crate::physics::NT_PER_T;
use crate::physics::object::read_moment;
use crate::physics::targets as detection;

/// A target's object: its moment read against the ambient field its group's fit estimated.
/// Angles in degrees; every standard error is first order in the moment's covariance (absent
/// when that is not determined).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TargetObject {
    /// Depth below the ground (the request's `sensor_height_m` given): the sensors' mean height
    /// in its window less their height above the ground, less the target's height, m (positive
    /// down).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_below_ground_m: Option<f64>,
    /// Its standard error, m: the position's vertical one. With a vertical navigation error
    /// (`noise.position_sigma_m`) it is an upper bound, since the sensors' heights share that
    /// error with the target's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_below_ground_std_m: Option<f64>,
    /// |m|, A·m².
    pub moment_magnitude_am2: f64,
    /// Its standard error, A·m².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment_magnitude_std_am2: Option<f64>,
    /// The moment's inclination, degrees below the horizontal (−90 to 90, positive down as the
    /// Earth's field's in the northern hemisphere).
    pub moment_inclination_deg: f64,
    /// Its standard error, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment_inclination_std_deg: Option<f64>,
    /// Its declination, degrees clockwise from north (world y) towards east (world x), 0 to
    /// 360; absent for a vertical moment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment_declination_deg: Option<f64>,
    /// Its standard error, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment_declination_std_deg: Option<f64>,
    /// The angle between the moment and the ambient field, degrees, 0 to 180: near 0 (within a
    /// few standard errors) for an object magnetised by the Earth's field alone, larger with
    /// remanence (common in scrap and fragments). Near 0 its error is not Gaussian (the angle
    /// is never negative): an induced object's angle is of the order of its standard error.
    /// Absent when the ambient field is weaker than 1,000 nT (readings with the Earth's field
    /// taken out, where what is left magnetises nothing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remanence_angle_deg: Option<f64>,
    /// Its standard error, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remanence_angle_std_deg: Option<f64>,
    /// The radius of a steel sphere (relative permeability ≫ 1) that the ambient field alone
    /// would magnetise to |m|, m: a = (μ0|m| / (4π|B0|))^⅓ — an estimate of size under that
    /// assumption (elongated objects and remanence make it wrong), not a measurement. Absent
    /// as `remanence_angle_deg` is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sphere_radius_m: Option<f64>,
    /// Its standard error, m (a third of |m|'s relative one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sphere_radius_std_m: Option<f64>,
    /// The ambient field: the background its group's fit estimated, nT, world.
    #[schema(value_type = schema::Vec3)]
    pub ambient_field_nt: [f64; 3],
}

/// The weakest ambient field a remanence angle and a sphere are read against, nT.
pub const AMBIENT_MIN_NT: f64 = 1_000.0;

impl TargetObject {
    /// Target `t`'s object, with the ground `sensor_height_m` below the sensors when known.
    pub(crate) fn of(t: &detection::Target, sensor_height_m: Option<f64>) -> Self {
        let r = read_moment(
            &t.fit.source.moment,
            t.fit.moment_covariance.as_ref(),
            &t.ambient,
        );
        let b = t.ambient * NT_PER_T;
        let magnetised = b.norm() >= AMBIENT_MIN_NT;
        let (remanence, sphere) = if magnetised {
            (r.remanence, r.sphere_radius)
        } else {
            (None, None)
        };
        Self {
            depth_below_ground_m: sensor_height_m.map(|h| t.depth_m - h),
            depth_below_ground_std_m: sensor_height_m.and(t.fit.position_std[2]),
            moment_magnitude_am2: r.moment.value,
            moment_magnitude_std_am2: r.moment.std,
            moment_inclination_deg: r.inclination.value,
            moment_inclination_std_deg: r.inclination.std,
            moment_declination_deg: r.declination.map(|d| d.value),
            moment_declination_std_deg: r.declination.and_then(|d| d.std),
            remanence_angle_deg: remanence.map(|a| a.value),
            remanence_angle_std_deg: remanence.and_then(|a| a.std),
            sphere_radius_m: sphere.map(|a| a.value),
            sphere_radius_std_m: sphere.and_then(|a| a.std),
            ambient_field_nt: [b.x, b.y, b.z],
        }
    }
}
