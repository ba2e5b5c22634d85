//! The targets benchmarks: the survey of `targets` (lines one way over targets 2–8 m down)
//! and the dense site of `dense` (a UXO site: lines 1 m apart flown both ways over many small
//! objects just below the ground), timed in the process or over REST.

use magtensor::jobs::columns::SampleColumns;
use magtensor::jobs::{GradiometerSpec, SampleSpec};
use magtensor::physics::{CrossGradiometer, Dipole, FieldModel, Vec3};
use magtensor::wire::client::request;
use magtensor::wire::pb;
use prost::Message;
use serde_json::json;
use std::time::Instant;

/// Write a targets job's body to `out` (`loadgen body --job targets --lines L --points P
/// --targets K`): `format` is json (samples as objects), json-columns or protobuf-columns.
pub fn targets_body(req: magtensor::jobs::targets::TargetsRequest, format: &str, out: &str) {
    let bytes = match format {
        "json" => {
            let mut rows = req.clone();
            let cols = rows.sample_columns.take().expect("columns");
            rows.samples = (0..cols.len())
                .map(|i| {
                    let r: [f64; 12] = cols.readings_nt.read(12 * i);
                    SampleSpec {
                        position_m: cols.position_m.read(3 * i),
                        heading_deg: None,
                        attitude_deg: Some(cols.attitude_deg.read(3 * i)),
                        readings_nt: std::array::from_fn(|s| {
                            [r[3 * s], r[3 * s + 1], r[3 * s + 2]]
                        }),
                        line: cols
                            .line
                            .get(i)
                            .map(|l| magtensor::jobs::spec::LineId::Number(l as i64)),
                        time_s: cols.time_s.get(i),
                    }
                })
                .collect();
            serde_json::to_vec(&rows).expect("json")
        }
        "json-columns" => serde_json::to_vec(&req).expect("json"),
        "protobuf-columns" => request::targets(&req).encode_to_vec(),
        _ => {
            eprintln!("--format json|json-columns|protobuf-columns");
            std::process::exit(2);
        }
    };
    std::fs::write(out, &bytes).expect("write the body");
}

/// A survey for the targets job: `lines` lines along x, 2 m apart, of `points` samples 0.1 m
/// apart (ten samples a second at 1 m/s), over `count` dipoles 2–8 m below the sensors and
/// at least 20 m apart, the Earth's field drifting, white (0.05 nT), common-mode (0.1 nT) and
/// attitude (0.005°) noise; as protobuf-ready columns with each sample's line and time.
pub fn targets_survey(
    lines: usize,
    points: usize,
    count: usize,
    both_ways: bool,
) -> magtensor::jobs::targets::TargetsRequest {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let (length, width) = (0.1 * points as f64, 2.0 * lines as f64);
    let mut dipoles: Vec<Dipole> = Vec::new();
    while dipoles.len() < count {
        let p = Vec3::new(
            rng.random_range(10.0..length - 10.0),
            rng.random_range(5.0..width - 5.0),
            -rng.random_range(2.0..8.0),
        );
        if dipoles
            .iter()
            .all(|d| (d.position.xy() - p.xy()).norm() > 20.0)
        {
            let m = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ) * rng.random_range(5.0..50.0);
            dipoles.push(Dipole::new(p, m));
        }
    }
    let mut survey = Recorder::new(rng, lines * points);
    for l in 0..lines {
        let y = 2.0 * l as f64;
        // Only the dipoles that reach this line (their field within 60 m) are summed.
        let near: Vec<Dipole> = dipoles
            .iter()
            .filter(|d| (d.position.y - y).abs() < 60.0)
            .copied()
            .collect();
        let west = both_ways && l % 2 == 1;
        let heading = if west { 180.0 } else { 0.0 };
        for k in 0..points {
            let x = if west {
                0.1 * (points - 1 - k) as f64
            } else {
                0.1 * k as f64
            };
            let t = (l * points + k) as f64 * 0.1;
            let reach: Vec<Dipole> = near
                .iter()
                .filter(|d| (d.position.x - x).abs() < 60.0)
                .copied()
                .collect();
            survey.record(&reach, [x, y], heading, l, t);
        }
    }
    survey.request()
}

/// Whole targets jobs on `req`: over REST with protobuf columns (the body encoded once), or
/// in the process.
pub async fn targets_bench(
    addr: &str,
    req: magtensor::jobs::targets::TargetsRequest,
    reps: usize,
    in_process: bool,
) {
    use magtensor::jobs::{JobContext, Limits};
    let n = req.len();
    let body = request::targets(&req).encode_to_vec();
    let client = reqwest::Client::new();
    let mut seconds = Vec::new();
    let mut found = 0;
    // Each target's position standard errors (m, x y z).
    let mut stds: Vec<[f64; 3]> = Vec::new();
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        if in_process {
            let out =
                magtensor::jobs::targets::targets(req.clone(), &JobContext::new(Limits::default()))
                    .expect("targets job");
            found = out.targets.len();
            stds = out
                .targets
                .iter()
                .filter_map(|t| t.source.position_std_m)
                .collect();
        } else {
            let r = client
                .post(format!("http://{addr}/v1/targets"))
                .header("content-type", "application/x-protobuf")
                .header("accept", "application/x-protobuf")
                .body(body.clone())
                .send()
                .await
                .expect("send");
            assert_eq!(r.status(), 200, "status");
            let bytes = r.bytes().await.expect("body");
            let answer = pb::TargetsResponse::decode(bytes).expect("answer");
            found = answer.targets.len();
            stds = answer
                .targets
                .iter()
                .filter_map(|t| t.position_std_m.as_ref())
                .map(|v| [v.x, v.y, v.z])
                .collect();
        }
        seconds.push(t.elapsed().as_secs_f64());
    }
    seconds.sort_by(f64::total_cmp);
    // The median standard error of each axis over the targets found.
    let median: Vec<f64> = (0..3)
        .map(|a| {
            let mut v: Vec<f64> = stds.iter().map(|s| s[a]).collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        })
        .collect();
    println!(
        "{}",
        json!({"mode": if in_process { "targets-job" } else { "targets" }, "samples": n,
               "body_bytes": body.len(), "targets_found": found,
               "position_std_median_m": median, "reps": seconds.len(),
               "seconds_min": seconds[0], "seconds_median": seconds[seconds.len() / 2]})
    );
}

/// How far from an object of the dense site its field is drawn, m: at 50 m the largest
/// (5 A·m²) gives 4 pT, a tenth of the white noise (a field cut off nearer leaves a step in
/// the readings that no fit explains).
const FELT_M: f64 = 50.0;

/// A dense UXO site for the targets job: a square of `side_m` with lines along x 1 m apart
/// flown both ways (east, then west) at 1 m/s, a sample every 0.1 m (ten a second), the
/// sensors 0.5 m above flat ground; `per_ha` objects a hectare of 0.05–5 A·m² (log-uniform,
/// random directions) 0.2–1.5 m below the ground (0.7–2.0 m below the sensors) and at least
/// 3 m apart; the Earth's field drifting, white (0.05 nT), common-mode (0.1 nT) and attitude
/// (0.005°) noise. The request and the objects.
pub fn dense_survey(
    side_m: f64,
    per_ha: f64,
    seed: u64,
) -> (magtensor::jobs::targets::TargetsRequest, Vec<Dipole>) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let count = (per_ha * side_m * side_m / 10_000.0).round() as usize;
    let mut objects: Vec<Dipole> = Vec::new();
    let mut tries = 0;
    while objects.len() < count && tries < 100_000 {
        tries += 1;
        let p = Vec3::new(
            rng.random_range(1.0..side_m - 1.0),
            rng.random_range(1.0..side_m - 1.0),
            -0.5 - rng.random_range(0.2..1.5),
        );
        if objects
            .iter()
            .all(|d| (d.position.xy() - p.xy()).norm() > 3.0)
        {
            let dir = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let size = 10f64.powf(rng.random_range((0.05f64).log10()..(5.0f64).log10()));
            objects.push(Dipole::new(p, dir.normalize() * size));
        }
    }
    let lines = side_m as usize + 1;
    let points = (side_m / 0.1) as usize + 1;
    let mut survey = Recorder::new(rng, lines * points);
    let mut t = 0.0;
    for l in 0..lines {
        let y = l as f64;
        let east = l % 2 == 0;
        let near: Vec<Dipole> = objects
            .iter()
            .filter(|d| (d.position.y - y).abs() < FELT_M)
            .copied()
            .collect();
        for k in 0..points {
            let x = if east {
                0.1 * k as f64
            } else {
                side_m - 0.1 * k as f64
            };
            let heading = if east { 0.0 } else { 180.0 };
            let reach: Vec<Dipole> = near
                .iter()
                .filter(|d| (d.position.x - x).abs() < FELT_M)
                .copied()
                .collect();
            survey.record(&reach, [x, y], heading, l, t);
            t += 0.1;
        }
        t += 5.0;
    }
    (survey.request(), objects)
}

/// Whole targets jobs on a dense site (`dense_survey`) in the process: the time, the targets
/// listed, the objects found (a target within 0.5 m of one, horizontally) among those whose
/// dipole alone reaches the detection ratio at a sample (the detectable ones), the targets
/// that are no object, and how many were `ok`; with `--misses` on the command line, each
/// detectable object not found and each target not `ok` on stderr.
pub fn dense_bench(side_m: f64, per_ha: f64, reps: usize) {
    use magtensor::jobs::targets::TargetStatus;
    use magtensor::jobs::{JobContext, Limits};
    let (req, objects) = dense_survey(side_m, per_ha, 17);
    let n = req.len();
    let mut seconds = Vec::new();
    let mut answer = None;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        let out =
            magtensor::jobs::targets::targets(req.clone(), &JobContext::new(Limits::default()))
                .expect("targets job");
        seconds.push(t.elapsed().as_secs_f64());
        answer = Some(out);
    }
    let out = answer.expect("a job ran");
    seconds.sort_by(f64::total_cmp);
    let floor = out.summary.noise_floor_nt_per_m * 1e-9;
    let snr = out.summary.detect_snr;
    // An object is detectable when its own gradient at the nearest line's sensor height above
    // it reaches the ratio (the sample nearest above it, lines 1 m apart).
    let detectable: Vec<&Dipole> = objects
        .iter()
        .filter(|d| {
            let above = Vec3::new(d.position.x, d.position.y.round(), 0.0);
            let alone = FieldModel {
                dipoles: vec![**d],
                background: Vec3::zeros(),
            };
            alone.gradient(&above).norm() / floor >= snr
        })
        .collect();
    let near = |d: &Dipole| {
        out.targets.iter().any(|t| {
            let p = t.source.source_position_m;
            ((p[0] - d.position.x).powi(2) + (p[1] - d.position.y).powi(2)).sqrt() < 0.5
        })
    };
    let found = detectable.iter().filter(|d| near(d)).count();
    // `--misses`: the detectable objects not found and the targets not `ok`, on stderr.
    if std::env::args().any(|a| a == "--misses") {
        for d in &detectable {
            if !near(d) {
                let above = Vec3::new(d.position.x, d.position.y.round(), 0.0);
                let alone = FieldModel {
                    dipoles: vec![**d],
                    background: Vec3::zeros(),
                };
                let nearest = objects
                    .iter()
                    .filter(|o| o.position != d.position)
                    .map(|o| (o.position.xy() - d.position.xy()).norm())
                    .fold(f64::INFINITY, f64::min);
                eprintln!(
                    "MISSED at {:.1?} depth {:.2} |m| {:.2} snr {:.1} nearest obj {:.1} m",
                    d.position.as_slice(),
                    -d.position.z,
                    d.moment.norm(),
                    alone.gradient(&above).norm() / floor,
                    nearest
                );
            }
        }
        for t in &out.targets {
            if t.status != TargetStatus::Ok {
                eprintln!(
                    "NOTOK {:?} at {:.1?} |m| {:.2} own {:?} group {:?}",
                    t.status,
                    t.source.source_position_m,
                    (t.source.moment_am2.iter().map(|v| v * v).sum::<f64>()).sqrt(),
                    t.own,
                    t.group
                );
            }
        }
    }
    let false_targets = out
        .targets
        .iter()
        .filter(|t| {
            let p = t.source.source_position_m;
            objects.iter().all(|d| {
                ((p[0] - d.position.x).powi(2) + (p[1] - d.position.y).powi(2)).sqrt() >= 0.5
            })
        })
        .count();
    let ok = out
        .targets
        .iter()
        .filter(|t| t.status == TargetStatus::Ok)
        .count();
    println!(
        "{}",
        json!({"mode": "dense-job", "side_m": side_m, "samples": n, "objects": objects.len(),
               "detectable": detectable.len(), "found": found, "targets": out.targets.len(),
               "ok": ok, "false_targets": false_targets, "candidates": out.summary.candidates,
               "merged": out.summary.merged, "reps": seconds.len(),
               "seconds_min": seconds[0], "seconds_median": seconds[seconds.len() / 2]})
    );
}

/// A simulated survey's columns as they are recorded on the nominal cross (h = 0.5 m), the
/// Earth's field drifting (0.02, −0.01, 0.01 nT/s) and the noise both surveys draw: white
/// (0.05 nT) and common-mode (0.1 nT) on the readings, the reported attitude 0.005° off per
/// axis about roll 0.5°, pitch −1°.
struct Recorder {
    gradiometer: CrossGradiometer,
    rng: rand_chacha::ChaCha8Rng,
    position: Vec<f64>,
    attitude: Vec<f64>,
    readings: Vec<f64>,
    line: Vec<f64>,
    time: Vec<f64>,
}

impl Recorder {
    fn new(rng: rand_chacha::ChaCha8Rng, samples: usize) -> Self {
        Self {
            gradiometer: CrossGradiometer::nominal(0.5).expect("gradiometer"),
            rng,
            position: Vec::with_capacity(3 * samples),
            attitude: Vec::with_capacity(3 * samples),
            readings: Vec::with_capacity(12 * samples),
            line: Vec::with_capacity(samples),
            time: Vec::with_capacity(samples),
        }
    }

    /// One standard normal draw (Box–Muller).
    fn normal(&mut self) -> f64 {
        use rand::RngExt;
        let u: f64 = self.rng.random_range(1e-300..1.0);
        let v: f64 = self.rng.random_range(0.0..1.0);
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// A sample at `[x, y]` (m, z = 0) heading `heading` (degrees), on `line` at `t` s, over
    /// `dipoles`.
    fn record(&mut self, dipoles: &[Dipole], [x, y]: [f64; 2], heading: f64, line: usize, t: f64) {
        use magtensor::physics::Pose;
        let earth = Vec3::new(21000e-9, 1500e-9, -44000e-9);
        let drift = Vec3::new(0.02e-9, -0.01e-9, 0.01e-9);
        let pose = Pose::with_attitude(Vec3::new(x, y, 0.0), [0.5, -1.0, heading]);
        let model = FieldModel {
            dipoles: dipoles.to_vec(),
            background: earth + drift * t,
        };
        let r = self.gradiometer.readings(&model, &pose).expect("readings");
        let common = Vec3::new(self.normal(), self.normal(), self.normal()) * 0.1e-9;
        self.position.extend([x, y, 0.0]);
        let turn = [self.normal(), self.normal(), self.normal()].map(|d| 0.005 * d);
        self.attitude
            .extend([0.5 + turn[0], -1.0 + turn[1], heading + turn[2]]);
        for v in &r {
            for a in 0..3 {
                let n = self.normal();
                self.readings.push((v[a] + common[a] + 0.05e-9 * n) * 1e9);
            }
        }
        self.line.push(line as f64);
        self.time.push(t);
    }

    /// The targets request of the survey recorded, under its noise model.
    fn request(self) -> magtensor::jobs::targets::TargetsRequest {
        use magtensor::jobs::survey::NoiseModelSpec;
        let cols = SampleColumns {
            position_m: self.position.into(),
            attitude_deg: self.attitude.into(),
            readings_nt: self.readings.into(),
            line: self.line.into(),
            time_s: self.time.into(),
            ..SampleColumns::default()
        };
        magtensor::jobs::targets::TargetsRequest {
            gradiometer: GradiometerSpec::nominal(0.5),
            samples: vec![],
            sample_columns: Some(cols),
            background: None,
            noise: Some(NoiseModelSpec {
                sigma_common_nt: Some(0.1),
                attitude_sigma_deg: Some(0.005),
                ..NoiseModelSpec::white(0.05)
            }),
            sigma_nt: None,
            detect_snr: None,
            false_alarms: None,
            max_targets: None,
            min_p_value: None,
            lag: None,
            sensor_height_m: None,
            crs: None,
        }
    }
}
