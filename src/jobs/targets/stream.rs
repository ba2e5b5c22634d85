//! A targets stream, for acquisition software: a config, then batches of samples as they are
//! recorded. The survey so far is searched again when a line ends (a sample of a new line
//! arrives) and whenever it has grown by a quarter (at least 256 samples) since the last
//! search; a target is sent once the instrument has moved past its window (the newest sample is
//! farther from it, horizontally, than the window reaches), with an id it keeps. A later search
//! that changes a sent target's fit re-sends it (`revised`), one that no longer holds it
//! withdraws its id. When the client ends its side, the whole survey is searched once more —
//! the unary job's answer to it — and the last answer holds the whole list and its summary.
//!
//! [`TargetsStream`] is the state; the transport (gRPC's `TargetsStream`) decodes messages into
//! [`Message`], runs [`TargetsStream::step`] and [`TargetsStream::finish`] on the pool, one at a
//! time (each search needs every sample before it), and encodes the answers.

use super::{SiteSpec, SurveySamples, TITLE, Target, TargetsPlan, TargetsSummary, detect, plan};
use crate::jobs::survey::stream::{BATCH_TITLE, Message, empty_message, second_config};
use crate::jobs::survey::{BackgroundSpec, LagSpec, NoiseModelSpec};
use std::sync::{Arc, Mutex};

use crate::jobs::job::{Step, StreamJob, StreamWork};
use crate::jobs::{GradiometerSpec, JobContext, JobError, JobErrorKind};
use crate::physics::targets::WINDOW_DEPTHS;

/// The title of a refused config's problems.
pub const CONFIG_TITLE: &str = "invalid stream config";

/// A search runs again once the survey has grown by this fraction since the last one…
const REGROWTH: f64 = 0.25;
/// …and at least this many samples.
const MIN_REGROWTH: usize = 256;

/// The first message of a targets stream: what a targets request holds but its samples.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamConfig {
    pub gradiometer: GradiometerSpec,
    pub background: Option<BackgroundSpec>,
    pub noise: Option<NoiseModelSpec>,
    pub sigma_nt: Option<f64>,
    pub detect_snr: Option<f64>,
    pub max_targets: Option<u32>,
    pub min_p_value: Option<f64>,
    pub lag: Option<LagSpec>,
    pub sensor_height_m: Option<f64>,
    pub crs: Option<String>,
}

/// What the stream answers to a message.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Update {
    /// The index in the stream of the batch's first sample (the last answer: the stream's
    /// samples).
    pub first: usize,
    /// Targets new since the last answer (`false`) or revised (`true`); in the last answer the
    /// whole list, strongest first, `true` for those sent before.
    pub targets: Vec<(Target, bool)>,
    /// Ids sent before that the survey no longer holds.
    pub withdrawn: Vec<u32>,
    /// The refused batch's problem (no targets then).
    pub error: Option<JobError>,
    /// The last answer's summary.
    pub summary: Option<TargetsSummary>,
}

/// The state of one targets stream.
#[derive(Debug, Default)]
pub struct TargetsStream {
    plan: Option<TargetsPlan>,
    samples: SurveySamples,
    /// The index of the next batch's first sample (refused batches count).
    index: usize,
    /// The survey's length at the last search.
    searched: usize,
    /// Lines at the last search.
    lines: usize,
    /// The targets sent, as last sent.
    sent: Vec<Target>,
    next_id: u32,
}

impl TargetsStream {
    pub fn new() -> Self {
        Self::default()
    }

    /// The index in the stream of the next batch's first sample.
    pub fn index(&self) -> usize {
        self.index
    }

    /// Take one message: `None` for the config (no answer), the answer of a batch otherwise.
    /// `Err` ends the stream: the first message is not a valid config, or the search ran past
    /// the time limit.
    pub fn step(
        &mut self,
        message: Message<StreamConfig>,
        ctx: &JobContext,
    ) -> Result<Option<Update>, JobError> {
        if self.plan.is_none() {
            return self.configure(message).map(|()| None);
        }
        self.take(message, ctx).map(Some)
    }

    /// The first message, which must be a valid config. `Err` ends the stream.
    fn configure(&mut self, message: Message<StreamConfig>) -> Result<(), JobError> {
        let c = message.first_config()?;
        let p = plan(
            &c.gradiometer,
            c.background,
            c.noise,
            c.sigma_nt,
            c.detect_snr,
            None,
            c.max_targets,
            c.min_p_value,
            c.lag,
            SiteSpec {
                sensor_height_m: c.sensor_height_m,
                crs: c.crs,
            },
            "/config",
        )
        .map_err(|e| retitled(e, CONFIG_TITLE))?;
        self.samples = SurveySamples::in_crs(p.crs);
        self.plan = Some(p);
        Ok(())
    }

    /// A message after the config: a batch's answer, or its problem. `Err` ends the stream
    /// (the search ran past the time limit).
    fn take(
        &mut self,
        message: Message<StreamConfig>,
        ctx: &JobContext,
    ) -> Result<Update, JobError> {
        let Some(plan) = self.plan.clone() else {
            return Err(crate::jobs::survey::stream::config_first());
        };
        let first = self.index;
        let refused = |error| {
            Ok(Update {
                first,
                error: Some(error),
                ..Update::default()
            })
        };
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
        if plan.drift == Some(true)
            && self.samples.is_empty()
            && !batch.is_empty()
            && batch.line_and_time(0).1.is_none()
        {
            return refused(JobError::field(
                BATCH_TITLE,
                batch.pointer(0, "time_s"),
                "the config asks for a linear drift, a rate in time: give every sample time_s",
            ));
        }
        if let Err(e) = self.samples.extend(&batch) {
            return refused(retitled(e, BATCH_TITLE));
        }
        let n = self.samples.len();
        let new_line = self.samples.line_count() > self.lines && self.lines > 0;
        let grown =
            n - self.searched >= MIN_REGROWTH.max((REGROWTH * self.searched as f64) as usize);
        let mut update = Update {
            first,
            ..Update::default()
        };
        self.lines = self.samples.line_count();
        if new_line || grown {
            ctx.check_deadline()?;
            let found = detect(&plan, &self.samples, "", ctx)?;
            self.searched = n;
            self.reconcile(found.targets, false, &mut update);
        }
        Ok(update)
    }

    /// The client has ended its side: the whole survey searched (the unary job's answer),
    /// every target in the last answer. `None` when no config came (nothing to answer).
    pub fn finish(&mut self, ctx: &JobContext) -> Result<Option<Update>, JobError> {
        let Some(plan) = self.plan.clone() else {
            return Ok(None);
        };
        let mut update = Update {
            first: self.index,
            ..Update::default()
        };
        if self.samples.is_empty() {
            update.withdrawn = self.sent.drain(..).map(|t| t.id).collect();
            return Ok(Some(update));
        }
        ctx.check_deadline()?;
        let found = detect(&plan, &self.samples, "", ctx)?;
        self.reconcile(found.targets, true, &mut update);
        let mut summary = found.summary;
        summary.targets = update.targets.len() as u64;
        update.summary = Some(summary);
        Ok(Some(update))
    }

    /// A search's list against what was sent: the same target (within half a depth, the
    /// strongest first) keeps its id and is re-sent when its fit changed; a new one is sent once
    /// the instrument is past its window (every one, when `last`); a sent one the list no longer
    /// holds is withdrawn.
    fn reconcile(&mut self, list: Vec<Target>, last: bool, update: &mut Update) {
        let here = self.samples.poses.last().map(|p| p.centre);
        let mut matched = vec![false; self.sent.len()];
        let mut sent = Vec::new();
        for mut t in list {
            let at = t.source.source_position_m;
            let near = |s: &Target| {
                let p = s.source_position_m_xy();
                (p[0] - at[0]).hypot(p[1] - at[1])
                    < 0.5 * s.depth_below_sensors_m.max(t.depth_below_sensors_m)
            };
            let before = (0..self.sent.len())
                .filter(|&k| !matched[k] && near(&self.sent[k]))
                .min_by(|&a, &b| {
                    let d = |k: usize| {
                        let p = self.sent[k].source_position_m_xy();
                        (p[0] - at[0]).hypot(p[1] - at[1])
                    };
                    d(a).total_cmp(&d(b))
                });
            match before {
                Some(k) => {
                    matched[k] = true;
                    t.id = self.sent[k].id;
                    if last || t != self.sent[k] {
                        update.targets.push((t.clone(), true));
                    }
                    sent.push(t);
                }
                None => {
                    let past = here.is_some_and(|c| {
                        (c.x - at[0]).hypot(c.y - at[1]) > WINDOW_DEPTHS * t.depth_below_sensors_m
                    });
                    if last || past {
                        self.next_id += 1;
                        t.id = self.next_id;
                        update.targets.push((t.clone(), false));
                        sent.push(t);
                    }
                }
            }
        }
        update.withdrawn = self
            .sent
            .iter()
            .zip(&matched)
            .filter(|(_, m)| !**m)
            .map(|(t, _)| t.id)
            .collect();
        self.sent = sent;
    }
}

/// The targets stream as the transports run it: the state behind a lock, so that a batch's
/// work (its samples added, the survey searched) runs on the pool while the transport's task
/// holds the stream; one message at a time, since each search needs every sample before it.
pub struct Feed {
    state: Arc<Mutex<TargetsStream>>,
    index: usize,
    configured: bool,
}

impl Feed {
    /// Run `f` on the state.
    fn with<T>(
        state: &Mutex<TargetsStream>,
        f: impl FnOnce(&mut TargetsStream) -> Result<T, JobError>,
    ) -> Result<T, JobError> {
        let mut s = state.lock().map_err(|_| {
            JobError::new(
                JobErrorKind::Internal,
                "internal error",
                "an earlier message of this stream failed unexpectedly",
            )
        })?;
        f(&mut s)
    }
}

impl StreamJob for Feed {
    const NAME: &'static str = "targets_stream";
    const PIPELINE: usize = 1;
    type Config = StreamConfig;
    type Reply = Update;

    fn new() -> Self {
        Self {
            state: Arc::new(Mutex::new(TargetsStream::new())),
            index: 0,
            configured: false,
        }
    }

    fn index(&self) -> usize {
        self.index
    }

    /// The config is checked at once (a stream that does not start with a valid one ends); a
    /// later message is work on the pool.
    fn step(&mut self, message: Message<StreamConfig>) -> Result<Step<Update>, JobError> {
        if !self.configured {
            Self::with(&self.state, |s| s.configure(message))?;
            self.configured = true;
            return Ok(Step::Nothing);
        }
        let first = self.index;
        if let Message::Batch { len, .. } = &message {
            self.index += len;
        }
        let state = self.state.clone();
        Ok(Step::Work(StreamWork {
            first,
            run: Box::new(move |ctx| Self::with(&state, |s| s.take(message, ctx)).map(Some)),
        }))
    }

    fn finish(&mut self) -> Option<StreamWork<Update>> {
        let state = self.state.clone();
        Some(StreamWork {
            first: self.index,
            run: Box::new(move |ctx| Self::with(&state, |s| s.finish(ctx))),
        })
    }

    fn refused(first: usize, error: JobError) -> Update {
        Update {
            first,
            error: Some(error),
            ..Update::default()
        }
    }

    fn is_refusal(reply: &Update) -> bool {
        reply.error.is_some()
    }
}

impl Target {
    /// The horizontal position, m, world.
    fn source_position_m_xy(&self) -> [f64; 2] {
        [
            self.source.source_position_m[0],
            self.source.source_position_m[1],
        ]
    }
}

/// `e` under `title` when it is a request's own problem (the stream's titles name the message).
fn retitled(mut e: JobError, title: &str) -> JobError {
    if e.title == TITLE {
        e.title = title.to_string();
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::{Pose, Vec3};

    /// A target `depth` m below the sensors at (x, y), of moment (0, 0, `moment`).
    fn target(x: f64, y: f64, depth: f64, moment: f64) -> Target {
        serde_json::from_value(serde_json::json!({
            "id": 0, "status": "ok",
            "source_position_m": [x, y, -depth], "moment_am2": [0.0, 0.0, moment],
            "depth_below_sensors_m": depth, "moment_magnitude_am2": moment.abs(),
            "moment_inclination_deg": 0.0, "ambient_field_nt": [0.0, 0.0, 0.0], "snr": 50.0, "model_snr": 50.0, "group": 1,
            "own": {"chi2": 100.0, "dof": 100, "p_value": 0.5, "samples": 10},
            "diagnostics": {"chi2": 100.0, "dof": 100, "p_value": 0.5, "samples": 10,
                            "lines": 1, "iterations": 3, "converged": true}
        }))
        .unwrap()
    }

    /// The stream's state with the instrument last at (x, 0).
    fn at(x: f64) -> TargetsStream {
        let mut s = TargetsStream::new();
        s.samples.poses.push(Pose::new(Vec3::new(x, 0.0, 0.0), 0.0));
        s
    }

    /// A search's list against what was sent: a target the instrument is past is sent with a
    /// new id, one it is not yet past is held back; the same target (within half a depth) keeps
    /// its id and is re-sent as revised only when its fit changed; a sent target the list no
    /// longer holds is withdrawn by its id; the last answer sends every target.
    #[test]
    fn a_list_is_sent_once_revised_by_id_and_what_it_no_longer_holds_is_withdrawn() {
        let mut s = at(100.0);
        let mut update = Update::default();
        // The instrument at x = 100: past a window of 3 × 5 m around x = 0 and x = 50, not
        // around x = 95.
        s.reconcile(
            vec![
                target(0.0, 0.0, 5.0, 10.0),
                target(50.0, 0.0, 5.0, 20.0),
                target(95.0, 0.0, 5.0, 30.0),
            ],
            false,
            &mut update,
        );
        let ids: Vec<(u32, bool)> = update.targets.iter().map(|(t, r)| (t.id, *r)).collect();
        assert_eq!(ids, vec![(1, false), (2, false)]);
        assert!(update.withdrawn.is_empty());
        // The next search: the first unchanged, the second moved 1 m (within half its depth)
        // with another moment; only the second is sent again.
        s.samples
            .poses
            .push(Pose::new(Vec3::new(101.0, 0.0, 0.0), 0.0));
        let mut update = Update::default();
        s.reconcile(
            vec![target(0.0, 0.0, 5.0, 10.0), target(51.0, 0.0, 5.0, 25.0)],
            false,
            &mut update,
        );
        let sent: Vec<(u32, bool, f64)> = update
            .targets
            .iter()
            .map(|(t, r)| (t.id, *r, t.source.moment_am2[2]))
            .collect();
        assert_eq!(sent, vec![(2, true, 25.0)]);
        assert!(update.withdrawn.is_empty());
        // A search that no longer holds the first (taken into another, say): withdrawn.
        let mut update = Update::default();
        s.reconcile(vec![target(51.0, 0.0, 5.0, 25.0)], false, &mut update);
        assert!(update.targets.is_empty());
        assert_eq!(update.withdrawn, vec![1]);
        // The last answer: every target, the one sent before as revised with its id, the one
        // never sent with the next id.
        let mut update = Update::default();
        s.reconcile(
            vec![target(51.0, 0.0, 5.0, 25.0), target(95.0, 0.0, 5.0, 30.0)],
            true,
            &mut update,
        );
        let ids: Vec<(u32, bool)> = update.targets.iter().map(|(t, r)| (t.id, *r)).collect();
        assert_eq!(ids, vec![(2, true), (3, false)]);
        assert!(update.withdrawn.is_empty());
    }
}
