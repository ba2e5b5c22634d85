//! The one list of the service's jobs. Every transport iterates over it — REST's routes and
//! OpenAPI document, gRPC's methods and streams, the command line's job subcommands — so that
//! none of them names a job: a new job is a folder under `src/jobs`, its proto messages, its CLI
//! subcommand ([`CliJob`]) and one line here (docs/DESIGN.md, "Adding a job").

use crate::cli::job::CliJob;
use crate::jobs::calibrate::Calibrate;
use crate::jobs::localize::Localize;
use crate::jobs::localize::stream::Stream as LocalizeStream;
use crate::jobs::simulate::Simulate;
use crate::jobs::targets::Targets;
use crate::jobs::targets::stream::Feed as TargetsStream;
use crate::jobs::{Job, StreamJob};
use crate::wire::{FromProto, StreamProto, ToProto};

/// What a transport does with each job of the registry.
pub trait Visit {
    /// A job answered once per request.
    fn job<J>(&mut self)
    where
        J: Job + CliJob,
        J::Request: FromProto,
        J::Answer: ToProto;

    /// A job answered over a stream (gRPC).
    fn stream<S>(&mut self)
    where
        S: StreamJob + StreamProto;
}

/// Show every job to `v`, in the order the service lists them.
pub fn visit(v: &mut impl Visit) {
    v.job::<Simulate>();
    v.job::<Localize>();
    v.job::<Calibrate>();
    v.job::<Targets>();
    v.stream::<LocalizeStream>();
    v.stream::<TargetsStream>();
}

/// The names of the jobs and streams: [`Job::NAME`] and [`StreamJob::NAME`].
pub fn names() -> Vec<&'static str> {
    struct Names(Vec<&'static str>);
    impl Visit for Names {
        fn job<J>(&mut self)
        where
            J: Job,
            J::Request: FromProto,
            J::Answer: ToProto,
        {
            self.0.push(J::NAME);
        }
        fn stream<S>(&mut self)
        where
            S: StreamJob + StreamProto,
        {
            self.0.push(S::NAME);
        }
    }
    let mut n = Names(Vec::new());
    visit(&mut n);
    n.0
}

/// A name in `snake_case` as a gRPC method's `CamelCase`: "localize_stream" → "LocalizeStream".
pub fn rpc_name(name: &str) -> String {
    name.split('_')
        .map(|w| {
            let mut c = w.chars();
            c.next()
                .map(|f| f.to_ascii_uppercase().to_string() + c.as_str())
                .unwrap_or_default()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The registry's gRPC names are the proto's methods, every one of them, and no other.
    #[test]
    fn the_registry_names_every_method_of_the_proto() {
        let proto = include_str!("../proto/magtensor/v1/magtensor.proto");
        let mut declared: Vec<String> = proto
            .lines()
            .filter_map(|l| l.trim().strip_prefix("rpc "))
            .filter_map(|l| l.split('(').next())
            .map(|n| n.trim().to_string())
            .collect();
        let mut named: Vec<String> = names().iter().map(|n| rpc_name(n)).collect();
        declared.sort();
        named.sort();
        assert_eq!(named, declared);
        assert_eq!(rpc_name("targets_stream"), "TargetsStream");
    }
}
