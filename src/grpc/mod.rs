//! The gRPC adapter: `magtensor.v1.MagtensorService` on tonic, its methods made from the
//! registry ([`crate::registry`]): every job a unary method (`unary`: the message converted
//! into the job's request, the job run on the pool, its answer converted back), every stream
//! job a bidirectional stream (`stream`: `LocalizeStream`, `TargetsStream`). A method is
//! routed by its path, `/magtensor.v1.MagtensorService/{Method}`, its name the job's in camel
//! case; an unknown one is UNIMPLEMENTED.

mod stream;
mod unary;

use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Instant;

use futures_util::future::BoxFuture;
use tonic::Status;
use tonic::body::Body;
use tonic::server::NamedService;

use crate::jobs::{Job, StreamJob};
use crate::pool::JobPool;
use crate::registry::{self, Visit, rpc_name};
use crate::wire::{FromProto, StreamProto, ToProto};

/// The service's name in the proto.
pub const SERVICE: &str = "magtensor.v1.MagtensorService";

/// One method: the call, from its HTTP/2 request to its answer.
type Method = Arc<
    dyn Fn(Shared, http::Request<Body>) -> BoxFuture<'static, http::Response<Body>> + Send + Sync,
>;

/// What every call has: the pool and the largest message it decodes.
#[derive(Clone)]
struct Shared {
    pool: JobPool,
    max_message_bytes: usize,
}

/// `magtensor.v1.MagtensorService` over the job pool.
#[derive(Clone)]
pub struct Service {
    shared: Shared,
    methods: Arc<HashMap<String, Method>>,
}

impl Service {
    /// The service over `pool`, decoding messages of up to `max_message_bytes`.
    pub fn new(pool: JobPool, max_message_bytes: usize) -> Self {
        struct Methods(HashMap<String, Method>);
        impl Visit for Methods {
            fn job<J>(&mut self)
            where
                J: Job,
                J::Request: FromProto,
                J::Answer: ToProto,
            {
                self.0.insert(
                    path(J::NAME),
                    Arc::new(|s, req| Box::pin(unary::call::<J>(s, req))),
                );
            }
            fn stream<S>(&mut self)
            where
                S: StreamJob + StreamProto,
            {
                self.0.insert(
                    path(S::NAME),
                    Arc::new(|s, req| Box::pin(stream::call::<S>(s, req))),
                );
            }
        }
        let mut m = Methods(HashMap::new());
        registry::visit(&mut m);
        Self {
            shared: Shared {
                pool,
                max_message_bytes,
            },
            methods: Arc::new(m.0),
        }
    }
}

/// A job's method path.
fn path(name: &str) -> String {
    format!("/{SERVICE}/{}", rpc_name(name))
}

impl NamedService for Service {
    const NAME: &'static str = SERVICE;
}

impl tower::Service<http::Request<Body>> for Service {
    type Response = http::Response<Body>;
    type Error = Infallible;
    type Future = BoxFuture<'static, Result<Self::Response, Infallible>>;

    fn poll_ready(&mut self, _cx: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
        Poll::Ready(Ok(()))
    }

    fn call(&mut self, req: http::Request<Body>) -> Self::Future {
        match self.methods.get(req.uri().path()) {
            Some(method) => {
                let answer = method(self.shared.clone(), req);
                Box::pin(async move { Ok(answer.await) })
            }
            None => Box::pin(async {
                Ok(
                    Status::unimplemented("no such method of magtensor.v1.MagtensorService")
                        .into_http(),
                )
            }),
        }
    }
}

/// Count a finished call once, labelled with its gRPC status (`code`: "OK",
/// "InvalidArgument", …), and its duration.
fn record(method: &str, start: Instant, result: &Result<impl Sized, Status>) {
    let code = match result {
        Ok(_) => "OK".to_string(),
        Err(s) => format!("{:?}", s.code()),
    };
    let method = method.to_string();
    metrics::counter!("magtensor_grpc_requests_total", "method" => method.clone(), "code" => code)
        .increment(1);
    metrics::histogram!("magtensor_grpc_request_duration_seconds", "method" => method)
        .record(start.elapsed().as_secs_f64());
}
