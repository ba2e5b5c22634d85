//! Start the real server on a free port and build requests from the paper's scenario.
use magtensor::config::ServeConfig;
use magtensor::jobs::calibrate::{CalibrateRequest, Model, RotationSpec};
use magtensor::jobs::columns::EstimateColumns;
use magtensor::jobs::localize::LocalizeRequest;
use magtensor::jobs::simulate::{LineSpec, SimulateRequest, SimulateResponse};
use magtensor::jobs::survey::{BackgroundSpec, Method};
use magtensor::jobs::{DipoleSpec, Estimate, GradiometerSpec, SampleSpec};
use magtensor::startup::Application;
use magtensor::wire::pb::magtensor_service_client::MagtensorServiceClient;
use std::net::SocketAddr;
use tokio::sync::oneshot;
use tonic::transport::Channel;

pub struct TestApp {
    pub addr: SocketAddr,
    pub http: reqwest::Client,
    shutdown: Option<oneshot::Sender<()>>,
    pub server: Option<tokio::task::JoinHandle<std::io::Result<()>>>,
    /// The server's memory budget (`--max-inflight-bytes`).
    pub budget: magtensor::pool::Budget,
}

impl TestApp {
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{}", self.addr, path)
    }

    pub async fn grpc(&self) -> MagtensorServiceClient<Channel> {
        MagtensorServiceClient::connect(format!("http://{}", self.addr))
            .await
            .expect("gRPC connect")
            .max_decoding_message_size(usize::MAX)
    }

    pub async fn channel(&self) -> Channel {
        Channel::from_shared(format!("http://{}", self.addr))
            .unwrap()
            .connect()
            .await
            .unwrap()
    }

    /// Begin a graceful shutdown.
    pub fn shutdown(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
    }

    pub async fn post_json<T: serde::Serialize>(&self, path: &str, body: &T) -> reqwest::Response {
        self.http
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .expect("request")
    }

    /// POST a protobuf message asking for protobuf back, and decode the answer.
    pub async fn post_protobuf<M: prost::Message, R: prost::Message + Default>(
        &self,
        path: &str,
        msg: &M,
    ) -> R {
        let resp = self
            .http
            .post(self.url(path))
            .header("content-type", "application/x-protobuf")
            .header("accept", "application/x-protobuf")
            .body(msg.encode_to_vec())
            .send()
            .await
            .expect("request");
        assert_eq!(resp.headers()["content-type"], "application/x-protobuf");
        R::decode(resp.bytes().await.expect("body")).expect("protobuf answer")
    }

    pub async fn post_raw(
        &self,
        path: &str,
        content_type: &str,
        body: Vec<u8>,
    ) -> reqwest::Response {
        self.http
            .post(self.url(path))
            .header("content-type", content_type)
            .body(body)
            .send()
            .await
            .expect("request")
    }
}

impl Drop for TestApp {
    fn drop(&mut self) {
        self.shutdown();
    }
}

pub async fn spawn_app() -> TestApp {
    spawn_with(|_| {}).await
}

pub async fn spawn_with(tune: impl FnOnce(&mut ServeConfig)) -> TestApp {
    let mut config = ServeConfig::with_listen("127.0.0.1:0".parse().unwrap());
    tune(&mut config);
    let app = Application::build(&config).await.expect("build");
    let addr = app.local_addr().unwrap();
    let budget = app.budget();
    let (tx, rx) = oneshot::channel();
    let server = tokio::spawn(app.run_until(async move {
        let _ = rx.await;
    }));
    TestApp {
        addr,
        http: reqwest::Client::new(),
        shutdown: Some(tx),
        server: Some(server),
        budget,
    }
}

pub fn paper_source() -> DipoleSpec {
    DipoleSpec {
        position_m: [0.0; 3],
        moment_am2: [4.5e7, 1e5, 1e6],
    }
}

pub fn delta_h_gradiometer(dh: f64) -> GradiometerSpec {
    GradiometerSpec {
        half_baseline_m: 0.5,
        sensor_offsets_m: Some([[dh, 0.0, 0.0], [0.0; 3], [0.0; 3], [0.0; 3]]),
        sensor_gains: None,
        sensor_biases_nt: None,
        gains_frame: None,
    }
}

pub fn nominal_gradiometer() -> GradiometerSpec {
    GradiometerSpec {
        half_baseline_m: 0.5,
        sensor_offsets_m: None,
        sensor_gains: None,
        sensor_biases_nt: None,
        gains_frame: None,
    }
}

/// The paper's §4.1 line with Δh = `dh` and optional noise (nT).
pub fn paper_line(dh: f64, points: u64) -> SimulateRequest {
    SimulateRequest {
        gradiometer: delta_h_gradiometer(dh),
        source: Some(paper_source()),
        sources: None,
        line: Some(LineSpec {
            start_m: [-300.0, 20.0, 100.0],
            end_m: [300.0, 20.0, 100.0],
            points,
            heading_deg: None,
            attitude_deg: None,
        }),
        lines: None,
        background_drift_nt_per_s: None,
        speed_m_s: None,
        method: Default::default(),
        background: None,
        window: None,
        stations: None,
        noise: None,
        background_nt: None,
        skip_estimates: false,
    }
}

impl TestApp {
    /// The samples of the paper's line with Δh = `dh` m and `points` stations, as the server
    /// simulates them (noise-free).
    pub async fn line_samples(&self, dh: f64, points: u64) -> Vec<SampleSpec> {
        let sim: SimulateResponse = self
            .post_json("/v1/simulate", &paper_line(dh, points))
            .await
            .json()
            .await
            .unwrap();
        samples_of(&sim)
    }
}

pub fn samples_of(sim: &SimulateResponse) -> Vec<SampleSpec> {
    sim.samples.iter().map(|s| s.sample()).collect()
}

pub fn localize_request(
    samples: Vec<SampleSpec>,
    gradiometer: GradiometerSpec,
    method: Method,
    joint: bool,
) -> LocalizeRequest {
    LocalizeRequest {
        gradiometer,
        samples,
        sample_columns: None,
        method,
        window: None,
        joint,
        // A joint fit estimates the background by default; the per-sample methods are told
        // the readings hold the anomaly alone.
        background: (!joint).then_some(BackgroundSpec::None),
        background_nt: None,
        estimate_background: false,
        noise: None,
        sigma_nt: None,
        max_relative_error: None,
        min_p_value: None,
        lag: None,
    }
}

/// Noise-free rotation dataset at (20, 20, 100) m, 12 headings, from the core.
pub fn rotation_request(dh: f64, source: Option<DipoleSpec>, model: Model) -> CalibrateRequest {
    use magtensor::physics::calibration::{paper_headings, rotation_dataset};
    use magtensor::physics::{CrossGradiometer, Dipole, FieldModel, Vec3};
    let g = CrossGradiometer::with_delta_h(0.5, dh).unwrap();
    let src = Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6));
    let centre = Vec3::new(20.0, 20.0, 100.0);
    let data = rotation_dataset(
        &g,
        &FieldModel::single(src),
        &centre,
        &paper_headings(),
        None,
    )
    .unwrap();
    CalibrateRequest {
        gradiometer: nominal_gradiometer(),
        position_m: Some([20.0, 20.0, 100.0]),
        rotations: data
            .iter()
            .map(|r| RotationSpec {
                heading_deg: Some(r.heading_deg),
                attitude_deg: None,
                readings_nt: std::array::from_fn(|k| {
                    [
                        r.readings[k].x * 1e9,
                        r.readings[k].y * 1e9,
                        r.readings[k].z * 1e9,
                    ]
                }),
            })
            .collect(),
        source,
        model,
        background_nt: None,
        field_nt: None,
        field_magnitude_nt: None,
        noise: None,
    }
}

pub fn norm(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Columns hold, value for value, what the row form gives (bit-identical: the same code ran).
pub fn assert_columns_match_rows(cols: &EstimateColumns, rows: &[Estimate]) {
    assert_eq!(cols.len(), rows.len());
    let same = |col: &[f64], k: usize, row: Option<&[f64]>| match row {
        Some(v) => assert_eq!(&col[k * v.len()..(k + 1) * v.len()], v),
        None => assert!(col[k * 3..k * 3 + 3].iter().all(|x| x.is_nan())),
    };
    let one = |col: &[f64], k: usize, row: Option<f64>| match row {
        Some(v) => assert_eq!(col[k], v),
        None => assert!(col[k].is_nan()),
    };
    for (k, e) in rows.iter().enumerate() {
        assert_eq!(cols.status[k], e.status, "status of {k}");
        same(
            &cols.source_position_m,
            k,
            e.source_position_m.as_ref().map(|v| &v[..]),
        );
        same(&cols.moment_am2, k, e.moment_am2.as_ref().map(|v| &v[..]));
        one(&cols.range_m, k, e.range_m);
        one(
            &cols.tensor_condition_number,
            k,
            e.diagnostics.tensor_condition_number,
        );
        one(&cols.residual_rms_nt, k, e.diagnostics.residual_rms_nt);
        if !cols.position_std_m.is_empty() {
            same(
                &cols.position_std_m,
                k,
                e.position_std_m.as_ref().map(|v| &v[..]),
            );
            same(
                &cols.moment_std_am2,
                k,
                e.moment_std_am2.as_ref().map(|v| &v[..]),
            );
        }
        let message = cols
            .messages
            .iter()
            .find(|m| m.index == k as u64)
            .map(|m| m.message.clone());
        assert_eq!(message, e.diagnostics.message, "message of {k}");
    }
}

/// A simulate job over JSON that must succeed.
pub async fn simulate(app: &TestApp, req: &SimulateRequest) -> SimulateResponse {
    let resp = app.post_json("/v1/simulate", req).await;
    assert_eq!(resp.status(), 200);
    resp.json().await.unwrap()
}

/// A localize job over JSON that must succeed.
pub async fn localize(
    app: &TestApp,
    req: &magtensor::jobs::localize::LocalizeRequest,
) -> magtensor::jobs::localize::LocalizeResponse {
    let resp = app.post_json("/v1/localize", req).await;
    assert_eq!(resp.status(), 200);
    resp.json().await.unwrap()
}

/// The pointers of a JSON problem's field errors, in order.
pub fn problem_pointers(body: &serde_json::Value) -> Vec<String> {
    body["errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["pointer"].as_str().unwrap().to_string())
        .collect()
}

/// A calibrate job over REST JSON that must succeed: its answer.
pub async fn calibrate(
    app: &TestApp,
    req: &CalibrateRequest,
) -> magtensor::jobs::calibrate::CalibrateResponse {
    let resp = app.post_json("/v1/calibrate", req).await;
    let status = resp.status();
    let body = resp.text().await.unwrap();
    assert_eq!(status, 200, "{body}");
    serde_json::from_str(&body).unwrap()
}

/// The whole `/metrics` text.
pub async fn metrics_text(app: &TestApp) -> String {
    app.http
        .get(app.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}
