//! Where a survey is on the Earth: the coordinate reference system a request's positions are
//! in (`crs`), and the local frame every fit works in — x east, y north (true north), z up,
//! metres — made from the survey's own coordinates. Positions are converted into it on the way
//! in and targets out of it on the way out; nothing in between knows the CRS.
//!
//! The local frame is a transverse Mercator on WGS 84 whose central meridian and origin are the
//! survey's centre, with scale 1 there (`+proj=etmerc +lat_0 +lon_0 +k=1`): north is true and
//! metres true at the centre, and within 2 km of it north is true to 0.02° and metres to
//! 5×10⁻⁸ (the grid convergence and scale of a transverse Mercator grow as the distance from
//! its central meridian, and as its square). Heights pass through as given. An INS's heading is
//! from true north, so attitudes are taken in this frame, not in the CRS's grid: a UTM grid's
//! north differs from true north by the meridian convergence γ ≈ Δλ sin φ (2.4° at 3° from the
//! central meridian at 52° N), and its metres by the scale factor (0.9996–1.001).

use proj4rs::Proj;
use proj4rs::transform::transform;

/// A coordinate reference system a request's positions are in.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Crs {
    /// The request's own metres: x east, y north, z up (the default).
    #[default]
    Local,
    /// WGS 84 / UTM zone `zone` (1–60), north (EPSG:326zz) or south (EPSG:327zz): positions are
    /// [easting, northing, height], m.
    Utm { zone: u8, south: bool },
    /// WGS 84 geographic (EPSG:4326): positions are [latitude°, longitude°, height m].
    Geographic,
}

/// What `crs` may be, as the OpenAPI schema's pattern.
pub const CRS_PATTERN: &str = "^(local|EPSG:4326|EPSG:32[67](0[1-9]|[1-5][0-9]|60))$";

/// What `crs` may be, for a refusal.
pub const CRS_RULE: &str = "must be \"local\", \"EPSG:4326\" (positions [latitude, longitude, \
     height]) or a WGS 84 UTM zone, \"EPSG:32601\" to \"EPSG:32660\" (north) or \"EPSG:32701\" \
     to \"EPSG:32760\" (south) (positions [easting, northing, height])";

impl Crs {
    /// `"local"`, `"EPSG:4326"`, `"EPSG:326zz"` or `"EPSG:327zz"` (as [`CRS_PATTERN`]
    /// writes them), or `None`.
    pub fn parse(s: &str) -> Option<Self> {
        if s == "local" {
            return Some(Crs::Local);
        }
        let digits = s.strip_prefix("EPSG:")?;
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let code: u32 = digits.parse().ok()?;
        match code {
            4326 => Some(Crs::Geographic),
            32601..=32660 => Some(Crs::Utm {
                zone: (code - 32600) as u8,
                south: false,
            }),
            32701..=32760 => Some(Crs::Utm {
                zone: (code - 32700) as u8,
                south: true,
            }),
            _ => None,
        }
    }

    /// Its name: `"local"` or `"EPSG:n"`.
    pub fn name(&self) -> String {
        match self {
            Crs::Local => "local".to_string(),
            Crs::Geographic => "EPSG:4326".to_string(),
            Crs::Utm { zone, south } => {
                format!(
                    "EPSG:{}",
                    if *south { 32700 } else { 32600 } + u32::from(*zone)
                )
            }
        }
    }

    /// The UTM zone of WGS 84 that holds (`lat`, `lon`), degrees (the standard 6° zones; the
    /// exceptions of Norway and Svalbard are not made).
    pub fn utm_at(lat: f64, lon: f64) -> Self {
        let zone = (((lon + 180.0) / 6.0).floor() as i64).rem_euclid(60) as u8 + 1;
        Crs::Utm {
            zone,
            south: lat < 0.0,
        }
    }

    fn proj(&self) -> Result<Proj, SiteError> {
        let def = match self {
            Crs::Local | Crs::Geographic => "+proj=longlat +datum=WGS84 +no_defs".to_string(),
            Crs::Utm { zone, south } => format!(
                "+proj=utm +zone={zone}{} +datum=WGS84 +units=m +no_defs",
                if *south { " +south" } else { "" }
            ),
        };
        Proj::from_proj_string(&def).map_err(|e| SiteError::Projection(e.to_string()))
    }
}

/// Why a position could not be converted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SiteError {
    #[error("the projection failed: {0}")]
    Projection(String),
    #[error(
        "is not a position of this CRS (latitude within ±90°, longitude within ±180°, a UTM position within its zone's reach)"
    )]
    OutOfRange,
}

/// A target placed on the Earth: its grid coordinates in the output CRS (the request's, or for
/// EPSG:4326 the survey's UTM zone), their standard errors, and its latitude and longitude on
/// WGS 84.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placed {
    pub easting_m: f64,
    pub northing_m: f64,
    pub easting_std_m: Option<f64>,
    pub northing_std_m: Option<f64>,
    pub lat_deg: f64,
    pub lon_deg: f64,
}

/// A survey's local frame and the CRS it was made from.
#[derive(Debug)]
pub struct Site {
    crs: Crs,
    /// Where easting and northing are given: `crs`, or the UTM zone of a geographic survey.
    grid: Crs,
    crs_proj: Proj,
    grid_proj: Proj,
    geographic: Proj,
    local: Proj,
    /// The local frame's origin, degrees.
    origin: (f64, f64),
}

const DEG: f64 = std::f64::consts::PI / 180.0;

impl Site {
    /// The local frame of a survey in `crs` whose centre is `centre` (in `crs`'s coordinates;
    /// the mean of its positions). `None` for [`Crs::Local`]: the positions are the frame.
    pub fn new(crs: Crs, centre: [f64; 3]) -> Result<Option<Self>, SiteError> {
        if crs == Crs::Local {
            return Ok(None);
        }
        let geographic = Crs::Geographic.proj()?;
        let crs_proj = crs.proj()?;
        let (lat, lon) = match crs {
            Crs::Geographic => (centre[0], centre[1]),
            _ => {
                let mut p = (centre[0], centre[1], 0.0);
                transform(&crs_proj, &geographic, &mut p)
                    .map_err(|e| SiteError::Projection(e.to_string()))?;
                (p.1 / DEG, p.0 / DEG)
            }
        };
        if !(lat.abs() <= 90.0 && lon.abs() <= 180.0) {
            return Err(SiteError::OutOfRange);
        }
        let grid = match crs {
            Crs::Geographic => Crs::utm_at(lat, lon),
            c => c,
        };
        let local = Proj::from_proj_string(&format!(
            "+proj=etmerc +lat_0={lat:.12} +lon_0={lon:.12} +k=1 +x_0=0 +y_0=0 +datum=WGS84 \
             +units=m +no_defs"
        ))
        .map_err(|e| SiteError::Projection(e.to_string()))?;
        Ok(Some(Self {
            crs,
            grid,
            grid_proj: grid.proj()?,
            crs_proj,
            geographic,
            local,
            origin: (lat, lon),
        }))
    }

    /// The CRS easting and northing are given in.
    pub fn grid(&self) -> Crs {
        self.grid
    }

    /// The CRS the positions were in.
    pub fn crs(&self) -> Crs {
        self.crs
    }

    /// The local frame's origin, [latitude, longitude], degrees.
    pub fn origin_deg(&self) -> [f64; 2] {
        [self.origin.0, self.origin.1]
    }

    /// `points` (in the CRS's coordinates) into the local frame, m, in place; or the index
    /// of the first that is not a position of the CRS, and why.
    pub fn to_local(&self, points: &mut [[f64; 3]]) -> Result<(), (usize, SiteError)> {
        for (i, p) in points.iter_mut().enumerate() {
            let mut q = match self.crs {
                Crs::Geographic if !(p[0].abs() <= 90.0 && p[1].abs() <= 180.0) => {
                    return Err((i, SiteError::OutOfRange));
                }
                Crs::Geographic => (p[1] * DEG, p[0] * DEG, p[2]),
                _ => (p[0], p[1], p[2]),
            };
            transform(&self.crs_proj, &self.local, &mut q)
                .map_err(|e| (i, SiteError::Projection(e.to_string())))?;
            if !(q.0.is_finite() && q.1.is_finite()) {
                return Err((i, SiteError::OutOfRange));
            }
            *p = [q.0, q.1, q.2];
        }
        Ok(())
    }

    /// The grid coordinates and the latitude and longitude of `local` (m, local frame), with
    /// the standard errors of the grid coordinates from the local frame's horizontal covariance
    /// `covariance` (m², [[xx, xy], [xy, yy]]): Σ_grid = J Σ Jᵀ, J the 2 × 2 derivative of the
    /// grid coordinates in the local ones at that point (the convergence's rotation and the
    /// scale factor), by central differences over ±1 m.
    pub fn place(
        &self,
        local: [f64; 3],
        covariance: Option<[[f64; 2]; 2]>,
    ) -> Result<Placed, SiteError> {
        let grid = |x: f64, y: f64| -> Result<(f64, f64), SiteError> {
            let mut p = (x, y, 0.0);
            transform(&self.local, &self.grid_proj, &mut p)
                .map_err(|e| SiteError::Projection(e.to_string()))?;
            Ok((p.0, p.1))
        };
        let (x, y) = (local[0], local[1]);
        let (e, n) = grid(x, y)?;
        let mut geo = (x, y, 0.0);
        transform(&self.local, &self.geographic, &mut geo)
            .map_err(|e| SiteError::Projection(e.to_string()))?;
        let (std_e, std_n) = match covariance {
            Some(c) => {
                let (ex1, nx1) = grid(x + 1.0, y)?;
                let (ex0, nx0) = grid(x - 1.0, y)?;
                let (ey1, ny1) = grid(x, y + 1.0)?;
                let (ey0, ny0) = grid(x, y - 1.0)?;
                let j = [
                    [(ex1 - ex0) / 2.0, (ey1 - ey0) / 2.0],
                    [(nx1 - nx0) / 2.0, (ny1 - ny0) / 2.0],
                ];
                let var = |r: [f64; 2]| {
                    r[0] * r[0] * c[0][0] + 2.0 * r[0] * r[1] * c[0][1] + r[1] * r[1] * c[1][1]
                };
                let s = |v: f64| (v.is_finite() && v >= 0.0).then(|| v.sqrt());
                (s(var(j[0])), s(var(j[1])))
            }
            None => (None, None),
        };
        Ok(Placed {
            easting_m: e,
            northing_m: n,
            easting_std_m: std_e,
            northing_std_m: std_n,
            lat_deg: geo.1 / DEG,
            lon_deg: geo.0 / DEG,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// pyproj 3 (PROJ 9) on WGS 84: (latitude, longitude) → EPSG:32633 and EPSG:32734, and the
    /// grid convergence and scale factor there (`Proj.get_factors`).
    const UTM33: [(f64, f64, f64, f64); 2] = [
        (52.0, 18.0, 705_928.918947, 5_765_288.254857),
        (52.0, 15.0, 500_000.0, 5_761_038.212590),
    ];
    const UTM34S: (f64, f64, f64, f64) = (-33.9, 18.4, 259_583.221660, 6_245_888.045441);
    /// At (52° N, 18° E) in zone 33: γ = 2.3648574712°, k = 1.0001206237.
    const GAMMA_DEG: f64 = 2.364_857_471_215_574;
    const K: f64 = 1.000_120_623_696_294;

    #[test]
    fn names_parse_and_round_trip() {
        for (s, c) in [
            ("local", Crs::Local),
            ("EPSG:4326", Crs::Geographic),
            (
                "EPSG:32633",
                Crs::Utm {
                    zone: 33,
                    south: false,
                },
            ),
            (
                "EPSG:32760",
                Crs::Utm {
                    zone: 60,
                    south: true,
                },
            ),
        ] {
            assert_eq!(Crs::parse(s), Some(c), "{s}");
            assert_eq!(Crs::parse(&c.name()), Some(c));
        }
        for bad in [
            "epsg:32633",
            "EPSG:+4326",
            " local",
            "EPSG:32600",
            "EPSG:32661",
            "EPSG:3857",
            "utm33",
            "EPSG:",
            "",
        ] {
            assert_eq!(Crs::parse(bad), None, "{bad}");
        }
        // 18° E begins zone 34 (12–18° E is 33).
        let north = |zone| Crs::Utm { zone, south: false };
        assert_eq!(Crs::utm_at(52.0, 17.9), north(33));
        assert_eq!(Crs::utm_at(52.0, 18.0), north(34));
        assert_eq!(
            Crs::utm_at(-33.9, 18.4),
            Crs::Utm {
                zone: 34,
                south: true
            }
        );
        assert_eq!(
            Crs::utm_at(10.0, -180.0),
            Crs::Utm {
                zone: 1,
                south: false
            }
        );
        assert_eq!(
            Crs::utm_at(10.0, 179.9),
            Crs::Utm {
                zone: 60,
                south: false
            }
        );
    }

    /// A survey given in lat/lon and the same one given in UTM: each point's grid coordinates
    /// are pyproj's to a millimetre, and its latitude and longitude come back to 10⁻⁹°.
    #[test]
    fn grid_coordinates_are_pyprojs() {
        let geo = Site::new(Crs::Geographic, [52.0, 16.5, 0.0])
            .unwrap()
            .unwrap();
        assert_eq!(
            geo.grid(),
            Crs::Utm {
                zone: 33,
                south: false
            }
        );
        for (lat, lon, e, n) in UTM33 {
            let mut p = [[lat, lon, 12.0]];
            geo.to_local(&mut p).unwrap();
            assert_eq!(p[0][2], 12.0);
            let placed = geo.place(p[0], None).unwrap();
            assert!((placed.easting_m - e).abs() < 1e-3, "{placed:?}");
            assert!((placed.northing_m - n).abs() < 1e-3, "{placed:?}");
            assert!((placed.lat_deg - lat).abs() < 1e-9 && (placed.lon_deg - lon).abs() < 1e-9);
        }
        let (lat, lon, e, n) = UTM34S;
        let utm = Site::new(
            Crs::Utm {
                zone: 34,
                south: true,
            },
            [e + 300.0, n - 200.0, 0.0],
        )
        .unwrap()
        .unwrap();
        let mut p = [[e, n, 0.0]];
        utm.to_local(&mut p).unwrap();
        let placed = utm.place(p[0], None).unwrap();
        assert!((placed.easting_m - e).abs() < 1e-6 && (placed.northing_m - n).abs() < 1e-6);
        assert!((placed.lat_deg - lat).abs() < 1e-8 && (placed.lon_deg - lon).abs() < 1e-8);
    }

    /// The local frame is true north and true metres at its origin: a metre north there is k
    /// metres of grid turned by the convergence γ (pyproj's), so an isotropic σ of 1 cm is
    /// k cm on both grid axes, and a σ along north alone shows on easting as k σ sin γ.
    #[test]
    fn the_local_frame_turns_into_the_grid_by_the_convergence() {
        let (_, _, e, n) = UTM33[0];
        let site = Site::new(
            Crs::Utm {
                zone: 33,
                south: false,
            },
            [e, n, 0.0],
        )
        .unwrap()
        .unwrap();
        let origin = site.origin_deg();
        assert!((origin[0] - 52.0).abs() < 1e-9 && (origin[1] - 18.0).abs() < 1e-9);
        let at = |x: f64, y: f64| site.place([x, y, 0.0], None).unwrap();
        let (o, north) = (at(0.0, 0.0), at(0.0, 1.0));
        let (de, dn) = (
            north.easting_m - o.easting_m,
            north.northing_m - o.northing_m,
        );
        let gamma = (-de).atan2(dn).to_degrees();
        assert!((gamma - GAMMA_DEG).abs() < 1e-6, "γ {gamma}");
        assert!((de.hypot(dn) - K).abs() < 1e-8);
        let iso = site
            .place([0.0, 0.0, 0.0], Some([[1e-4, 0.0], [0.0, 1e-4]]))
            .unwrap();
        assert!((iso.easting_std_m.unwrap() - 0.01 * K).abs() < 1e-9);
        assert!((iso.northing_std_m.unwrap() - 0.01 * K).abs() < 1e-9);
        let along = site
            .place([0.0, 0.0, 0.0], Some([[0.0, 0.0], [0.0, 1e-4]]))
            .unwrap();
        let want = 0.01 * K * GAMMA_DEG.to_radians().sin();
        assert!((along.easting_std_m.unwrap() - want).abs() < 1e-9);
    }

    #[test]
    fn positions_off_the_earth_are_refused() {
        let geo = Site::new(Crs::Geographic, [52.0, 16.5, 0.0])
            .unwrap()
            .unwrap();
        assert_eq!(
            geo.to_local(&mut [[95.0, 16.0, 0.0]]),
            Err((0, SiteError::OutOfRange))
        );
        assert!(Site::new(Crs::Geographic, [120.0, 0.0, 0.0]).is_err());
        assert!(Site::new(Crs::Local, [1.0, 2.0, 3.0]).unwrap().is_none());
    }
}
