//! The target list as GeoJSON (RFC 7946), for GIS: a FeatureCollection whose features are the
//! targets, each a Point at [longitude, latitude] on WGS 84 (full precision, as the JSON
//! answer's `lon_deg` and `lat_deg`) with the target's fields as the JSON answer gives them as
//! its properties, and the list's summary as a foreign member `summary`. Only a survey whose
//! `crs` puts it on the Earth has one.

use super::{TITLE, TargetsResponse};
use crate::jobs::JobError;

/// `answer` as a GeoJSON FeatureCollection; refused at `/crs` when its targets have no
/// latitude and longitude (a local survey).
pub fn feature_collection(answer: &TargetsResponse) -> Result<String, JobError> {
    if answer.summary.crs.is_none() {
        return Err(JobError::field(
            TITLE,
            "/crs",
            "GeoJSON needs the survey's place on the Earth: give crs (\"EPSG:4326\" or a WGS 84 \
             UTM zone) for Accept: application/geo+json",
        ));
    }
    let encoding = |e: serde_json::Error| {
        JobError::new(
            crate::jobs::JobErrorKind::Internal,
            "the GeoJSON could not be written",
            e.to_string(),
        )
    };
    let features = answer
        .targets
        .iter()
        .map(|t| {
            let geometry = match &t.place {
                Some(p) => serde_json::json!({
                    "type": "Point",
                    "coordinates": [p.lon_deg, p.lat_deg],
                }),
                // A target the projection could not place (fitted far off the survey).
                None => serde_json::Value::Null,
            };
            Ok(serde_json::json!({
                "type": "Feature",
                "id": t.id,
                "geometry": geometry,
                "properties": serde_json::to_value(t).map_err(encoding)?,
            }))
        })
        .collect::<Result<Vec<_>, JobError>>()?;
    let collection = serde_json::json!({
        "type": "FeatureCollection",
        "features": features,
        "summary": serde_json::to_value(&answer.summary).map_err(encoding)?,
    });
    serde_json::to_string(&collection).map_err(encoding)
}
