//! The two sinks of the job types: the estimates as objects ([`Rows`]) and as columns
//! ([`Columns`]). The third, the JSON answer written while the job runs, is in
//! [`super::json`].

use super::pipeline::{Extras, RunSink, Sink};
use super::request::LocalizeResponse;
use crate::jobs::columns::{ColumnsMut, EstimateColumns, IndexedMessage, OptionalColumns};
use crate::jobs::{Estimate, JobError};

/// Samples a run of the rows and the columns: fewer are worked on in one thread.
const COLUMNS_RUN: usize = 64;

/// The estimates as objects, in order: `LocalizeResponse::estimates`.
#[derive(Debug, Default)]
pub struct Rows;

/// A run's estimates.
pub struct RowsRun(Vec<Estimate>);

impl RunSink for RowsRun {
    type Done = Vec<Estimate>;

    fn put(&mut self, _: usize, estimate: &Estimate) {
        self.0.push(estimate.clone());
    }

    fn done(self) -> Vec<Estimate> {
        self.0
    }
}

impl Sink for Rows {
    type Done = Vec<Estimate>;
    type Run<'a> = RowsRun;
    type Output = LocalizeResponse;

    fn run_len(&self) -> usize {
        COLUMNS_RUN
    }

    fn runs(&mut self, n: usize, _: OptionalColumns) -> Vec<RowsRun> {
        (0..n.div_ceil(COLUMNS_RUN))
            .map(|k| RowsRun(Vec::with_capacity(COLUMNS_RUN.min(n - k * COLUMNS_RUN))))
            .collect()
    }

    fn finish(
        self,
        runs: Vec<Vec<Estimate>>,
        extras: Extras,
    ) -> Result<LocalizeResponse, JobError> {
        Ok(LocalizeResponse {
            estimates: runs.concat(),
            estimate_columns: None,
            joint: extras.joint,
            noise_estimate: extras.noise_estimate,
            warnings: extras.warnings,
        })
    }
}

/// The estimates as columns, made once and written run by run in place:
/// `LocalizeResponse::estimate_columns`. Messages name samples from `first`.
#[derive(Debug, Default)]
pub struct Columns {
    first: usize,
    out: EstimateColumns,
}

impl Columns {
    /// Columns whose messages count samples from `first` (a stream batch's first index).
    pub fn new(first: usize) -> Self {
        Self {
            first,
            out: EstimateColumns::default(),
        }
    }
}

/// A run's share of the columns and the messages of its samples.
pub struct ColumnsRun<'a> {
    columns: ColumnsMut<'a>,
    /// The run's first sample in the batch, and the batch's first index.
    from: usize,
    first: usize,
    messages: Vec<IndexedMessage>,
}

impl RunSink for ColumnsRun<'_> {
    type Done = Vec<IndexedMessage>;

    #[inline]
    fn put(&mut self, i: usize, estimate: &Estimate) {
        if let Some(message) = self.columns.set(i - self.from, estimate) {
            self.messages.push(IndexedMessage {
                index: (self.first + i) as u64,
                message,
            });
        }
    }

    fn done(self) -> Vec<IndexedMessage> {
        self.messages
    }
}

impl Sink for Columns {
    type Done = Vec<IndexedMessage>;
    type Run<'a> = ColumnsRun<'a>;
    type Output = LocalizeResponse;

    fn run_len(&self) -> usize {
        COLUMNS_RUN
    }

    fn runs(&mut self, n: usize, shape: OptionalColumns) -> Vec<ColumnsRun<'_>> {
        self.out = EstimateColumns::filled(n, shape);
        let mut rest = self.out.view_mut();
        let mut runs = Vec::with_capacity(n.div_ceil(COLUMNS_RUN));
        while rest.len() > 0 {
            let from = n - rest.len();
            runs.push(ColumnsRun {
                columns: rest.split_front(COLUMNS_RUN.min(rest.len())),
                from,
                first: self.first,
                messages: Vec::new(),
            });
        }
        runs
    }

    fn finish(
        mut self,
        runs: Vec<Vec<IndexedMessage>>,
        extras: Extras,
    ) -> Result<LocalizeResponse, JobError> {
        self.out.messages = runs.concat();
        Ok(LocalizeResponse {
            estimates: Vec::new(),
            estimate_columns: Some(self.out),
            joint: extras.joint,
            noise_estimate: extras.noise_estimate,
            warnings: extras.warnings,
        })
    }
}
