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

use super::{Columns, Rows};
use crate::jobs::columns::EstimateColumns;
use crate::jobs::job::{Step, StreamJob, StreamWork};
use crate::jobs::survey::stream::{CONFIG_TITLE, Message, empty_message, second_config};
use crate::jobs::survey::{Batch, Method, Setup, Terms};
use crate::jobs::{Estimate, GradiometerSpec, JobContext, JobError};

/// The first message of a stream: gradiometer, method, background, σ.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamConfig {
    pub gradiometer: GradiometerSpec,
    pub method: Method,
    /// The background, the noise and the threshold of `uncertain` (a stream has no joint
    /// fit).
    pub terms: Terms,
}

/// What a message asks for ([`Stream::take`]).
#[derive(Debug)]
pub enum Taken {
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

/// A batch's answer: its estimates in the form its samples came in, or the problem that
/// refused it.
#[derive(Debug, Default)]
pub struct Answer {
    /// The index in the stream of the batch's first sample.
    pub first: usize,
    /// The refused batch's problem (no estimates then).
    pub error: Option<JobError>,
    /// For samples as objects.
    pub estimates: Vec<Estimate>,
    /// For samples as columns, messages indexed from `first`.
    pub estimate_columns: Option<EstimateColumns>,
    /// σ pooled over the batch's estimates that estimated it.
    pub noise_estimate: Option<crate::jobs::survey::NoiseEstimate>,
    /// What the batch's job noticed of its input.
    pub warnings: Vec<String>,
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
            error: None,
            estimates: answer.estimates,
            estimate_columns: answer.estimate_columns,
            noise_estimate: answer.noise_estimate,
            warnings: answer.warnings,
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
    /// Take one message. `Err` ends the stream: the first message is not a valid config.
    pub fn take(&mut self, message: Message<StreamConfig>) -> Result<Taken, JobError> {
        let Some(setup) = self.setup.clone() else {
            let config = message.first_config()?;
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
            return Ok(Taken::Configured);
        };
        let first = self.index;
        let refused = |error| Ok(Taken::Refused { first, error });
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
        Ok(Taken::Work(Work {
            setup,
            batch,
            first,
        }))
    }
}

impl StreamJob for Stream {
    const NAME: &'static str = "localize_stream";
    /// Decoding the next batch while the last is computed and sent.
    const PIPELINE: usize = 4;
    type Config = StreamConfig;
    type Reply = Answer;

    fn new() -> Self {
        Self::default()
    }

    fn index(&self) -> usize {
        self.index
    }

    fn step(&mut self, message: Message<StreamConfig>) -> Result<Step<Answer>, JobError> {
        Ok(match self.take(message)? {
            Taken::Configured => Step::Nothing,
            Taken::Refused { first, error } => Step::Reply(Self::refused(first, error)),
            Taken::Work(work) => Step::Work(StreamWork {
                first: work.first,
                run: Box::new(move |ctx| work.run(ctx).map(Some)),
            }),
        })
    }

    fn refused(first: usize, error: JobError) -> Answer {
        Answer {
            first,
            error: Some(error),
            ..Answer::default()
        }
    }

    fn is_refusal(reply: &Answer) -> bool {
        reply.error.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::SampleSpec;
    use crate::jobs::survey::stream::{BATCH_TITLE, SampleBatch};
    use crate::jobs::{JobErrorKind, Limits};

    fn config() -> StreamConfig {
        StreamConfig {
            gradiometer: GradiometerSpec::nominal(0.5),
            method: Method::Euler,
            terms: Terms {
                background: Some(crate::jobs::survey::BackgroundSpec::None),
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

    fn batch(specs: Vec<SampleSpec>) -> Message<StreamConfig> {
        Message::Batch {
            len: specs.len(),
            samples: Ok(SampleBatch::Rows(specs)),
        }
    }

    #[test]
    fn a_stream_without_a_config_first_ends() {
        let e = Stream::new().take(batch(vec![sample(0.0)])).unwrap_err();
        assert_eq!(e.errors[0].pointer, "/config");
        let bad = StreamConfig {
            gradiometer: GradiometerSpec::nominal(-1.0),
            ..config()
        };
        let e = Stream::new().take(Message::Config(Ok(bad))).unwrap_err();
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
            s.take(Message::Config(Ok(config()))),
            Ok(Taken::Configured)
        ));
        let Ok(Taken::Work(w)) = s.take(batch(vec![sample(0.0), sample(1.0)])) else {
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
            s.take(unreadable),
            Ok(Taken::Refused { first: 2, .. })
        ));
        assert!(matches!(
            s.take(Message::Config(Ok(config()))),
            Ok(Taken::Refused { first: 5, .. })
        ));
        assert!(matches!(
            s.take(Message::Empty),
            Ok(Taken::Refused { first: 5, .. })
        ));
        // A number that is not finite: the work refuses it, pointing into the stream.
        let mut bad = sample(2.0);
        bad.readings_nt[1][2] = f64::NAN;
        let Ok(Taken::Work(w)) = s.take(batch(vec![sample(2.0), bad])) else {
            panic!("a batch")
        };
        assert_eq!(w.first(), 5);
        let e = w.run(&ctx).unwrap_err();
        assert_eq!(e.kind, JobErrorKind::Invalid);
        assert_eq!(e.errors[0].pointer, "/samples/6/readings_nt/1/2");
        assert_eq!(s.index(), 7);
    }
}
