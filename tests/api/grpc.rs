//! gRPC: health, reflection (v1 and v1alpha), and the stream.
use crate::helpers::*;
use magtensor::jobs::columns::{EstimateColumns, SampleColumns};
use magtensor::jobs::localize::{LocalizeResponse, Method};
use magtensor::jobs::simulate::SimulateResponse;
use magtensor::proto as pb;
use magtensor::wire::{estimate_from_proto, request};
use tokio_stream::StreamExt;

#[tokio::test]
async fn health_reports_serving() {
    let app = spawn_app().await;
    let mut h = tonic_health::pb::health_client::HealthClient::new(app.channel().await);
    let r = h
        .check(tonic_health::pb::HealthCheckRequest {
            service: "magtensor.v1.Magtensor".into(),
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
            names.contains(&"magtensor.v1.Magtensor".to_string()),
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
                "magtensor.v1.Magtensor".into(),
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
                .any(|s| s.name == "magtensor.v1.Magtensor")
        );
    }
}

#[tokio::test]
async fn the_stream_answers_each_batch_in_order_with_the_unary_numbers() {
    let app = spawn_app().await;
    let sim: SimulateResponse = app
        .post_json("/v1/simulate", &paper_line(0.005, 30))
        .await
        .json()
        .await
        .unwrap();
    let samples = samples_of(&sim);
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
    use pb::localize_stream_request::Kind;
    let mut msgs = vec![pb::LocalizeStreamRequest {
        kind: Some(Kind::Config(pb::StreamConfig {
            gradiometer: Some(request::gradiometer(&delta_h_gradiometer(0.005))),
            method: "nonlinear".into(),
            background_nt: None,
            sigma_nt: None,
        })),
    }];
    // Batches of 1, 4, 10 and 15 samples.
    let mut at = 0;
    for n in [1, 4, 10, 15] {
        let batch = samples[at..at + n].iter().map(request::sample).collect();
        msgs.push(pb::LocalizeStreamRequest {
            kind: Some(Kind::Samples(pb::SampleBatch {
                samples: batch,
                columns: None,
            })),
        });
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
    let sim: SimulateResponse = app
        .post_json("/v1/simulate", &paper_line(0.005, 30))
        .await
        .json()
        .await
        .unwrap();
    let samples = samples_of(&sim);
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
    use pb::localize_stream_request::Kind;
    let mut msgs = vec![pb::LocalizeStreamRequest {
        kind: Some(Kind::Config(pb::StreamConfig {
            gradiometer: Some(request::gradiometer(&g)),
            method: "euler".into(),
            background_nt: None,
            sigma_nt: None,
        })),
    }];
    for part in samples.chunks(7) {
        let c = SampleColumns::from_samples(part);
        msgs.push(pb::LocalizeStreamRequest {
            kind: Some(Kind::Samples(pb::SampleBatch {
                samples: vec![],
                columns: Some(request::sample_columns(&c)),
            })),
        });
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
