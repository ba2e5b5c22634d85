//! One generic unary method: the message converted into the job's request, the job run on the
//! pool (its size recorded), the answer converted back; a job error is its gRPC status. The
//! job's hold on the memory budget is taken by the message's size once tonic has decoded it,
//! grown to what the request asks, and given back with the answer.

use std::marker::PhantomData;
use std::time::Instant;

use futures_util::future::BoxFuture;
use tonic::body::Body;
use tonic::server::{Grpc, UnaryService};
use tonic::{Request, Response, Status};

use super::{Shared, record};
use crate::jobs::Job;
use crate::jobs::job::held_by_body;
use crate::registry::rpc_name;
use crate::telemetry::run_counted;
use crate::wire::codec::{ProtoCodec, status};
use crate::wire::{FromProto, ToProto};

type In<J> = <<J as Job>::Request as FromProto>::Proto;
type Out<J> = <<J as Job>::Answer as ToProto>::Proto;

/// Job `J` as a tonic unary service.
struct Unary<J> {
    shared: Shared,
    job: PhantomData<fn() -> J>,
}

impl<J> UnaryService<In<J>> for Unary<J>
where
    J: Job,
    J::Request: FromProto,
    J::Answer: ToProto,
{
    type Response = Out<J>;
    type Future = BoxFuture<'static, Result<Response<Out<J>>, Status>>;

    fn call(&mut self, request: Request<In<J>>) -> Self::Future {
        let pool = self.shared.pool.clone();
        Box::pin(async move {
            let start = Instant::now();
            let p = request.into_inner();
            let size = prost::Message::encoded_len(&p) as u64;
            let out = match pool.budget().hold(J::NAME, held_by_body::<J>(size, true)) {
                Err(e) => Err(e),
                Ok(mut held) => {
                    pool.run(J::NAME, move |ctx| {
                        let req = J::Request::from_proto(p)?;
                        held.grow_to(J::held_by_request(&req))?;
                        Ok(run_counted::<J, _>(req, |r| J::run(r, ctx))?.into_proto())
                    })
                    .await
                }
            };
            let out = out.map(Response::new).map_err(|e| status(&e));
            record(&rpc_name(J::NAME), start, &out);
            out
        })
    }
}

/// A call of job `J`'s method.
pub(super) async fn call<J>(shared: Shared, req: http::Request<Body>) -> http::Response<Body>
where
    J: Job,
    J::Request: FromProto,
    J::Answer: ToProto,
{
    let max = shared.max_message_bytes;
    let mut grpc = Grpc::new(ProtoCodec::<Out<J>, In<J>>::default())
        .apply_max_message_size_config(Some(max), Some(usize::MAX));
    grpc.unary(
        Unary::<J> {
            shared,
            job: PhantomData,
        },
        req,
    )
    .await
}
