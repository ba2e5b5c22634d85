//! A localize stream, for acquisition software: a config, then batches of samples as they are
//! recorded, each answered in order. [`Stream`] is its state — the validated set-up once the
//! config has come, and the index of the next sample in the stream — and turns each message
//! into what to do: nothing more (the config), an answer at once (a refused batch), or the work
//! of one batch, to be run on the pool. The transport (gRPC's `LocalizeStream`) only decodes
//! messages into [`Message`], runs the work and encodes the answers.
//!
//! Before a valid config, every error ends the stream; after it, a message that is not a valid
//! batch is answered with its problem and the stream goes on. Every batch's samples count in
//! the stream's indices, refused or not.

use std::sync::Arc;

use super::setup::Terms;
use super::{Batch, Columns, Method, Rows, Setup};
use crate::jobs::columns::{EstimateColumns, SampleColumns};
use crate::jobs::{Estimate, GradiometerSpec, JobContext, JobError, SampleSpec};

/// The title of a refused batch's problems.
pub const BATCH_TITLE: &str = "invalid stream samples";
/// The title of a refused config's problems.
pub const CONFIG_TITLE: &str = "invalid stream config";
/// The title of a message out of place.
const STREAM_TITLE: &str = "invalid stream";

/// The first message of a stream: gradiometer, method, background, σ.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamConfig {
    pub gradiometer: GradiometerSpec,
    pub method: Method,
    /// The background, the noise and the threshold of `uncertain` (a stream has no joint
    /// fit).
    pub terms: Terms,
}

/// A batch's samples as the transport read them.
#[derive(Debug)]
pub enum Samples {
    /// As objects (pointers `/samples/{index in the stream}/…`).
    Rows(Vec<SampleSpec>),
    /// As columns (pointers `/samples/columns/…`).
    Columns(SampleColumns),
}

impl Samples {
    /// The batch of these samples, the first of them `first` in the stream (pointers
    /// `/samples/{index in the stream}/…` or `/samples/columns/…`); columns whose lengths do
    /// not agree are refused.
    pub fn into_batch(self, first: usize) -> Result<Batch, JobError> {
        match self {
            Samples::Rows(specs) => Ok(Batch::rows(specs, "/samples", first, BATCH_TITLE)),
            Samples::Columns(cols) => Batch::columns(cols, "/samples/columns", first, BATCH_TITLE),
        }
    }
}

/// The problem of a config sent again, after the first message.
pub fn second_config() -> JobError {
    JobError::field(
        STREAM_TITLE,
        "/config",
        "the config may be sent only once, first",
    )
}

/// The problem of a message with neither a config nor a batch.
pub fn empty_message() -> JobError {
    JobError::field(
        STREAM_TITLE,
        "/batch",
        "a message must hold a config or a batch",
    )
}

/// One message of a stream, decoded by the transport. A message whose config could not be read
/// is `Config(Err(..))`; a batch whose samples could not be read is `Batch { samples: Err(..) }`,
/// with its length still given, since its samples count in the stream's indices.
#[derive(Debug)]
pub enum Message {
    Config(Result<StreamConfig, JobError>),
    Batch {
        len: usize,
        samples: Result<Samples, JobError>,
    },
    /// Neither a config nor a batch.
    Empty,
}

/// What a message asks for.
#[derive(Debug)]
pub enum Step {
    /// The config was taken: no answer.
    Configured,
    /// A batch refused before any work: answer its problem, `first` its first sample's index.
    Refused { first: usize, error: JobError },
    /// A batch to localise.
    Work(Work),
}

/// One batch's work: its samples through the stream's set-up.
#[derive(Debug)]
pub struct Work {
    setup: Arc<Setup>,
    batch: Batch,
    first: usize,
}

/// A batch's answer: its estimates in the form its samples came in.
#[derive(Debug)]
pub struct Answer {
    /// The index in the stream of the batch's first sample.
    pub first: usize,
    /// For samples as objects.
    pub estimates: Vec<Estimate>,
    /// For samples as columns, messages indexed from `first`.
    pub estimate_columns: Option<EstimateColumns>,
    /// σ pooled over the batch's estimates that estimated it.
    pub noise_estimate: Option<super::NoiseEstimate>,
}

impl Work {
    /// The index in the stream of the batch's first sample.
    pub fn first(&self) -> usize {
        self.first
    }

    /// Localise the batch. An error of kind `Invalid` (a number that is not finite) refuses
    /// this batch only; any other (the time limit) ends the stream.
    pub fn run(self, ctx: &JobContext) -> Result<Answer, JobError> {
        let none = || Ok(None);
        let answer = if self.batch.is_columnar() {
            super::run(
                &self.setup,
                &self.batch,
                Columns::new(self.first),
                ctx,
                none,
            )?
        } else {
            super::run(&self.setup, &self.batch, Rows, ctx, none)?
        };
        Ok(Answer {
            first: self.first,
            estimates: answer.estimates,
            estimate_columns: answer.estimate_columns,
            noise_estimate: answer.noise_estimate,
        })
    }
}

/// The state of one stream.
#[derive(Debug, Default)]
pub struct Stream {
    setup: Option<Arc<Setup>>,
    index: usize,
}

impl Stream {
    pub fn new() -> Self {
        Self::default()
    }

    /// The index in the stream of the next batch's first sample (what its pointers count from).
    pub fn index(&self) -> usize {
        self.index
    }

    /// Take one message. `Err` ends the stream: the first message is not a valid config.
    pub fn step(&mut self, message: Message) -> Result<Step, JobError> {
        let Some(setup) = self.setup.clone() else {
            let config = match message {
                Message::Config(c) => c?,
                _ => {
                    return Err(JobError::field(
                        STREAM_TITLE,
                        "/config",
                        "the first message must be a config",
                    ));
                }
            };
            if config.method.is_window() {
                return Err(JobError::field(
                    CONFIG_TITLE,
                    "/config/method",
                    "a stream localises each batch as it comes, and a window method needs each \
                     sample's neighbours on both sides: send the survey as one localize job",
                ));
            }
            let terms = Terms {
                joint: false,
                ..config.terms
            };
            let s = Setup::new(
                &config.gradiometer,
                config.method,
                &terms,
                "/config",
                CONFIG_TITLE,
            )?;
            self.setup = Some(Arc::new(s));
            return Ok(Step::Configured);
        };
        let first = self.index;
        let refused = |error| Ok(Step::Refused { first, error });
        let (len, samples) = match message {
            Message::Batch { len, samples } => (len, samples),
            Message::Config(_) => return refused(second_config()),
            Message::Empty => return refused(empty_message()),
        };
        self.index += len;
        let batch = match samples.and_then(|s| s.into_batch(first)) {
            Ok(b) => b,
            Err(e) => return refused(e),
        };
        Ok(Step::Work(Work {
            setup,
            batch,
            first,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::{JobErrorKind, Limits};

    fn config() -> StreamConfig {
        StreamConfig {
            gradiometer: GradiometerSpec::nominal(0.5),
            method: Method::Euler,
            terms: Terms {
                background: Some(super::super::BackgroundSpec::None),
                ..Terms::default()
            },
        }
    }

    fn sample(x: f64) -> SampleSpec {
        let req: super::super::LocalizeRequest =
            serde_json::from_str(include_str!("../../../examples/localize.json")).unwrap();
        SampleSpec {
            position_m: [x, 20.0, 100.0],
            ..req.samples[0]
        }
    }

    fn batch(specs: Vec<SampleSpec>) -> Message {
        Message::Batch {
            len: specs.len(),
            samples: Ok(Samples::Rows(specs)),
        }
    }

    #[test]
    fn a_stream_without_a_config_first_ends() {
        let e = Stream::new().step(batch(vec![sample(0.0)])).unwrap_err();
        assert_eq!(e.errors[0].pointer, "/config");
        let bad = StreamConfig {
            gradiometer: GradiometerSpec::nominal(-1.0),
            ..config()
        };
        let e = Stream::new().step(Message::Config(Ok(bad))).unwrap_err();
        assert_eq!(e.title, CONFIG_TITLE);
        assert_eq!(e.errors[0].pointer, "/config/gradiometer/half_baseline_m");
    }

    /// Indices run on over refused batches; a second config and an empty message are refused
    /// and the stream goes on; each batch's estimates are those of a localize job of it alone.
    #[test]
    fn batches_are_indexed_through_the_stream_refused_or_not() {
        let ctx = JobContext::new(Limits::default());
        let mut s = Stream::new();
        assert!(matches!(
            s.step(Message::Config(Ok(config()))),
            Ok(Step::Configured)
        ));
        let Ok(Step::Work(w)) = s.step(batch(vec![sample(0.0), sample(1.0)])) else {
            panic!("a batch of two")
        };
        assert_eq!(w.first(), 0);
        let answer = w.run(&ctx).unwrap();
        // The same two samples as a localize job of their own, by the config's method.
        let mut alone: super::super::LocalizeRequest =
            serde_json::from_str(include_str!("../../../examples/localize.json")).unwrap();
        alone.method = Method::Euler;
        alone.samples = vec![sample(0.0), sample(1.0)];
        let alone_euler = super::super::localize(alone, &ctx).unwrap();
        assert_eq!(answer.estimates, alone_euler.estimates);
        // Unreadable samples: refused, counted.
        let unreadable = Message::Batch {
            len: 3,
            samples: Err(JobError::field(
                BATCH_TITLE,
                "/samples/2/readings_nt",
                "four",
            )),
        };
        assert!(matches!(
            s.step(unreadable),
            Ok(Step::Refused { first: 2, .. })
        ));
        assert!(matches!(
            s.step(Message::Config(Ok(config()))),
            Ok(Step::Refused { first: 5, .. })
        ));
        assert!(matches!(
            s.step(Message::Empty),
            Ok(Step::Refused { first: 5, .. })
        ));
        // A number that is not finite: the work refuses it, pointing into the stream.
        let mut bad = sample(2.0);
        bad.readings_nt[1][2] = f64::NAN;
        let Ok(Step::Work(w)) = s.step(batch(vec![sample(2.0), bad])) else {
            panic!("a batch")
        };
        assert_eq!(w.first(), 5);
        let e = w.run(&ctx).unwrap_err();
        assert_eq!(e.kind, JobErrorKind::Invalid);
        assert_eq!(e.errors[0].pointer, "/samples/6/readings_nt/1/2");
        assert_eq!(s.index(), 7);
    }
}
