//! What an estimate is worth: the reported uncertainties against the spread of many noise
//! draws (the reference is the draws themselves, not the propagation), the `uncertain` status,
//! and the predicted error of an offset that Euler ignores.
use crate::helpers::*;
use magtensor::jobs::columns::SampleColumns;
use magtensor::jobs::localize::{LocalizeRequest, LocalizeResponse};
use magtensor::jobs::simulate::{NoiseSpec, SimulateRequest, StationSpec};
use magtensor::jobs::survey::{BackgroundSpec, Method};
use magtensor::jobs::{Estimate, GradiometerSpec, Status};
use magtensor::wire::client::request;
use magtensor::wire::pb;

/// `n` copies of one station, with seeded noise σ (nT) or none.
fn repeated_station(
    gradiometer: GradiometerSpec,
    at: [f64; 3],
    heading_deg: f64,
    n: usize,
    sigma_nt: Option<f64>,
) -> SimulateRequest {
    SimulateRequest {
        gradiometer,
        source: Some(paper_source()),
        sources: None,
        line: None,
        lines: None,
        background_drift_nt_per_s: None,
        speed_m_s: None,
        method: Default::default(),
        background: None,
        window: None,
        stations: Some(vec![
            StationSpec {
                position_m: at,
                heading_deg: Some(heading_deg),
                attitude_deg: None,
            };
            n
        ]),
        noise: sigma_nt.map(|sigma_nt| NoiseSpec {
            sigma_nt,
            seed: 7,
            ..Default::default()
        }),
        background_nt: None,
        skip_estimates: false,
    }
}

/// Per axis, the RMS of (estimate − reference)/std over the estimates, and the empirical
/// covariance of the positions about the reference against the mean reported one (relative
/// Frobenius distance).
fn honesty(estimates: &[&Estimate], reference: [f64; 3]) -> ([f64; 3], f64) {
    let n = estimates.len() as f64;
    let mut ratio = [0.0; 3];
    let mut empirical = [[0.0; 3]; 3];
    let mut reported = [[0.0; 3]; 3];
    for e in estimates {
        let p = e.source_position_m.unwrap();
        let std = e.position_std_m.expect("standard errors");
        let cov = e.position_covariance_m2.expect("covariance");
        let d: Vec<f64> = (0..3).map(|i| p[i] - reference[i]).collect();
        for i in 0..3 {
            ratio[i] += (d[i] / std[i]).powi(2) / n;
            for j in 0..3 {
                empirical[i][j] += d[i] * d[j] / n;
                reported[i][j] += cov[i][j] / n;
            }
            // The covariance's diagonal is the standard errors squared.
            assert!((cov[i][i] - std[i] * std[i]).abs() <= 1e-9 * cov[i][i]);
        }
    }
    let frob = |m: &[[f64; 3]; 3]| m.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
    let mut diff = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            diff[i][j] = empirical[i][j] - reported[i][j];
        }
    }
    (ratio.map(f64::sqrt), frob(&diff) / frob(&reported))
}

/// Euler with `sigma_nt`, over 400 noise draws at one station (offsets corrected): the error
/// against the noise-free estimate divided by the reported standard error has an RMS near 1 on
/// every axis, and the spread's covariance is the reported one. The columns carry the same
/// numbers; `simulate`, which knows its noise, reports the nominal Euler's uncertainty, just as
/// honest.
#[tokio::test]
async fn euler_standard_errors_are_the_spread_of_noise_draws() {
    let app = spawn_app().await;
    let g = delta_h_gradiometer(0.005);
    let (at, heading) = ([-150.0, 20.0, 100.0], 30.0);
    let clean = simulate(&app, &repeated_station(g.clone(), at, heading, 1, None)).await;
    let noisy = simulate(
        &app,
        &repeated_station(g.clone(), at, heading, 400, Some(0.05)),
    )
    .await;
    let mut req = localize_request(samples_of(&clean), g.clone(), Method::Euler, false);
    let reference: LocalizeResponse = localize(&app, &req).await;
    // No σ, no uncertainty: Euler does not make one up.
    let r0 = &reference.estimates[0];
    assert!(r0.position_std_m.is_none() && r0.position_covariance_m2.is_none());
    assert!(r0.diagnostics.sigma_nt.is_none());
    req.samples = samples_of(&noisy);
    req.sigma_nt = Some(0.05);
    let out: LocalizeResponse = localize(&app, &req).await;
    let located: Vec<&Estimate> = out.estimates.iter().collect();
    assert!(located.iter().all(|e| e.status == Status::Ok));
    assert!(located.iter().all(|e| e.diagnostics.sigma_nt == Some(0.05)));
    let (ratio, cov) = honesty(&located, r0.source_position_m.unwrap());
    for r in ratio {
        assert!((0.85..1.2).contains(&r), "RMS error/std per axis {ratio:?}");
    }
    assert!(cov < 0.3, "empirical vs reported covariance: {cov}");
    // The moment too: RMS of error/std per axis.
    let m0 = r0.moment_am2.unwrap();
    for (i, m0i) in m0.iter().enumerate() {
        let rms = (located
            .iter()
            .map(|e| ((e.moment_am2.unwrap()[i] - m0i) / e.moment_std_am2.unwrap()[i]).powi(2))
            .sum::<f64>()
            / located.len() as f64)
            .sqrt();
        assert!((0.85..1.2).contains(&rms), "moment axis {i}: {rms}");
    }
    // The same job as columns: the same standard errors and covariances.
    req.sample_columns = Some(SampleColumns::from_samples(&req.samples));
    req.samples.clear();
    let cols: LocalizeResponse = localize(&app, &req).await;
    let cols = cols.estimate_columns.unwrap();
    assert_eq!(cols.position_covariance_m2.len(), 9 * 400);
    assert_columns_match_rows(&cols, &out.estimates);
    for (i, e) in out.estimates.iter().enumerate() {
        let cov = e.position_covariance_m2.unwrap();
        let flat: Vec<f64> = cov.iter().flatten().copied().collect();
        assert_eq!(cols.position_covariance_m2[9 * i..9 * i + 9], flat[..]);
        assert_eq!(cols.sigma_nt[i], 0.05);
        assert_eq!(cols.sigma_dof[i], 0);
    }
    // simulate's own estimates: nominal Euler (Δh ignored), σ of the noise.
    let sim: Vec<&Estimate> = noisy
        .samples
        .iter()
        .map(|s| s.estimate.as_ref().unwrap())
        .collect();
    let sim_ref = clean.samples[0].estimate.as_ref().unwrap();
    assert!(sim_ref.position_std_m.is_none(), "no noise, no uncertainty");
    let (ratio, cov) = honesty(&sim, sim_ref.source_position_m.unwrap());
    for r in ratio {
        assert!(
            (0.85..1.2).contains(&r),
            "simulate: RMS error/std {ratio:?}"
        );
    }
    assert!(cov < 0.3, "simulate: {cov}");
}

/// The nonlinear fit with σ estimated from its own residuals (12 readings − 6 parameters =
/// 6 degrees of freedom), over 150 draws: the error against the true source divided by the
/// reported standard error has an RMS within 0.8–1.6 — about 1, because the standard errors
/// carry Student's factor √(6/4) for a σ known from six residuals.
#[tokio::test]
async fn nonlinear_standard_errors_with_sigma_from_residuals_are_honest() {
    let app = spawn_app().await;
    let g = delta_h_gradiometer(0.005);
    let noisy = simulate(
        &app,
        &repeated_station(g.clone(), [-100.0, 20.0, 100.0], 0.0, 150, Some(0.05)),
    )
    .await;
    let req = localize_request(samples_of(&noisy), g, Method::Nonlinear, false);
    let out: LocalizeResponse = localize(&app, &req).await;
    let located: Vec<&Estimate> = out.estimates.iter().collect();
    assert!(located.iter().all(|e| e.status == Status::Ok));
    assert!(located.iter().all(|e| e.diagnostics.sigma_dof == Some(6)));
    // σ̂ from six residuals scatters about the true 0.05 nT.
    let mean_sigma: f64 = located
        .iter()
        .map(|e| e.diagnostics.sigma_nt.unwrap().powi(2))
        .sum::<f64>()
        / located.len() as f64;
    assert!(
        (0.8..1.25).contains(&(mean_sigma.sqrt() / 0.05)),
        "{mean_sigma}"
    );
    let (ratio, _) = honesty(&located, paper_source().position_m);
    for r in ratio {
        assert!((0.8..1.6).contains(&r), "RMS error/std per axis {ratio:?}");
    }
    // The job pools them: 150 estimates of ν = 6, σ within 7 % (3 sampling errors of 900
    // degrees of freedom) of the truth; the same over protobuf.
    let pooled = out.noise_estimate.expect("σ pooled over the job");
    assert_eq!((pooled.dof, pooled.estimates), (900, 150));
    assert!(
        (0.93..1.07).contains(&(pooled.sigma_nt / 0.05)),
        "pooled σ {}",
        pooled.sigma_nt
    );
    let pb_out: LocalizeResponse = app
        .post_protobuf::<_, pb::LocalizeResponse>("/v1/localize", &request::localize(&req))
        .await
        .into();
    assert_eq!(pb_out.noise_estimate, Some(pooled));
    // Told σ, the fits have a χ² and nothing is pooled.
    let told = LocalizeRequest {
        sigma_nt: Some(0.05),
        ..req
    };
    assert!(localize(&app, &told).await.noise_estimate.is_none());
}

/// 2 km from the source at σ = 50 pT Euler's estimate is `uncertain` (or `singular`); 100 m
/// away it is `ok`. The same statuses on every transport: JSON rows, protobuf columns, and a
/// gRPC stream of columns.
#[tokio::test]
async fn far_samples_are_uncertain_and_near_ones_ok() {
    let app = spawn_app().await;
    let g = nominal_gradiometer();
    let mut stations = vec![];
    for (x, y) in [
        (0.0, 20.0),
        (2000.0, 20.0),
        (-1400.0, 1400.0),
        (60.0, -40.0),
    ] {
        stations.push(StationSpec {
            position_m: [x, y, 100.0],
            heading_deg: Some(15.0),
            attitude_deg: None,
        });
    }
    let sim = simulate(
        &app,
        &SimulateRequest {
            lines: None,
            background_drift_nt_per_s: None,
            speed_m_s: None,
            method: Default::default(),
            background: None,
            window: None,
            stations: Some(stations),
            ..repeated_station(g.clone(), [0.0; 3], 0.0, 1, Some(0.05))
        },
    )
    .await;
    let mut req = localize_request(samples_of(&sim), g.clone(), Method::Euler, false);
    req.sigma_nt = Some(0.05);
    let out: LocalizeResponse = localize(&app, &req).await;
    let statuses: Vec<Status> = out.estimates.iter().map(|e| e.status).collect();
    let far = |s: &Status| matches!(s, Status::Uncertain | Status::Singular);
    assert_eq!(statuses[0], Status::Ok);
    assert_eq!(statuses[3], Status::Ok);
    assert!(far(&statuses[1]) && far(&statuses[2]), "{statuses:?}");
    for e in &out.estimates {
        if e.status == Status::Uncertain {
            let m = e.diagnostics.message.as_deref().unwrap();
            assert!(m.contains("max_relative_error"), "{m}");
            // The rule, from the reported numbers.
            let c = e.position_covariance_m2.unwrap();
            assert!((c[0][0] + c[1][1] + c[2][2]).sqrt() > 0.1 * e.range_m.unwrap());
        }
    }
    // The columns of protobuf over REST and of a gRPC stream carry the same statuses.
    let expect = statuses.clone();
    let mut cols_req = req.clone();
    cols_req.sample_columns = Some(SampleColumns::from_samples(&cols_req.samples));
    cols_req.samples.clear();
    let pb_out: pb::LocalizeResponse = app
        .post_protobuf("/v1/localize", &request::localize(&cols_req))
        .await;
    assert_eq!(pb_out.estimate_columns.unwrap().status, expect);
    let mut client = app.grpc().await;
    let msgs = vec![
        request::stream_config(&g, Method::Euler, &BackgroundSpec::None, Some(0.05)),
        request::column_batch(cols_req.sample_columns.clone().unwrap()),
    ];
    let mut stream = client
        .localize_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let reply = stream.message().await.unwrap().unwrap();
    assert_eq!(reply.estimate_columns.unwrap().status, expect);
    // A threshold of 10⁶ makes no sample uncertain; a threshold that is not > 0 is refused.
    req.max_relative_error = Some(1e6);
    let relaxed: LocalizeResponse = localize(&app, &req).await;
    assert!(
        relaxed
            .estimates
            .iter()
            .all(|e| e.status != Status::Uncertain)
    );
    req.max_relative_error = Some(0.0);
    let resp = app.post_json("/v1/localize", &req).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(
        body["errors"][0]["pointer"], "/max_relative_error",
        "{body}"
    );
}

/// Along the paper's line with Δh = 5 mm, the predicted location error of the ignored offset
/// agrees within 20 % with the error nominal Euler actually makes, both with and without its
/// finite-difference error (which the nominal instrument makes too), wherever that exceeds
/// 0.1 m.
#[tokio::test]
async fn the_predicted_error_of_an_ignored_offset_is_the_actual_one() {
    let app = spawn_app().await;
    let real = simulate(&app, &paper_line(0.005, 100)).await;
    let ideal = simulate(&app, &paper_line(0.0, 100)).await;
    let mut compared = 0;
    for (r, i) in real.samples.iter().zip(&ideal.samples) {
        let (r, i) = (r.estimate.as_ref().unwrap(), i.estimate.as_ref().unwrap());
        assert!(
            i.predicted_location_error_m.is_none(),
            "no offsets, nothing to predict"
        );
        let p = r.predicted_location_error_vector_m.unwrap();
        let (a, b) = (
            r.location_error_vector_m.unwrap(),
            i.location_error_vector_m.unwrap(),
        );
        let actual = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let actual_norm = norm(&actual, &[0.0; 3]);
        assert!((r.predicted_location_error_m.unwrap() - norm(&p, &[0.0; 3])).abs() < 1e-12);
        if actual_norm > 0.1 {
            compared += 1;
            assert!(
                norm(&p, &actual) <= 0.2 * actual_norm,
                "predicted {p:?} vs actual {actual:?}"
            );
            // And against nominal Euler's whole error, its finite-difference part included.
            assert!(norm(&p, &a) <= 0.2 * norm(&a, &[0.0; 3]), "{p:?} vs {a:?}");
        }
    }
    assert!(compared >= 20, "{compared} stations compared");
}
