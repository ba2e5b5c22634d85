//! gRPC: health, reflection (v1 and v1alpha), and the stream.
use crate::helpers::*;
use magtensor::jobs::columns::{EstimateColumns, SampleColumns};
use magtensor::jobs::localize::LocalizeResponse;
use magtensor::jobs::survey::{BackgroundSpec, Method};
use magtensor::wire::client::{estimate_from_proto, request};
use magtensor::wire::pb;
use tokio_stream::StreamExt;

#[tokio::test]
async fn health_reports_serving() {
    let app = spawn_app().await;
    let mut h = tonic_health::pb::health_client::HealthClient::new(app.channel().await);
    let r = h
        .check(tonic_health::pb::HealthCheckRequest {
            service: "magtensor.v1.MagtensorService".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        r.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
}

#[tokio::test]
async fn reflection_lists_the_services_in_v1_and_v1alpha() {
    let app = spawn_app().await;
    {
        use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
        use tonic_reflection::pb::v1::{
            ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        };
        let mut c = ServerReflectionClient::new(app.channel().await);
        let req = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut resp = c
            .server_reflection_info(tokio_stream::iter(vec![req]))
            .await
            .unwrap()
            .into_inner();
        let Some(MessageResponse::ListServicesResponse(list)) =
            resp.next().await.unwrap().unwrap().message_response
        else {
            panic!("no list");
        };
        let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
        assert!(
            names.contains(&"magtensor.v1.MagtensorService".to_string()),
            "{names:?}"
        );
        assert!(
            names.contains(&"grpc.health.v1.Health".to_string()),
            "{names:?}"
        );
        // And the file that defines a symbol, which a generic client needs to call it.
        let req = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::FileContainingSymbol(
                "magtensor.v1.MagtensorService".into(),
            )),
        };
        let mut resp = c
            .server_reflection_info(tokio_stream::iter(vec![req]))
            .await
            .unwrap()
            .into_inner();
        let Some(MessageResponse::FileDescriptorResponse(f)) =
            resp.next().await.unwrap().unwrap().message_response
        else {
            panic!("no descriptor");
        };
        assert!(!f.file_descriptor_proto.is_empty());
    }
    {
        use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse;
        use tonic_reflection::pb::v1alpha::{
            ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        };
        let mut c = ServerReflectionClient::new(app.channel().await);
        let req = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut resp = c
            .server_reflection_info(tokio_stream::iter(vec![req]))
            .await
            .unwrap()
            .into_inner();
        let Some(MessageResponse::ListServicesResponse(list)) =
            resp.next().await.unwrap().unwrap().message_response
        else {
            panic!("no list");
        };
        assert!(
            list.service
                .iter()
                .any(|s| s.name == "magtensor.v1.MagtensorService")
        );
    }
}

#[tokio::test]
async fn the_stream_answers_each_batch_in_order_with_the_unary_numbers() {
    let app = spawn_app().await;
    let samples = app.line_samples(0.005, 30).await;
    let unary: LocalizeResponse = app
        .post_json(
            "/v1/localize",
            &localize_request(
                samples.clone(),
                delta_h_gradiometer(0.005),
                Method::Nonlinear,
                false,
            ),
        )
        .await
        .json()
        .await
        .unwrap();
    let mut msgs = vec![request::stream_config(
        &delta_h_gradiometer(0.005),
        Method::Nonlinear,
        &BackgroundSpec::None,
        None,
    )];
    // Batches of 1, 4, 10 and 15 samples.
    let mut at = 0;
    for n in [1, 4, 10, 15] {
        msgs.push(request::batch(&samples[at..at + n]));
        at += n;
    }
    let mut client = app.grpc().await;
    let mut stream = client
        .localize_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let mut got = vec![];
    let mut firsts = vec![];
    while let Some(r) = stream.message().await.unwrap() {
        firsts.push(r.first_index);
        got.extend(r.estimates.iter().map(estimate_from_proto));
    }
    assert_eq!(firsts, vec![0, 1, 5, 15]);
    assert_eq!(got, unary.estimates);
}

#[tokio::test]
async fn a_stream_of_column_batches_gives_the_row_numbers() {
    let app = spawn_app().await;
    let samples = app.line_samples(0.005, 30).await;
    let g = delta_h_gradiometer(0.005);
    let rows: LocalizeResponse = app
        .post_json(
            "/v1/localize",
            &localize_request(samples.clone(), g.clone(), Method::Euler, false),
        )
        .await
        .json()
        .await
        .unwrap();
    let mut msgs = vec![request::stream_config(
        &g,
        Method::Euler,
        &BackgroundSpec::None,
        None,
    )];
    for part in samples.chunks(7) {
        msgs.push(request::column_batch(SampleColumns::from_samples(part)));
    }
    let mut client = app.grpc().await;
    let mut stream = client
        .localize_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let mut firsts = vec![];
    let mut got = EstimateColumns::default();
    while let Some(r) = stream.message().await.unwrap() {
        firsts.push(r.first_index);
        assert!(r.estimates.is_empty());
        got.append(r.estimate_columns.expect("columns answer columns"));
    }
    assert_eq!(firsts, vec![0, 7, 14, 21, 28]);
    assert_columns_match_rows(&got, &rows.estimates);
}

/// A batch that breaks a rule is answered with its problem in place of its estimates, and the
/// stream goes on: the batches after it are answered as if it had not been there, but for
/// their indices, which count every batch's samples.
#[tokio::test]
async fn an_invalid_batch_gets_its_problem_and_the_stream_goes_on() {
    let app = spawn_app().await;
    let samples = app.line_samples(0.0, 12).await;
    let g = nominal_gradiometer();
    let unary: LocalizeResponse = app
        .post_json(
            "/v1/localize",
            &localize_request(samples.clone(), g.clone(), Method::Euler, false),
        )
        .await
        .json()
        .await
        .unwrap();
    let mut bad_rows = samples[4..7].to_vec();
    bad_rows[1].readings_nt[2][1] = f64::NAN;
    let mut bad_columns = SampleColumns::from_samples(&samples[7..9]);
    bad_columns.position_m.make_mut().pop();
    let mut short = request::batch(&samples[9..10]);
    if let Some(magtensor::wire::pb::localize_stream_request::Kind::Batch(b)) = short.kind.as_mut()
        && let Some(magtensor::wire::pb::sample_batch::Input::Samples(list)) = b.input.as_mut()
    {
        list.samples[0].readings_nt.pop();
    }
    let msgs = vec![
        request::stream_config(&g, Method::Euler, &BackgroundSpec::None, None),
        request::batch(&samples[0..4]),
        request::batch(&bad_rows),
        request::column_batch(bad_columns),
        short,
        request::stream_config(&g, Method::Euler, &BackgroundSpec::None, None),
        request::batch(&samples[10..12]),
    ];
    let mut stream = app
        .grpc()
        .await
        .localize_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let mut replies = vec![];
    while let Some(r) = stream.message().await.unwrap() {
        replies.push(r);
    }
    let firsts: Vec<u64> = replies.iter().map(|r| r.first_index).collect();
    assert_eq!(firsts, vec![0, 4, 7, 9, 10, 10]);
    let problems: Vec<Option<Vec<String>>> = replies
        .iter()
        .map(|r| {
            r.error.as_ref().map(|p| {
                p.field_violations
                    .iter()
                    .map(|v| v.pointer.clone())
                    .collect()
            })
        })
        .collect();
    assert_eq!(
        problems,
        vec![
            None,
            Some(vec!["/samples/5/readings_nt/2/1".to_string()]),
            Some(vec!["/samples/columns/position_m".to_string()]),
            Some(vec!["/samples/9/readings_nt".to_string()]),
            Some(vec!["/config".to_string()]),
            None,
        ]
    );
    for r in &replies {
        if let Some(p) = &r.error {
            assert!(r.estimates.is_empty() && r.estimate_columns.is_none());
            assert!(!p.title.is_empty() && p.detail.contains(&p.field_violations[0].pointer));
        }
    }
    let got: Vec<_> = replies[0]
        .estimates
        .iter()
        .chain(&replies[5].estimates)
        .map(estimate_from_proto)
        .collect();
    let want: Vec<_> = unary.estimates[0..4]
        .iter()
        .chain(&unary.estimates[10..12])
        .cloned()
        .collect();
    assert_eq!(got, want);
}

/// A 100,000-sample answer as messages is 9.1 MB: over the 4 MiB a gRPC client takes by
/// default, and whole for a client whose limit is raised (as the README says to).
#[tokio::test]
async fn a_large_answer_needs_a_client_with_a_raised_message_limit() {
    let app = spawn_app().await;
    let base = app.line_samples(0.0, 100).await;
    let samples: Vec<_> = (0..100_000).map(|i| base[i % base.len()]).collect();
    let req = request::localize(&localize_request(
        samples,
        nominal_gradiometer(),
        Method::Euler,
        false,
    ));
    // A client with tonic's defaults (4 MiB, as grpcio's and grpc-go's).
    let client = pb::magtensor_service_client::MagtensorServiceClient::new(app.channel().await);
    let err = client.clone().localize(req.clone()).await.err();
    let err = err.expect("a 4 MiB client refuses the answer");
    assert!(
        err.message().contains("message length too large"),
        "{:?} {}",
        err.code(),
        err.message()
    );
    let out = client
        .max_decoding_message_size(64 << 20)
        .localize(req)
        .await
        .unwrap()
        .into_inner();
    assert_eq!(out.estimates.len(), 100_000);
    let size = prost::Message::encoded_len(&out);
    assert!(size > 4 << 20 && size < 16 << 20, "{size} bytes");
    assert_eq!(
        estimate_from_proto(&out.estimates[99_999]),
        estimate_from_proto(&out.estimates[99]),
    );
}
