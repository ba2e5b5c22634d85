//! The JSON answer of a localize job of sample objects, written while the job runs: a localize
//! [`Sink`](super::Sink) beside the rows and columns sinks, a buffer a run of samples.
//!
//! JSON of the per-sample estimate written by hand, byte for byte what serde_json writes for
//! it (test below): keys as literals instead of escaped one character at a time, numbers by
//! serde_json's own formatter. It is the answer of every sample of a JSON `localize`, so its
//! cost is most of the answer's.

use serde_json::ser::{CompactFormatter, Formatter};

use bytes::Bytes;

use crate::jobs::{Diagnostics, Estimate, JobContext, JobError, JobErrorKind, Status, V3};

/// `e` as serde_json writes it (`serde_json::to_writer(out, e)`), appended to `out`.
pub fn estimate(out: &mut Vec<u8>, e: &Estimate) {
    out.extend_from_slice(match e.status {
        Status::Ok => b"{\"status\":\"ok\"",
        Status::Uncertain => b"{\"status\":\"uncertain\"",
        Status::Inconsistent => b"{\"status\":\"inconsistent\"",
        Status::Singular => b"{\"status\":\"singular\"",
        Status::Failed => b"{\"status\":\"failed\"",
    });
    opt3(out, b",\"source_position_m\":", &e.source_position_m);
    opt3(out, b",\"moment_am2\":", &e.moment_am2);
    opt(out, b",\"range_m\":", e.range_m);
    opt3(out, b",\"position_std_m\":", &e.position_std_m);
    opt3(out, b",\"moment_std_am2\":", &e.moment_std_am2);
    if let Some([a, b, c]) = &e.position_covariance_m2 {
        out.extend_from_slice(b",\"position_covariance_m2\":[");
        row(out, a);
        out.push(b',');
        row(out, b);
        out.push(b',');
        row(out, c);
        out.push(b']');
    }
    out.extend_from_slice(b",\"diagnostics\":");
    diagnostics(out, &e.diagnostics);
    opt(out, b",\"location_error_m\":", e.location_error_m);
    opt(out, b",\"moment_error_am2\":", e.moment_error_am2);
    opt3(
        out,
        b",\"location_error_vector_m\":",
        &e.location_error_vector_m,
    );
    opt3(
        out,
        b",\"moment_error_vector_am2\":",
        &e.moment_error_vector_am2,
    );
    opt(
        out,
        b",\"predicted_location_error_m\":",
        e.predicted_location_error_m,
    );
    opt3(
        out,
        b",\"predicted_location_error_vector_m\":",
        &e.predicted_location_error_vector_m,
    );
    if let Some(w) = &e.window {
        // A window method's: one sub-object a sample, its cost beside the window's fit.
        out.extend_from_slice(b",\"window\":");
        let _ = serde_json::to_writer(&mut *out, w);
    }
    out.push(b'}');
}

#[inline(always)]
fn row(out: &mut Vec<u8>, [a, b, c]: &V3) {
    out.push(b'[');
    number(out, *a);
    out.push(b',');
    number(out, *b);
    out.push(b',');
    number(out, *c);
    out.push(b']');
}

fn diagnostics(out: &mut Vec<u8>, d: &Diagnostics) {
    out.push(b'{');
    let start = out.len();
    // Each present field after the first is preceded by a comma.
    let key = |out: &mut Vec<u8>, k: &[u8]| {
        if out.len() > start {
            out.push(b',');
        }
        out.extend_from_slice(k);
    };
    if let Some(x) = d.tensor_condition_number {
        key(out, b"\"tensor_condition_number\":");
        number(out, x);
    }
    if let Some(x) = d.residual_rms_nt {
        key(out, b"\"residual_rms_nt\":");
        number(out, x);
    }
    if let Some(n) = d.iterations {
        key(out, b"\"iterations\":");
        let _ = CompactFormatter.write_u32(out, n);
    }
    if let Some(b) = d.converged {
        key(out, b"\"converged\":");
        out.extend_from_slice(if b { b"true" } else { b"false" });
    }
    if let Some(x) = d.sigma_nt {
        key(out, b"\"sigma_nt\":");
        number(out, x);
    }
    if let Some(n) = d.sigma_dof {
        key(out, b"\"sigma_dof\":");
        let _ = CompactFormatter.write_u32(out, n);
    }
    if let Some(x) = d.fit.chi2 {
        key(out, b"\"chi2\":");
        number(out, x);
    }
    if let Some(n) = d.fit.dof {
        key(out, b"\"dof\":");
        let _ = CompactFormatter.write_u32(out, n);
    }
    if let Some(x) = d.fit.p_value {
        key(out, b"\"p_value\":");
        number(out, x);
    }
    if let Some(m) = &d.message {
        key(out, b"\"message\":");
        string(out, m);
    }
    out.push(b'}');
}

// Inlined where they are called, so that each key is a copy of known length, not a call.
#[inline(always)]
fn opt(out: &mut Vec<u8>, key: &[u8], x: Option<f64>) {
    if let Some(x) = x {
        out.extend_from_slice(key);
        number(out, x);
    }
}

#[inline(always)]
fn opt3(out: &mut Vec<u8>, key: &[u8], v: &Option<V3>) {
    if let Some(v) = v {
        out.extend_from_slice(key);
        row(out, v);
    }
}

/// As serde_json: a finite number by its formatter, anything else `null`.
fn number(out: &mut Vec<u8>, x: f64) {
    if x.is_finite() {
        // Writing into a Vec cannot fail.
        let _ = CompactFormatter.write_f64(out, x);
    } else {
        out.extend_from_slice(b"null");
    }
}

/// A JSON string, escaped as serde_json escapes it (by serde_json: messages are rare).
fn string(out: &mut Vec<u8>, s: &str) {
    let _ = serde_json::to_writer(out, s);
}

/// Samples a run of the JSON answer.
pub const JSON_RUN: usize = 4096;

/// `localize` answered in JSON, `run` samples at a time: exactly serde_json's encoding of
/// `localize(req)`'s response (the objects form; test below).
pub fn answer(
    req: crate::jobs::localize::LocalizeRequest,
    ctx: &JobContext,
    run: usize,
) -> Result<Vec<Bytes>, JobError> {
    super::prepare(req, ctx)?.run(JsonWriter { run }, ctx)
}

/// The localize sink that writes the JSON answer as the estimates are made, a buffer a run of
/// `run` samples. The object's head goes at the start of the first run's buffer and its tail at
/// the end of the last: a small answer is one buffer, one frame of the body.
struct JsonWriter {
    run: usize,
}

const LOCALIZE_HEAD: &[u8] = b"{\"estimates\":[";

/// One run's JSON: its estimates, each after a comma but the job's first.
struct JsonRun(Vec<u8>);

impl crate::jobs::localize::RunSink for JsonRun {
    type Done = Vec<u8>;

    fn put(&mut self, i: usize, e: &crate::jobs::Estimate) {
        if i > 0 {
            self.0.push(b',');
        }
        estimate(&mut self.0, e);
    }

    fn done(self) -> Vec<u8> {
        self.0
    }
}

impl crate::jobs::localize::Sink for JsonWriter {
    type Done = Vec<u8>;
    type Run<'a> = JsonRun;
    type Output = Vec<Bytes>;

    fn run_len(&self) -> usize {
        self.run
    }

    fn runs(&mut self, n: usize, _: crate::jobs::columns::OptionalColumns) -> Vec<JsonRun> {
        let run = self.run.max(1);
        (0..n.div_ceil(run))
            .map(|k| {
                let mut buf =
                    Vec::with_capacity(run.min(n - k * run) * 384 + LOCALIZE_HEAD.len() + 2);
                if k == 0 {
                    buf.extend_from_slice(LOCALIZE_HEAD);
                }
                JsonRun(buf)
            })
            .collect()
    }

    fn finish(
        self,
        mut runs: Vec<Vec<u8>>,
        extras: crate::jobs::localize::pipeline::Extras,
    ) -> Result<Vec<Bytes>, JobError> {
        let mut tail = runs.pop().unwrap_or_else(|| LOCALIZE_HEAD.to_vec());
        tail.push(b']');
        if let Some(j) = &extras.joint {
            member(&mut tail, b",\"joint\":", j)?;
        }
        if let Some(n) = &extras.noise_estimate {
            member(&mut tail, b",\"noise_estimate\":", n)?;
        }
        if !extras.warnings.is_empty() {
            member(&mut tail, b",\"warnings\":", &extras.warnings)?;
        }
        tail.push(b'}');
        runs.push(tail);
        Ok(runs.into_iter().map(Bytes::from).collect())
    }
}

/// `key` and `value` as serde_json writes it, at the end of `tail`.
fn member<T: serde::Serialize>(tail: &mut Vec<u8>, key: &[u8], value: &T) -> Result<(), JobError> {
    tail.extend_from_slice(key);
    serde_json::to_writer(tail, value).map_err(|e| {
        JobError::new(
            JobErrorKind::Internal,
            "cannot encode the response",
            e.to_string(),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn number() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<f64>(),
            Just(0.0),
            Just(-0.0),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(1e300),
            Just(-4.9e-324),
            -1e6..1e6f64,
        ]
    }

    fn v3() -> impl Strategy<Value = Option<V3>> {
        proptest::option::of([number(), number(), number()])
    }

    fn estimate_strategy() -> impl Strategy<Value = Estimate> {
        let status = prop_oneof![
            Just(Status::Ok),
            Just(Status::Uncertain),
            Just(Status::Singular),
            Just(Status::Failed),
            Just(Status::Inconsistent)
        ];
        let diagnostics = (
            proptest::option::of(number()),
            proptest::option::of(number()),
            proptest::option::of(any::<u32>()),
            proptest::option::of(any::<bool>()),
            proptest::option::of(number()),
            proptest::option::of(any::<u32>()),
            proptest::option::of(prop_oneof![
                Just("a \"quoted\" \\ message\n\t\u{1}\u{7f}é✓".to_string()),
                any::<String>()
            ]),
            (
                proptest::option::of(number()),
                proptest::option::of(any::<u32>()),
                proptest::option::of(number()),
            ),
        )
            .prop_map(
                |(
                    tensor_condition_number,
                    residual_rms_nt,
                    iterations,
                    converged,
                    sigma_nt,
                    sigma_dof,
                    message,
                    (chi2, dof, p_value),
                )| {
                    Diagnostics {
                        tensor_condition_number,
                        residual_rms_nt,
                        iterations,
                        converged,
                        sigma_nt,
                        sigma_dof,
                        fit: crate::jobs::FitQuality { chi2, dof, p_value },
                        message,
                    }
                },
            );
        (
            status,
            (v3(), v3(), proptest::option::of(number()), v3(), v3()),
            diagnostics,
            (
                proptest::option::of(number()),
                proptest::option::of(number()),
                v3(),
                v3(),
            ),
            (
                proptest::option::of([
                    [number(), number(), number()],
                    [number(), number(), number()],
                    [number(), number(), number()],
                ]),
                proptest::option::of(number()),
                v3(),
            ),
            proptest::option::of(
                (
                    any::<u32>(),
                    any::<u64>(),
                    [number(), number(), number()],
                    v3(),
                    v3(),
                    v3(),
                )
                    .prop_map(|(samples, first, b, bs, d, ds)| {
                        Box::new(crate::jobs::WindowFit {
                            samples,
                            first,
                            background_nt: b,
                            background_std_nt: bs,
                            drift_nt_per_s: d,
                            drift_std_nt_per_s: ds,
                        })
                    }),
            ),
        )
            .prop_map(
                |(
                    status,
                    (p, m, r, ps, ms),
                    diagnostics,
                    (le, me, lv, mv),
                    (cov, pe, pv),
                    window,
                )| {
                    Estimate {
                        status,
                        source_position_m: p,
                        moment_am2: m,
                        range_m: r,
                        position_std_m: ps,
                        moment_std_am2: ms,
                        diagnostics,
                        location_error_m: le,
                        moment_error_am2: me,
                        location_error_vector_m: lv,
                        moment_error_vector_am2: mv,
                        position_covariance_m2: cov,
                        predicted_location_error_m: pe,
                        predicted_location_error_vector_m: pv,
                        window,
                    }
                },
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn an_estimate_is_written_as_serde_json_writes_it(e in estimate_strategy()) {
            let mut got = b"[1,".to_vec();
            estimate(&mut got, &e);
            let mut expect = b"[1,".to_vec();
            serde_json::to_writer(&mut expect, &e).expect("serializable");
            prop_assert_eq!(String::from_utf8(got).expect("utf8"), String::from_utf8(expect).expect("utf8"));
        }
    }

    #[test]
    fn every_optional_field_absent_and_present() {
        let none = Estimate {
            status: Status::Singular,
            source_position_m: None,
            moment_am2: None,
            range_m: None,
            position_std_m: None,
            moment_std_am2: None,
            diagnostics: Diagnostics::default(),
            location_error_m: None,
            moment_error_am2: None,
            location_error_vector_m: None,
            moment_error_vector_am2: None,
            position_covariance_m2: None,
            predicted_location_error_m: None,
            predicted_location_error_vector_m: None,
            window: None,
        };
        let mut got = Vec::new();
        estimate(&mut got, &none);
        assert_eq!(got, br#"{"status":"singular","diagnostics":{}}"#);
    }
}

#[cfg(test)]
pub(crate) mod answer_tests {
    use super::*;
    use crate::jobs::localize::{LocalizeRequest, localize};
    use crate::jobs::{Limits, SampleSpec};

    /// `n` samples of the example's reading scaled a little more each, headings turning, and
    /// every fifth reading nothing (singular, with a message); Euler; `joint` as asked.
    pub(crate) fn request(n: usize, joint: bool) -> LocalizeRequest {
        let mut req: LocalizeRequest =
            serde_json::from_str(include_str!("../../../examples/localize.json")).unwrap();
        let base = req.samples[0];
        req.samples = (0..n)
            .map(|i| {
                let f = 1.0 + 0.01 * i as f64;
                SampleSpec {
                    position_m: [20.0 + i as f64, 20.0, 100.0],
                    heading_deg: Some(7.0 * i as f64),
                    attitude_deg: None,
                    // Every fifth sample reads nothing: singular, with a message.
                    readings_nt: base
                        .readings_nt
                        .map(|r| r.map(|x| if i % 5 == 3 { 0.0 } else { x * f })),
                    line: None,
                    time_s: None,
                }
            })
            .collect();
        req.method = crate::jobs::localize::Method::Euler;
        req.joint = joint;
        req
    }

    #[test]
    fn the_fused_localize_json_is_serde_jsons_encoding_of_the_response() {
        let ctx = JobContext::new(Limits::default());
        for (n, run, joint) in [
            (1, 4096, false),
            (10, 3, true),
            (10, 10, false),
            (9, 4, false),
        ] {
            let req = request(n, joint);
            let expect = serde_json::to_vec(&localize(req.clone(), &ctx).unwrap()).unwrap();
            let chunks = answer(req, &ctx, run).unwrap();
            // One buffer per run, the object's head and tail in the first and last.
            assert_eq!(chunks.len(), n.div_ceil(run));
            let got: Vec<u8> = chunks.concat();
            assert_eq!(
                String::from_utf8(got).unwrap(),
                String::from_utf8(expect).unwrap()
            );
        }
    }
}
