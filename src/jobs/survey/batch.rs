//! A batch of samples as a job holds them — objects or columns, as they came — read one
//! sample at a time, its numbers checked where they are read, its problems named by the
//! pointers of the form it came in; and a request's count of samples against its limit.

use crate::jobs::check::{sample, sample_is_fit, sample_si};
use crate::jobs::columns::SampleColumns;
use crate::jobs::{Check, JobContext, JobError, SampleSpec};
use crate::physics::{Pose, Readings};

/// The samples as they came.
#[derive(Debug)]
enum Input {
    Rows(Vec<SampleSpec>),
    Columns(SampleColumns),
}

/// A batch of samples whose shape is valid (their numbers are checked as they are read), with
/// what its errors are named by.
#[derive(Debug)]
pub struct Batch {
    input: Input,
    /// The JSON pointer of the samples: `/samples`, `/sample_columns`, `/samples/columns`.
    base: &'static str,
    /// The index of the batch's first sample: in the pointers of rows, in the columns'
    /// messages (a stream's batches count on from each other).
    first: usize,
    title: &'static str,
}

impl Batch {
    /// Samples as objects, under `base`, their indices from `first`.
    pub fn rows(
        samples: Vec<SampleSpec>,
        base: &'static str,
        first: usize,
        title: &'static str,
    ) -> Self {
        Self {
            input: Input::Rows(samples),
            base,
            first,
            title,
        }
    }

    /// A request's samples, as columns when it sent them so (checked by `sample_count`).
    pub fn of(
        samples: Vec<SampleSpec>,
        columns: Option<SampleColumns>,
        title: &'static str,
    ) -> Result<Self, JobError> {
        match columns {
            Some(cols) => Self::columns(cols, "/sample_columns", 0, title),
            None => Ok(Self::rows(samples, "/samples", 0, title)),
        }
    }

    /// Samples as columns under `base` (their pointers index the columns themselves), the
    /// messages' indices from `first`; refused when the columns' lengths do not agree.
    pub fn columns(
        columns: SampleColumns,
        base: &'static str,
        first: usize,
        title: &'static str,
    ) -> Result<Self, JobError> {
        let mut c = Check::default();
        columns.check_shape(&mut c, base);
        c.finish(title)?;
        Ok(Self {
            input: Input::Columns(columns),
            base,
            first,
            title,
        })
    }

    pub fn len(&self) -> usize {
        match &self.input {
            Input::Rows(r) => r.len(),
            Input::Columns(c) => c.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The samples came as columns (the answer then goes as columns).
    pub fn is_columnar(&self) -> bool {
        matches!(self.input, Input::Columns(_))
    }

    /// The title of this batch's problems.
    pub fn title(&self) -> &'static str {
        self.title
    }

    /// |B̄| of sample `i`, nT: the norm of the mean of its four readings as given (sensor
    /// frame, the response not undone; the norm is the same in every frame). Unchecked.
    #[inline]
    pub fn centre_field_nt(&self, i: usize) -> f64 {
        let r: [f64; 12] = match &self.input {
            Input::Rows(r) => std::array::from_fn(|j| r[i].readings_nt[j / 3][j % 3]),
            Input::Columns(c) => c.readings_nt.read(12 * i),
        };
        let m: [f64; 3] = std::array::from_fn(|a| (r[a] + r[3 + a] + r[6 + a] + r[9 + a]) / 4.0);
        (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt()
    }

    /// The index of the batch's first sample.
    pub fn first(&self) -> usize {
        self.first
    }

    /// Sample `i`: centre m and attitude, world; readings T, sensor frame (numbers unchecked).
    #[inline]
    pub fn sample(&self, i: usize) -> (Pose, Readings) {
        match &self.input {
            Input::Rows(r) => sample_si(&r[i]),
            Input::Columns(c) => c.sample_si(i),
        }
    }

    /// Sample `i`'s line and time, as given (unchecked).
    #[inline]
    pub fn line_and_time(&self, i: usize) -> (Option<crate::jobs::spec::LineId>, Option<f64>) {
        match &self.input {
            Input::Rows(r) => (r[i].line, r[i].time_s),
            Input::Columns(c) => c.line_and_time(i),
        }
    }

    /// The pointer of sample `i`'s `field`: `/samples/{i}/field`, or the column's entry.
    pub fn pointer(&self, i: usize, field: &str) -> String {
        match &self.input {
            Input::Rows(_) => format!("{}/{}/{field}", self.base, self.first + i),
            Input::Columns(_) => format!("{}/{field}", self.base),
        }
    }

    /// Every number of samples `from..to` finite (and no angle given twice), or the error naming
    /// every field of the batch that is not.
    pub fn check(&self, from: usize, to: usize) -> Result<(), JobError> {
        match &self.input {
            Input::Columns(c) => c.check_range(from, to, self.base, self.title),
            Input::Rows(r) => {
                if r[from..to].iter().all(sample_is_fit) {
                    return Ok(());
                }
                let mut c = Check::default();
                for (i, s) in r.iter().enumerate() {
                    sample(&mut c, self.first + i, s, self.base);
                }
                c.finish(self.title)
            }
        }
    }
}

/// A request's samples, as objects (`/samples`) or columns (`/sample_columns`), not both,
/// their columns' shape and their count (1 to `--max-samples`) checked into `c`: how many, and
/// the pointer of the form they came in.
pub(crate) fn sample_count(
    c: &mut Check,
    samples: &[SampleSpec],
    columns: Option<&SampleColumns>,
    ctx: &JobContext,
) -> (usize, &'static str) {
    let (n, pointer) = match columns {
        Some(cols) => {
            if !samples.is_empty() {
                c.fail(
                    "/sample_columns",
                    "give samples or sample_columns, not both",
                );
            }
            cols.check_shape(c, "/sample_columns");
            (cols.len(), "/sample_columns")
        }
        None => (samples.len(), "/samples"),
    };
    c.count(
        pointer,
        n,
        1,
        ctx.limits.max_samples,
        "samples",
        "--max-samples",
    );
    (n, pointer)
}
