//! `localize`: raw four-sensor readings to source estimates, per sample (Euler with the
//! first-order offset correction, or the nonlinear fit at the sensors' real positions) and,
//! when asked, one joint fit of a single source to every sample, optionally with the
//! background. A sample that cannot be localised gets its own status; it does not fail the job.
//!
//! The set-up, the batch of samples and the window fits are the survey floor's
//! ([`crate::jobs::survey`]), which targets and simulate stand on too.
//!
//! - [`request`]: the contract (request, answer, joint fit).
//! - [`pipeline`]: the one way a job runs — validated samples through the set-up into a sink.
//! - [`sinks`]: the estimates as rows and as columns; [`json`]: as the JSON answer, written
//!   while the job runs.
//! - [`stream`]: a stream of batches (a config, then samples as they are recorded).
//! - `joint`: the joint fit.

mod joint;
pub mod json;
pub mod pipeline;
pub mod request;
pub mod sinks;
pub mod stream;

pub use pipeline::{Extras, Prepared, RunSink, Sink, prepare, run};
pub use request::{JointFit, LocalizeRequest, LocalizeResponse};
pub use sinks::{Columns, Rows};

use crate::jobs::survey::Method;
use crate::jobs::{JobContext, JobError};

/// The title of a localize request's problems.
const TITLE: &str = "invalid localize request";

/// The localize job.
pub struct Localize;

impl crate::jobs::Job for Localize {
    type Request = LocalizeRequest;
    type Answer = LocalizeResponse;
    const NAME: &'static str = "localize";
    const INVALID: &'static str = TITLE;
    /// Measured 2.5 (a 15 MB JSON body) and 4.8 (a 15 MB protobuf columns body answered in
    /// JSON) at rest-less peak RSS per byte (`scripts/memory.sh`).
    const HELD_PER_BODY_BYTE: [f64; 2] = [3.0, 5.0];
    const SUMMARY: &'static str =
        "Locate the source from raw four-sensor readings, per sample and optionally jointly.";
    const ANSWER: &'static str = "One estimate per sample, and the joint fit if asked";
    const EXAMPLE: Option<(&'static str, &'static str)> = Some((
        "one_sample_nonlinear",
        include_str!("../../../examples/localize.json"),
    ));

    fn exclusive_fields() -> Option<serde_json::Value> {
        Some(crate::jobs::columns::samples_or_columns())
    }

    fn run(req: LocalizeRequest, ctx: &JobContext) -> Result<LocalizeResponse, JobError> {
        localize(req, ctx)
    }

    fn is_cheap(req: &LocalizeRequest) -> bool {
        req.method == Method::Euler && !req.joint && req.len() <= 16
    }

    fn size(req: &LocalizeRequest) -> usize {
        req.len()
    }

    /// The samples, the bulk of a large body, parsed on every core.
    fn parse_json_parallel(body: bytes::Bytes) -> Result<LocalizeRequest, bytes::Bytes> {
        match crate::json::parse_runs::<LocalizeRequest, crate::jobs::SampleSpec>(&body, "samples")
        {
            Some((mut req, runs)) => {
                // The body goes before the runs are joined: the peak is one copy of the
                // samples less.
                drop(body);
                req.samples = crate::json::concat(runs);
                Ok(req)
            }
            None => Err(body),
        }
    }

    /// Samples as objects: the answer written run by run as the estimates are made.
    fn run_json(
        req: LocalizeRequest,
        ctx: &JobContext,
    ) -> Result<Result<Vec<bytes::Bytes>, JobError>, LocalizeRequest> {
        if req.sample_columns.is_some() {
            return Err(req);
        }
        Ok(json::answer(req, ctx, json::JSON_RUN))
    }
}

/// Run a localize job: the estimates as rows or as columns, as the samples came.
pub fn localize(req: LocalizeRequest, ctx: &JobContext) -> Result<LocalizeResponse, JobError> {
    let job = prepare(req, ctx)?;
    if job.batch.is_columnar() {
        job.run(Columns::new(0), ctx)
    } else {
        job.run(Rows, ctx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::check::sample_si;
    use crate::jobs::columns::{EstimateColumns, IndexedMessage, SampleColumns};
    use crate::jobs::survey::{BackgroundSpec, Batch, Setup, Terms};
    use crate::jobs::{Limits, SampleSpec, Status};

    /// The pipeline's estimates — Euler in vector lanes, four samples a call, as rows and as
    /// columns — are those of `Setup::estimate` one sample at a time, bit for bit: located and
    /// singular samples, Euler and nonlinear.
    #[test]
    fn the_pipelines_estimates_are_those_of_one_sample_at_a_time() {
        let base: LocalizeRequest =
            serde_json::from_str(include_str!("../../../examples/localize.json")).unwrap();
        let r0 = base.samples[0];
        let specs: Vec<SampleSpec> = (0..200)
            .map(|i| {
                let f = match i % 7 {
                    3 => 0.0,   // nothing read: singular
                    5 => 1e300, // the determinant overflows: singular too
                    _ => 1.0 + 0.01 * i as f64,
                };
                SampleSpec {
                    position_m: [i as f64, 20.0, 100.0],
                    // Runs of three equal headings: the rotation is kept, then changed.
                    heading_deg: Some(11.0 * (i / 3) as f64),
                    attitude_deg: None,
                    readings_nt: r0.readings_nt.map(|r| r.map(|x| x * f)),
                    line: None,
                    time_s: None,
                }
            })
            .collect();
        let ctx = JobContext::new(Limits::default());
        for (method, sigma) in [
            (Method::Euler, None),
            (Method::Euler, Some(0.01)),
            (Method::Nonlinear, None),
        ] {
            let terms = Terms {
                background: Some(BackgroundSpec::None),
                sigma_nt: sigma,
                ..Terms::default()
            };
            let setup = Setup::new(&base.gradiometer, method, &terms, "", "t").unwrap();
            let batch = Batch::rows(specs.clone(), "/samples", 10, "t");
            let fast = run(&setup, &batch, Columns::new(10), &ctx, || Ok(None))
                .unwrap()
                .estimate_columns
                .unwrap();
            let rows = run(&setup, &batch, Rows, &ctx, || Ok(None)).unwrap();
            let mut slow = EstimateColumns::filled(200, setup.shape());
            let mut view = slow.view_mut();
            let mut messages = vec![];
            for (i, s) in specs.iter().enumerate() {
                let (p, r) = sample_si(s);
                let plain = setup.estimate(&p, &r);
                assert_eq!(rows.estimates[i], plain, "{method:?} {i}");
                if let Some(message) = view.set(i, &plain) {
                    messages.push(IndexedMessage {
                        index: 10 + i as u64,
                        message,
                    });
                }
            }
            slow.messages = messages;
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(fast.status, slow.status);
            assert_eq!(bits(&fast.source_position_m), bits(&slow.source_position_m));
            assert_eq!(bits(&fast.moment_am2), bits(&slow.moment_am2));
            assert_eq!(bits(&fast.range_m), bits(&slow.range_m));
            assert_eq!(
                bits(&fast.tensor_condition_number),
                bits(&slow.tensor_condition_number)
            );
            assert_eq!(bits(&fast.residual_rms_nt), bits(&slow.residual_rms_nt));
            assert_eq!(bits(&fast.position_std_m), bits(&slow.position_std_m));
            assert_eq!(
                bits(&fast.position_covariance_m2),
                bits(&slow.position_covariance_m2)
            );
            assert_eq!(bits(&fast.sigma_nt), bits(&slow.sigma_nt));
            assert_eq!(fast.sigma_dof, slow.sigma_dof);
            assert_eq!(
                fast.position_std_m.len(),
                if setup.shape().uncertainty { 600 } else { 0 }
            );
            assert_eq!(fast.iterations, slow.iterations);
            assert_eq!(fast.messages, slow.messages);
            // Both kinds are there, and every singular sample has its message.
            let count = |s: Status| fast.status.iter().filter(|x| **x == s).count();
            assert!(
                count(Status::Ok) + count(Status::Uncertain) > 100,
                "{method:?}"
            );
            assert_eq!(count(Status::Singular), 29 + 28, "{method:?}");
            assert!(fast.messages.len() >= 29 + 28);
        }
    }

    /// A number that is not finite fails the job naming it, wherever it is (first sample, a run
    /// in the middle, the last sample; each field), for both methods and both forms; Euler
    /// meets it on its way, the nonlinear method's runs are checked before they start.
    #[test]
    fn a_non_finite_number_fails_the_job_naming_it() {
        let mut base: LocalizeRequest =
            serde_json::from_str(include_str!("../../../examples/localize.json")).unwrap();
        let n = 300;
        let specs: Vec<SampleSpec> = (0..n)
            .map(|i| SampleSpec {
                position_m: [i as f64 - 150.0, 20.0, 100.0],
                heading_deg: Some(5.0),
                attitude_deg: None,
                ..base.samples[0]
            })
            .collect();
        base.samples = specs;
        let ctx = JobContext::new(Limits::default());
        for columns in [false, true] {
            let mut form = base.clone();
            if columns {
                form.sample_columns = Some(SampleColumns::from_samples(&form.samples));
                form.samples.clear();
            }
            for method in [Method::Euler, Method::Nonlinear] {
                let mut ok = form.clone();
                ok.method = method;
                let out = localize(ok, &ctx).unwrap();
                let len = out
                    .estimate_columns
                    .map_or(out.estimates.len(), |c| c.len());
                assert_eq!(len, n);
                // (sample, field, component) and the columns' (column, index).
                for (i, field, k, column, index) in [
                    (0, "position_m", 0, "position_m", 0),
                    (130, "heading_deg", 0, "heading_deg", 130),
                    (n - 1, "readings_nt", 11, "readings_nt", 12 * (n - 1) + 11),
                    (77, "readings_nt", 4, "readings_nt", 12 * 77 + 4),
                ] {
                    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                        let mut req = form.clone();
                        req.method = method;
                        let want = if let Some(cols) = req.sample_columns.as_mut() {
                            let c = match column {
                                "position_m" => &mut cols.position_m,
                                "heading_deg" => &mut cols.heading_deg,
                                _ => &mut cols.readings_nt,
                            };
                            c.make_mut()[index] = bad;
                            format!("/sample_columns/{column}/{index}")
                        } else {
                            let s = &mut req.samples[i];
                            match field {
                                "position_m" => {
                                    s.position_m[k] = bad;
                                    format!("/samples/{i}/position_m/{k}")
                                }
                                "heading_deg" => {
                                    s.heading_deg = Some(bad);
                                    format!("/samples/{i}/heading_deg")
                                }
                                _ => {
                                    s.readings_nt[k / 3][k % 3] = bad;
                                    format!("/samples/{i}/readings_nt/{}/{}", k / 3, k % 3)
                                }
                            }
                        };
                        let e = localize(req, &ctx).unwrap_err();
                        let at: Vec<&str> = e.errors.iter().map(|f| f.pointer.as_str()).collect();
                        assert_eq!(at, [want], "{columns} {method:?} {bad}");
                    }
                }
            }
        }
    }
}
